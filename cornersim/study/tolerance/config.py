"""What the tolerance study varies: the imperfections, their magnitudes and the poses.

Each :class:`Imperfection` turns one magnitude (in its unit) into the real corner that makes
the image (``true``) and the corner the solvers are told (``assumed``); every other property is
the ideal seed corner's. The bias of a row is measured against the ``reference`` corner: the
ideal one for every imperfection but the apex offset, whose hexagonal cut is itself not the
solvers' triangle; there the bias is the change of the solved angles against the same cut
centred on the apex (the cut's own bias is reported beside it).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

from cornersim.errors import CornersimError
from solver.cube_corner import DEFAULT_L_MM, DEFAULT_N, CubeCorner

#: The study's poses (phi, theta, gamma), degrees: three tilts, one generic azimuth and roll.
POSES_DEG = ((20.0, 10.0, 7.0), (20.0, 20.0, 7.0), (20.0, 35.0, 7.0))
#: Height of the mount's plane above the entrance face, mm (an SMR-like housing).
MOUNT_HEIGHT_MM = 2.0
#: Largest apex offset studied, mm: the hexagonal cut is sized so that it fits the triangle
#: with this offset in any direction.
APEX_OFFSET_MAX_MM = 0.1


@dataclass(frozen=True)
class Imperfection:
    """One imperfection of the study.

    Attributes
    ----------
    name, unit, label : str
        Key in the table, unit of the magnitude, plot/table text.
    magnitudes, quick : tuple of float
        Magnitudes of the full and the ``--quick`` run; the first is the perfect corner
        (0, or for the mount a hole that clips nothing).
    true, assumed, reference : callable (magnitude, l mm, n) -> CubeCorner
        The corner in the image, the corner the solvers assume, the corner whose solved
        angles the bias is measured against (None: the truth).
    """

    name: str
    unit: str
    label: str
    magnitudes: tuple[float, ...]
    quick: tuple[float, ...]
    true: Callable[[float, float, float], CubeCorner]
    assumed: Callable[[float, float, float], CubeCorner] = field(
        default=lambda m, ln, n: CubeCorner(ln, n))
    reference: Callable[[float, float, float], CubeCorner] | None = None


def hex_diameter(l: float) -> float:  # noqa: E741
    """Across-flats width of the apex-offset study's hexagonal cut, mm: the largest that
    holds an offset of :data:`APEX_OFFSET_MAX_MM` in any direction (``2 (d - t_max)``)."""
    return 2.0 * (l / math.sqrt(2.0) - APEX_OFFSET_MAX_MM)


def imperfections(defocus_note: str = "") -> tuple[Imperfection, ...]:
    """The study's imperfections, in table order."""
    return (
        Imperfection("dihedral_all", "arcsec", "dihedral errors (d, d, d)",
                     (0.0, 1.0, 2.0, 5.0, 10.0), (0.0, 10.0),
                     lambda m, ln, n: CubeCorner(ln, n, dihedral_errors_arcsec=(m, m, m))),
        Imperfection("dihedral_one", "arcsec", "dihedral error (d, 0, 0)",
                     (0.0, 1.0, 2.0, 5.0, 10.0), (0.0, 10.0),
                     lambda m, ln, n: CubeCorner(ln, n, dihedral_errors_arcsec=(m, 0.0, 0.0))),
        Imperfection("edge_chamfer", "mm", "chamfer of the dihedral edges",
                     (0.0, 0.05, 0.1, 0.2, 0.3), (0.0, 0.3),
                     lambda m, ln, n: CubeCorner(ln, n, chamfer_mm=m)),
        Imperfection("entrance_border", "mm", "chamfer of the entrance face's border",
                     (0.0, 0.05, 0.1, 0.2, 0.3), (0.0, 0.3),
                     lambda m, ln, n: CubeCorner(ln, n, entrance_chamfer_mm=m)),
        Imperfection("apex_offset", "mm", "apex offset (body +x), hex cut",
                     (0.0, 0.025, 0.05, 0.1), (0.0, 0.1),
                     lambda m, ln, n: CubeCorner(ln, n, cut="hex", diameter_mm=hex_diameter(ln),
                                                apex_offset_mm=(m, 0.0)),
                     reference=lambda m, ln, n: CubeCorner(ln, n, cut="hex",
                                                          diameter_mm=hex_diameter(ln))),
        Imperfection("wedge", "arcsec", "entrance-face wedge (azimuth 0)",
                     (0.0, 5.0, 10.0, 20.0, 30.0), (0.0, 30.0),
                     lambda m, ln, n: CubeCorner(ln, n, wedge_arcsec=m)),
        Imperfection("wedge_az90", "arcsec", "entrance-face wedge (azimuth 90)",
                     (0.0, 5.0, 10.0, 20.0, 30.0), (0.0, 30.0),
                     lambda m, ln, n: CubeCorner(ln, n, wedge_arcsec=m, wedge_azimuth_deg=90.0)),
        Imperfection("index_error", "-", "error of the assumed n",
                     (0.0, 0.001, 0.002, 0.005, 0.01), (0.0, 0.01),
                     lambda m, ln, n: CubeCorner(ln, n),
                     assumed=lambda m, ln, n: CubeCorner(ln, n + m)),
        Imperfection("length_error", "mm", "error of the assumed l",
                     (0.0, 0.01, 0.02, 0.05, 0.1), (0.0, 0.1),
                     lambda m, ln, n: CubeCorner(ln, n),
                     assumed=lambda m, ln, n: CubeCorner(ln + m, n)),
        Imperfection("mount", "mm", f"mount hole diameter (height {MOUNT_HEIGHT_MM:g} mm)",
                     (40.0, 26.0, 24.0, 22.0, 20.0), (40.0, 22.0),
                     lambda m, ln, n: CubeCorner(ln, n, mount_diameter_mm=m,
                                                mount_height_mm=MOUNT_HEIGHT_MM)),
    )


