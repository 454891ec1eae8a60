"""The records the solve entry points return: one JSON-ready dict per image.

A record is ``"ok"`` (angles, rotation, normal, bounds, residual, note, apex) or ``"error"``
(the reason, one line); :func:`guarded_record` is the contract of every entry point: a
record, never a traceback. Used by :mod:`solver.solve`, the outline and band solvers, the CLI
and ``cornersim``'s pipeline.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from solver.conventions import ARCSEC_PER_RAD
from solver.errors import SolverError
from solver.invert import (
    AMBIGUOUS_TILT,
    EXCESS_RESIDUAL,
    MISFIT,
    STATUS_TEXT,
    THETA_ZERO,
    InversionResult,
)
from solver.measure import PolygonMeasurement

if TYPE_CHECKING:
    from solver.solve import SolveOptions


def error_record(name: str, method: str, message: str) -> dict:
    """The record of an image that could not be solved."""
    return {
        "image": name, "status": "error", "error": message, "method": method,
        "phi_deg": None, "theta_deg": None, "gamma_deg": None, "rotation": None,
        "normal": None, "sigma_arcsec": {"phi": None, "theta": None, "gamma": None},
        "residual_px": None, "edges_used": None, "note": None, "apex_mm": None,
        "apex_sigma_mm": None,
    }


#: Statuses of a good solve whose message goes into the record's ``note``.
NOTE_STATUSES = (THETA_ZERO, AMBIGUOUS_TILT, EXCESS_RESIDUAL)


def status_note(status: int, chi2: float | None = None, dof: int | None = None) -> str | None:
    """The ``note`` of a good solve with this inversion status (None for plain OK); an
    :data:`EXCESS_RESIDUAL` note carries ``chi2`` and ``dof`` when given."""
    status = int(status)
    if status not in NOTE_STATUSES:
        return None
    text = STATUS_TEXT[status]
    if status == EXCESS_RESIDUAL and chi2 is not None and dof is not None:
        text += f" (chi2 {float(chi2):.4g} for {int(dof)} dof)"
    return text


def clipped_note(m: PolygonMeasurement) -> str | None:
    """The ``note`` of a polygon cut by the image border (None if it is not)."""
    if not m.frame_edges:
        return None
    return (f"polygon cut by the image border ({m.frame_edges} border edge(s) dropped): "
            f"solved from the {m.n_edges} edges that remain")


def join_notes(*notes: str | None) -> str | None:
    """The notes that are not None, joined by '; ' (None if there are none)."""
    kept = [n for n in notes if n]
    return "; ".join(kept) if kept else None


def _num(x: float) -> float | None:
    x = float(x)
    return x if np.isfinite(x) else None


def ok_record(name, method, phi, theta, gamma, R, sigma, residual_px, edges,
               note: str | None = None, apex=None, apex_sigma=None) -> dict:
    return {
        "image": name, "status": "ok", "error": None, "method": method,
        "phi_deg": float(np.rad2deg(phi)), "theta_deg": float(np.rad2deg(theta)),
        "gamma_deg": float(np.rad2deg(gamma)),
        "rotation": np.asarray(R, float).tolist(), "normal": np.asarray(R)[:, 2].tolist(),
        "sigma_arcsec": {
            k: (None if sigma is None else _num(sigma[i] * ARCSEC_PER_RAD))
            for i, k in enumerate(("phi", "theta", "gamma"))
        },
        "residual_px": _num(residual_px), "edges_used": int(edges), "note": note,
        "apex_mm": None if apex is None else [float(v) for v in apex],
        "apex_sigma_mm": None if apex_sigma is None else [_num(v) for v in apex_sigma],
    }


def inversion_record(name: str, r: InversionResult, k: int, m: PolygonMeasurement,
                     options: SolveOptions) -> dict:
    """The record of row ``k`` of an lsq inversion of measurement ``m``."""
    if not bool(r.ok[k]):
        return error_record(name, "lsq", failure_text(int(r.status[k]), m, options))
    sig_t = np.sqrt(np.maximum(np.diagonal(r.t_cov[k]), 0.0))
    note = status_note(r.status[k], r.chi2[k], r.dof[k])
    if int(r.status[k]) == EXCESS_RESIDUAL:
        note += blur_hint(m, options)
    note = join_notes(clipped_note(m), note)
    return ok_record(name, "lsq", r.phi[k], r.theta[k], r.gamma[k], r.R[k], r.sigma[k],
                      r.residual_mm[k] / options.pixel_mm, r.edges_used[k], note,
                      r.t_xy[k], sig_t if options.free_translation else None)


#: Median reduced chi^2 of the edge fits above which the edges are not box-pixel edges. A
#: fit of the right model has chi^2/dof near 1 (its spread over an edge's hundreds of pixels
#: is ~0.1); measured: 0.2-1.0 unblurred, 60 to 6e7 for Gaussian blurs of 0.8-3 px.
BLURRED_EDGE_CHI2 = 4.0


def blur_hint(m: PolygonMeasurement, options: SolveOptions) -> str:
    """The ``--blur`` suggestion for edges wider than box-pixel edges with no blur in the edge
    model ('' otherwise)."""
    if options.blur_sigma_px > 0 or not m.edges:
        return ""
    red = float(np.median([e.chi2 / max(e.n_pixels - 2, 1) for e in m.edges]))
    if red > BLURRED_EDGE_CHI2:
        return (f"; the edges are wider than box-pixel edges (edge-fit chi2/dof {red:.3g}): "
                "if the optics blur the image, give the blur with --blur SIGMA_PX")
    return ""


def failure_text(status: int, m: PolygonMeasurement, options: SolveOptions) -> str:
    """The message of a failed inversion; a misfit of edges wider than box pixels, with no
    blur in the edge model, suggests ``--blur``."""
    text = STATUS_TEXT[status]
    if status != MISFIT:
        return text
    return text + blur_hint(m, options)


def negative_hint(exc: SolverError, pixels: NDArray) -> SolverError:
    """``exc``, with a note first if the image holds negative values (an irradiance image
    cannot), since they, not the geometry, are then the likely cause."""
    neg = int(np.count_nonzero(pixels < 0)) if pixels.dtype.kind == "f" else 0
    if neg == 0:
        return exc
    return SolverError(f"the image has {neg} negative pixel values (min "
                       f"{float(np.min(pixels)):.4g}), which an irradiance image cannot have; "
                       f"the measurement then failed: {exc}")


def guarded_record(work: Callable[[], dict], name: str, method: str) -> dict:
    """``work()``'s record, or the error record of whatever it raised (never raises).

    The contract of every solve entry point: a record, never a traceback.
    """
    try:
        return work()
    except SolverError as exc:
        return error_record(name, method, str(exc))
    except MemoryError:
        return error_record(name, method, "out of memory (image too large?)")
    except Exception as exc:  # noqa: BLE001 - the contract: a record, never a traceback
        return error_record(name, method, f"internal error: {type(exc).__name__}: {exc}")
