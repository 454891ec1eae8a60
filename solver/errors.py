"""Exceptions of the solver package."""


class SolverError(ValueError):
    """Bad input to the solver: the message is one line, fit to show a user."""


class ApertureError(SolverError):
    """The cube corner returns no light at this orientation (the aperture has vanished)."""
