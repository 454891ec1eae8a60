"""The Jones reference for a renderer test: each sector's level for a pose and options.

Joins the parsed options (:mod:`cornersim.polarization.options`), the project's glass and
metal data (:mod:`cornersim.render.glass`, :mod:`cornersim.render.coatings`) and the numpy
Jones calculus of :mod:`solver.polarization` (which knows nothing of cornersim).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from cornersim.errors import CornersimError
from cornersim.polarization.options import Analyzer, SourcePolarization, WavePlate
from cornersim.render.coatings import check_coating, metal_index
from cornersim.render.glass import DEFAULT_WAVELENGTH_NM
from solver.polarization.elements import (
    UNPOLARIZED,
    circular_state,
    coherency,
    linear_state,
    polarizer,
    quarter_wave,
)
from solver.polarization.jones import ENTRANCES
from solver.polarization.sectors import sector_levels


def back_face_index(coating: str, wavelength_nm: float = DEFAULT_WAVELENGTH_NM
                    ) -> complex | None:
    """What lies behind the back faces: ``None`` (air) for ``tir``, else the metal's ``n + ik``."""
    check_coating(coating)
    return None if coating == "tir" else metal_index(coating, wavelength_nm)


def source_coherency(polarization: SourcePolarization) -> NDArray[np.complex128]:
    """Coherency matrix (unit irradiance) of the source state."""
    if polarization.kind == "unpolarized":
        return UNPOLARIZED.copy()
    if polarization.kind == "circular":
        return coherency(circular_state())
    if polarization.kind == "linear":
        return coherency(linear_state(np.deg2rad(polarization.angle_deg)))
    raise CornersimError(f"unknown source polarization {polarization.kind!r}")


def path_matrices(analyzer: Analyzer, waveplate: WavePlate | None = None
                  ) -> tuple[NDArray[np.complex128], NDArray[np.complex128]]:
    """Jones matrices ``(outgoing, returning)`` of the elements (docs/polarization.md).

    ``linear``: a polariser in front of the camera, the wave plate (if any) before it on the
    way back. ``pbs``: the beam splitter passes ``angle`` to the cube corner and reflects
    ``angle + 90`` to the camera; the wave plate sits between it and the cube corner and is
    crossed both ways. ``none``: only the wave plate, on the way back.
    """
    eye = np.eye(2, dtype=complex)
    W = eye if waveplate is None else quarter_wave(np.deg2rad(waveplate.angle_deg))
    if analyzer.kind == "none":
        return eye, W
    angle = np.deg2rad(analyzer.angle_deg)
    if analyzer.kind == "linear":
        return eye, polarizer(angle) @ W
    if analyzer.kind == "pbs":
        return W @ polarizer(angle), polarizer(angle + 0.5 * np.pi) @ W
    raise CornersimError(f"unknown analyzer {analyzer.kind!r}")


def sector_intensities(R: ArrayLike, n: float, coating: str = "tir",
                       wavelength_nm: float = DEFAULT_WAVELENGTH_NM,
                       polarization: SourcePolarization | None = None,
                       analyzer: Analyzer | None = None, waveplate: WavePlate | None = None,
                       entrance: str = "fresnel") -> dict[tuple[int, int, int], float]:
    """First-pass level of each sector relative to the source irradiance.

    Parameters
    ----------
    R : array_like, shape (3, 3)
        Body-to-world rotation.
    n : float
        Glass index at ``wavelength_nm`` (e.g. ``cornersim.render.glass.refractive_index``).
    coating : {"tir", "silver", "aluminium"}
    wavelength_nm : float
        Wavelength, nm (chooses the metal's index).
    polarization, analyzer, waveplate
        The parsed options (default: unpolarized, no analyzer, no wave plate).
    entrance : {"fresnel", "ar"}
        Entrance face uncoated (Fresnel s/p) or with the ideal AR coating.

    Returns
    -------
    dict
        ``{trip: level}``; ``solver.polarization.sectors.sector_of_image_points`` tells which
        image points belong to which trip.
    """
    if entrance not in ENTRANCES[:2]:
        raise CornersimError(f"entrance must be fresnel or ar, got {entrance!r}")
    outgoing, returning = path_matrices(analyzer or Analyzer(), waveplate)
    return sector_levels(R, n, source_coherency(polarization or SourcePolarization()),
                         back_face_index(coating, wavelength_nm), entrance, outgoing,
                         returning)
