"""Physical optics of the telecentric imaging lens: diffraction at the stop and defocus.

Pure numpy/scipy. Lengths are millimetres (object space), wavelengths nanometres in the
public parameters, spatial frequencies cycles/mm. See docs/optics.md for the formulas.
"""

import importlib

#: Where each public name lives; imported on first use (PEP 562) so that reading a default
#: (``solver.optics.system.DEFAULT_NA``) does not load scipy for a command line's ``--help``.
_HOMES = {
    "apex_exit_world": "depth", "defocus_map": "depth", "face_defocus_mm": "depth",
    "EdgeSpread": "edge", "esf_exact": "edge", "lsf_exact": "edge",
    "DEFAULT_DEPTH_TOL": "expansion", "DepthExpansion": "expansion",
    "depth_expansion": "expansion",
    "MARGIN_COHERENT": "system", "MARGIN_INCOHERENT": "system",
    "OpticalSystem": "system", "OpticsError": "system", "supersampling_factor": "system",
    "na_from_acceptance_deg": "system",
    "coherent_atf": "transfer", "defocus_phase": "transfer", "optics_transfer": "transfer",
    "otf_autocorrelation_fft": "transfer", "otf_grid": "transfer",
    "otf_incoherent_focus": "transfer", "otf_slice": "transfer",
}

__all__ = sorted(_HOMES)


def __getattr__(name: str):
    """The public name ``name``, imported from its module on first use."""
    if name not in _HOMES:
        raise AttributeError(f"module 'solver.optics' has no attribute {name!r}")
    value = getattr(importlib.import_module(f"solver.optics.{_HOMES[name]}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_HOMES})
