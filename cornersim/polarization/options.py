"""The polarisation and spectrum options of the command line, parsed into dataclasses.

Contracts (issue 14): ``--polarization unpolarized|linear:DEG|circular``,
``--analyzer none|linear:DEG|pbs:DEG``, ``--waveplate quarter:DEG``,
``--spectrum laser:NM|led:NM:FWHM|FILE.csv``. Angles are degrees in the image plane from +x
toward +y (docs/conventions.md). Bad input raises :class:`CornersimError` with a one-line
message that names the option.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from cornersim.errors import CornersimError


@dataclass(frozen=True)
class SourcePolarization:
    """Polarisation of the source beam: ``unpolarized``, ``linear`` (at ``angle_deg``) or
    ``circular`` (Jones vector ``(1, i) / sqrt 2``, see docs/polarization.md)."""

    kind: str = "unpolarized"
    angle_deg: float | None = None


@dataclass(frozen=True)
class Analyzer:
    """What the camera looks through: ``none``; ``linear`` (a polariser at ``angle_deg`` in
    front of the camera only); ``pbs`` (a polarising beam splitter shared by both paths: it
    passes the linear state at ``angle_deg`` to the cube corner and sends the returned light's
    orthogonal component, ``angle_deg + 90``, to the camera)."""

    kind: str = "none"
    angle_deg: float | None = None


@dataclass(frozen=True)
class WavePlate:
    """A quarter-wave plate with its fast axis at ``angle_deg``, between the analyser and the
    cube corner (crossed twice with a ``pbs``, once, on the way back, with ``linear``)."""

    kind: str = "quarter"
    angle_deg: float = 0.0


@dataclass(frozen=True)
class Spectrum:
    """A source spectrum: ``laser`` (one line at ``center_nm``), ``led`` (Gaussian of centre
    ``center_nm`` and full width at half maximum ``fwhm_nm``) or ``table`` (relative spectral
    power ``weights`` at ``wavelengths_nm``, linear between them, from a CSV file)."""

    kind: str
    center_nm: float
    fwhm_nm: float = 0.0
    wavelengths_nm: tuple[float, ...] = ()
    weights: tuple[float, ...] = ()
    source: str = ""

    @property
    def sigma_nm(self) -> float:
        """Standard deviation of the Gaussian LED line, nm (``FWHM / (2 sqrt(2 ln 2))``)."""
        return self.fwhm_nm / (2.0 * math.sqrt(2.0 * math.log(2.0)))


def _number(text: str, option: str, what: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise CornersimError(f"{option}: {what} must be a number, got {text!r}") from None
    if not math.isfinite(value):
        raise CornersimError(f"{option}: {what} must be finite, got {text!r}")
    return value


def _split(text: str, option: str, forms: str) -> list[str]:
    parts = str(text).strip().split(":")
    if not parts[0]:
        raise CornersimError(f"{option}: empty value; expected {forms}")
    return [parts[0].lower(), *parts[1:]]


def _angle(parts: list[str], option: str, forms: str) -> float:
    if len(parts) != 2:
        raise CornersimError(f"{option}: {':'.join(parts)!r} needs one angle; expected {forms}")
    return _number(parts[1], option, "the angle (degrees)")


def parse_polarization(text: str) -> SourcePolarization:
    """Parse ``--polarization unpolarized|linear:DEG|circular``."""
    forms = "unpolarized, linear:DEG or circular"
    parts = _split(text, "--polarization", forms)
    if parts[0] in ("unpolarized", "circular") and len(parts) == 1:
        return SourcePolarization(parts[0])
    if parts[0] == "linear":
        return SourcePolarization("linear", _angle(parts, "--polarization", forms))
    raise CornersimError(f"--polarization: unknown value {text!r}; expected {forms}")


def parse_analyzer(text: str) -> Analyzer:
    """Parse ``--analyzer none|linear:DEG|pbs:DEG``."""
    forms = "none, linear:DEG or pbs:DEG"
    parts = _split(text, "--analyzer", forms)
    if parts == ["none"]:
        return Analyzer()
    if parts[0] in ("linear", "pbs"):
        return Analyzer(parts[0], _angle(parts, "--analyzer", forms))
    raise CornersimError(f"--analyzer: unknown value {text!r}; expected {forms}")


def parse_waveplate(text: str) -> WavePlate:
    """Parse ``--waveplate quarter:DEG``."""
    forms = "quarter:DEG"
    parts = _split(text, "--waveplate", forms)
    if parts[0] == "quarter":
        return WavePlate("quarter", _angle(parts, "--waveplate", forms))
    raise CornersimError(f"--waveplate: unknown value {text!r}; expected {forms}")


def parse_spectrum(text: str) -> Spectrum:
    """Parse ``--spectrum laser:NM|led:NM:FWHM|FILE.csv`` (a CSV file is read here)."""
    forms = "laser:NM, led:NM:FWHM or FILE.csv"
    raw = str(text).strip()
    if raw.lower().endswith(".csv"):
        from cornersim.polarization.spectrum import read_spectrum_csv

        return read_spectrum_csv(raw)
    parts = _split(raw, "--spectrum", forms)
    if parts[0] == "laser" and len(parts) == 2:
        nm = _number(parts[1], "--spectrum", "the wavelength (nm)")
        if nm <= 0:
            raise CornersimError(f"--spectrum: the wavelength must be positive, got {nm:g} nm")
        return Spectrum("laser", nm)
    if parts[0] == "led" and len(parts) == 3:
        nm = _number(parts[1], "--spectrum", "the centre wavelength (nm)")
        fwhm = _number(parts[2], "--spectrum", "the FWHM (nm)")
        if nm <= 0 or fwhm <= 0:
            raise CornersimError(
                f"--spectrum: centre and FWHM must be positive, got {nm:g} nm, {fwhm:g} nm")
        if fwhm >= nm / 2:
            raise CornersimError(
                f"--spectrum: a FWHM of {fwhm:g} nm is too wide for a line at {nm:g} nm "
                "(a Gaussian line needs FWHM < centre / 2)")
        return Spectrum("led", nm, fwhm)
    raise CornersimError(f"--spectrum: unknown value {text!r}; expected {forms}")
