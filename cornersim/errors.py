"""Exceptions raised by cornersim for bad input."""


class CornersimError(Exception):
    """A user-facing error: bad input, a missing backend, an unwritable output.

    The CLI prints ``str(error)`` on one line and exits with status 2.
    """
