"""Named optical glasses and their dispersion (Sellmeier formula).

``n^2(lambda) = 1 + sum_i B_i lambda^2 / (lambda^2 - C_i)`` with ``lambda`` in micrometres and
``C_i`` in square micrometres.

Sources
-------
- N-BK7, N-SF11: SCHOTT optical glass data sheets (Sellmeier coefficients as published by
  SCHOTT AG, valid 0.3-2.5 um and 0.37-2.5 um).
- Fused silica: I. H. Malitson, "Interspecimen comparison of the refractive index of fused
  silica", J. Opt. Soc. Am. 55, 1205 (1965); valid 0.21-3.71 um.

At 632.8 nm these give n = 1.51509 (N-BK7), 1.45702 (fused silica), 1.77862 (N-SF11).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cornersim.errors import CornersimError

#: The default working wavelength, nm (helium-neon laser line).
DEFAULT_WAVELENGTH_NM = 632.8


@dataclass(frozen=True)
class Glass:
    """A glass with a three-term Sellmeier dispersion formula.

    Parameters
    ----------
    name : str
    B : tuple of float
        Sellmeier oscillator strengths (dimensionless).
    C : tuple of float
        Sellmeier resonance wavelengths squared, um^2.
    range_nm : tuple of float
        Wavelength range (nm) over which the formula is documented.
    source : str
        Where the coefficients come from.
    """

    name: str
    B: tuple[float, float, float]
    C: tuple[float, float, float]
    range_nm: tuple[float, float]
    source: str

    def index(self, wavelength_nm: float) -> float:
        """Refractive index at ``wavelength_nm`` (nm).

        Raises
        ------
        CornersimError
            If the wavelength is not finite or outside the formula's documented range.
        """
        lam = float(wavelength_nm)
        lo, hi = self.range_nm
        if not np.isfinite(lam) or not lo <= lam <= hi:
            raise CornersimError(
                f"wavelength {wavelength_nm} nm is outside the range {lo:g}-{hi:g} nm "
                f"of the {self.name} dispersion formula"
            )
        l2 = (lam * 1e-3) ** 2
        n2 = 1.0 + sum(b * l2 / (l2 - c) for b, c in zip(self.B, self.C, strict=True))
        return float(np.sqrt(n2))


GLASSES: dict[str, Glass] = {
    "N-BK7": Glass(
        "N-BK7",
        (1.03961212, 0.231792344, 1.01046945),
        (0.00600069867, 0.0200179144, 103.560653),
        (300.0, 2500.0),
        "SCHOTT data sheet N-BK7",
    ),
    "fused-silica": Glass(
        "fused-silica",
        (0.6961663, 0.4079426, 0.8974794),
        (0.0684043**2, 0.1162414**2, 9.896161**2),
        (210.0, 3710.0),
        "Malitson, J. Opt. Soc. Am. 55, 1205 (1965)",
    ),
    "N-SF11": Glass(
        "N-SF11",
        (1.73759695, 0.313747346, 1.89878101),
        (0.013188707, 0.0623068142, 155.23629),
        (370.0, 2500.0),
        "SCHOTT data sheet N-SF11",
    ),
}

#: Accepted alternative spellings (lower case) of the glass names.
_ALIASES = {"bk7": "N-BK7", "n-bk7": "N-BK7", "fused-silica": "fused-silica",
            "fused_silica": "fused-silica", "silica": "fused-silica", "fusedsilica": "fused-silica",
            "sio2": "fused-silica", "n-sf11": "N-SF11", "sf11": "N-SF11"}


def get_glass(name: str) -> Glass:
    """Look a glass up by name (case-insensitive; e.g. ``N-BK7``, ``fused-silica``)."""
    key = _ALIASES.get(str(name).strip().lower())
    if key is None:
        raise CornersimError(
            f"unknown glass {name!r}; known glasses: {', '.join(sorted(GLASSES))}"
        )
    return GLASSES[key]


def refractive_index(name: str, wavelength_nm: float = DEFAULT_WAVELENGTH_NM) -> float:
    """Refractive index of the named glass at ``wavelength_nm`` (nm)."""
    return get_glass(name).index(wavelength_nm)