@dataclass(frozen=True)
class ToleranceConfig:
    """What the study runs. Lengths mm, angles degrees.

    ``defocus_mm`` and ``acceptance_deg`` are the telecentric camera's focus error and
    acceptance half-angle, which turn the dihedral errors' sub-beam tilts into image shifts.
    ``images`` adds the rasterised exact images solved from pixels
    (:mod:`cornersim.study.tolerance.image`).
    """

    l: float = DEFAULT_L_MM  # noqa: E741
    n: float = DEFAULT_N
    poses_deg: tuple[tuple[float, float, float], ...] = POSES_DEG
    defocus_mm: float = 1.0
    acceptance_deg: float = 1.0
    quick: bool = False
    only: tuple[str, ...] = ()
    images: bool = False

    def validate(self) -> None:
        """One-line :class:`CornersimError` for a bad setting."""
        for name, v in (("--l", self.l), ("--n", self.n), ("--acceptance", self.acceptance_deg)):
            if not (math.isfinite(v) and v > 0):
                raise CornersimError(f"{name} must be a positive number, got {v:g}")
        if not self.n > 1:
            raise CornersimError(f"--n must be > 1 (a solid corner), got {self.n:g}")
        if not math.isfinite(self.defocus_mm):
            raise CornersimError(f"--defocus must be a finite length in mm, got {self.defocus_mm}")
        names = {imp.name for imp in imperfections()}
        bad = [o for o in self.only if o not in names]
        if bad:
            raise CornersimError(f"--only: unknown imperfection {bad[0]!r} (one of "
                                 f"{', '.join(sorted(names))})")
        for phi, theta, gamma in self.poses_deg:
            if not (0.0 <= theta < 60.0) or not all(map(math.isfinite, (phi, gamma))):
                raise CornersimError(f"pose theta must be in [0, 60) deg, got {theta:g}")

    def selected(self) -> tuple[Imperfection, ...]:
        """The imperfections this run studies."""
        return tuple(i for i in imperfections() if not self.only or i.name in self.only)
