"""Physical optics of the telecentric imaging lens: diffraction at the stop and defocus.

Pure numpy/scipy. Lengths are millimetres (object space), wavelengths nanometres in the
public parameters, spatial frequencies cycles/mm. See docs/optics.md for the formulas.
"""

from solver.optics.depth import apex_exit_world, defocus_map, face_defocus_mm
from solver.optics.edge import EdgeSpread, esf_exact, lsf_exact
from solver.optics.expansion import DEFAULT_DEPTH_TOL, DepthExpansion, depth_expansion
from solver.optics.system import OpticalSystem, OpticsError
from solver.optics.transfer import (
    coherent_atf,
    defocus_phase,
    optics_transfer,
    otf_autocorrelation_fft,
    otf_grid,
    otf_incoherent_focus,
    otf_slice,
)

__all__ = [
    "DEFAULT_DEPTH_TOL",
    "DepthExpansion",
    "depth_expansion",
    "EdgeSpread",
    "apex_exit_world",
    "defocus_map",
    "face_defocus_mm",
    "OpticalSystem",
    "OpticsError",
    "coherent_atf",
    "defocus_phase",
    "esf_exact",
    "lsf_exact",
    "otf_autocorrelation_fft",
    "otf_grid",
    "otf_incoherent_focus",
    "optics_transfer",
    "otf_slice",
]
