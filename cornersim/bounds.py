"""The Cramér–Rao bound of a labelled sample: the sensor's noise terms and one bound per label.

The bound is that of the label's own corner (:func:`solver.sidecar.cube_of`), by the model
:func:`corner_model` picks for it: :mod:`solver.crb`'s (pixel coverage of the exact forward
model's polygon at the label's apex position, or its image through the label's
diffraction-limited optics where the label has them), or :func:`solver.crb_cut.crb_cut`'s (the
corner's exact region: round and hex cuts, mounts, chamfer bands; the observable angles), the
levels ``A`` and ``B`` as nuisance parameters, with the apex position a nuisance too
(``apex``, :data:`FREE_APEX`: how the solver's default ``lsq`` solves) or known
(:data:`KNOWN_APEX`: ``--apex-on-axis``, and the methods ``paper`` and ``edge-lines``, which
take the apex on the axis), with the sample's own sensor: shot noise, read noise with DSNU,
dark current, PRNU and quantisation. The light level ``A`` is the electrons of a lit pixel:
the median of the lit part (above half the maximum) of the sample's irradiance, times the
sensor's electrons at unit irradiance. Used by ``cornersim validate``, ``cornersim score``
and the pixel-size study.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

#: Standard deviation of the Gaussian closest to the Airy core, in units of lambda N.
AIRY_GAUSSIAN_SIGMA = 0.42
#: The kinds of bound (the reports' ``bound_apex``): the apex position fitted or known.
FREE_APEX, KNOWN_APEX = "free", "known"


def bound_apex(method: str, apex_on_axis: bool = False) -> str:
    """The kind of bound that matches a solve: :data:`FREE_APEX` for ``lsq`` (its default
    fits the apex), :data:`KNOWN_APEX` with ``apex_on_axis`` or for the methods that take the
    apex on the axis (``paper``, ``edge-lines``)."""
    return FREE_APEX if method == "lsq" and not apex_on_axis else KNOWN_APEX


def blur_sigma_px(sensor: dict[str, Any] | None) -> float:
    """The optics blur the solver's edge model should assume for a sensor block, pixels.

    A Gaussian PSF is passed as it is; an Airy PSF as its closest Gaussian,
    ``sigma = 0.42 lambda N`` (converted to pixels with the sensor's pixel pitch).
    """
    params = (sensor or {}).get("parameters", {})
    if params.get("psf") == "gaussian":
        return float(params.get("psf_sigma_px", 0.0))
    if params.get("psf") == "airy":
        sigma_mm = AIRY_GAUSSIAN_SIGMA * params["wavelength_nm"] * 1e-6 * params["f_number"]
        return sigma_mm / params["pixel_pitch_mm"]
    return 0.0


def noise_terms(sensor: Any) -> dict[str, float]:
    """Per-pixel noise of a sensor in electrons for :func:`solver.crb.fisher_bound`.

    Parameters
    ----------
    sensor : cornersim.sensor.SensorParams
        The sensor as used (after any exposure scale).

    Returns
    -------
    dict
        ``read_e`` (read noise with DSNU, e- RMS), ``dark_e`` (dark electrons per pixel),
        ``prnu`` (a fraction) and ``quant_e`` (quantisation step, e- per DN).
    """
    return {
        "read_e": math.hypot(sensor.dark_noise_e, sensor.dsnu_e),
        "dark_e": sensor.dark_current_e_per_s * sensor.exposure_time_s,
        "prnu": sensor.prnu_percent / 100.0,
        "quant_e": 1.0 / sensor.system_gain_dn_per_e,
    }


def lit_level(irradiance: NDArray) -> float:
    """Median irradiance of the lit pixels (above half the maximum); 0 for a dark image."""
    img = np.asarray(irradiance)
    lit = img[img > 0.5 * float(img.max())] if img.size else img
    return float(np.median(lit)) if lit.size else 0.0


#: The bound models (:func:`label_bound`'s ``bound_model``): the corner's returned polygon
#: (:mod:`solver.crb`, through the label's optics where it has them); that polygon less the
#: chamfer's dark bands as strips (:func:`solver.edge_lines.band_image.chamfered_coverage`,
#: geometric image); the corner's exact region (:func:`solver.crb_cut.crb_cut`, geometric or
#: through incoherent optics: cuts, mounts, the bands, dihedral errors; the observable angles).
POLYGON_MODEL, STRIPS_MODEL, REGION_MODEL = "polygon", "polygon less bands", "region"


#: The report's words for each model (``{through}``: how the optics enter, or nothing).
MODEL_TEXT = {
    POLYGON_MODEL: "solver.crb: exact pixel coverage{through}",
    STRIPS_MODEL: "solver.crb: exact pixel coverage of the polygon less the chamfer's bands",
    REGION_MODEL: "solver.crb_cut: exact pixel coverage of the corner's region{through}, the "
                  "observable angles only",
}


def models_text(models: list[str | None], through: str = "") -> str:
    """The report's words for the bound models of some samples, in :data:`MODEL_TEXT`'s order
    (the polygon's where no sample names one)."""
    used = [m for m in MODEL_TEXT if m in models] or [POLYGON_MODEL]
    return "; ".join(MODEL_TEXT[m].format(through=through) for m in used)


def omissions_text(omits: list[str]) -> str | None:
    """What the bounds of some samples leave out (each sample's omissions joined by ``"; "``),
    each with its count of samples; None where none leaves anything out."""
    count: dict[str, int] = {}
    for what in (w for o in omits for w in o.split("; ") if w):
        count[what] = count.get(what, 0) + 1
    return "; ".join(f"{k} ({v} of {len(omits)} samples)"
                     for k, v in sorted(count.items())) or None


def corner_model(cube: Any, system: Any = None, blur_px: float = 0.0
                 ) -> tuple[str | None, tuple[str, ...]]:
    """Which bound models a corner, and what of the corner and its image it leaves out.

    The triangle without chamfer bands, dihedral errors or a mount (solid or hollow, with an
    entrance border, a wedge) is its polygon, in any light. Any other corner is its exact
    region where that model applies: the geometric image without a sensor PSF, or
    incoherent optics. Otherwise (coherent light, or a sensor PSF on the geometric image) a
    straight outline is its polygon (less its bands as strips: a chamfered triangle with a
    PSF), leaving out what the polygon lacks; a round cut or a mount is its region without
    the PSF, and in coherent light has no bound.

    Parameters
    ----------
    cube : solver.cube_corner.CubeCorner
        The label's corner (:func:`solver.sidecar.cube_of`).
    system : solver.optics.OpticalSystem, optional
        The label's diffraction-limited optics (None: the geometric image).
    blur_px : float
        The sensor's PSF as a Gaussian sigma, pixels (:func:`blur_sigma_px`; 0: none).

    Returns
    -------
    (str or None, tuple of str)
        One of :data:`POLYGON_MODEL`, :data:`STRIPS_MODEL`, :data:`REGION_MODEL`, or None (no
        bound); and what the bound leaves out (empty: the label's corner and image as the
        model has them), or why there is none.
    """
    from solver.forward_dihedral_region import supported

    coherent = system is not None and system.coherent
    psf = system is None and blur_px > 0
    curved = cube.cut == "round" or cube.mount_diameter_mm is not None
    bands, dihedral = cube.chamfer_mm > 0, any(cube.dihedral_errors_arcsec)
    if cube.cut == "triangle" and not (curved or bands or dihedral):
        return POLYGON_MODEL, ()
    if not coherent and (curved or not psf):
        omits = ["the sensor's PSF (the unblurred image)"] if psf else []
        if dihedral and not supported(cube):
            omits.append("the dihedral errors (the ideal faces' region)")
        return REGION_MODEL, tuple(omits)
    if curved:
        what = "a round cut" if cube.cut == "round" else "a mount"
        return None, (f"no bound models coherent light through {what}",)
    omits = []
    model = STRIPS_MODEL if bands and psf and cube.cut == "triangle" else POLYGON_MODEL
    if bands and model == POLYGON_MODEL:
        omits.append("the chamfer's dark bands (the polygon)")
    if dihedral:
        omits.append("the dihedral errors (the ideal faces' polygon)")
    return model, tuple(omits)


def region_sigmas(bound: Any, R: NDArray) -> dict[str, float]:
    """:func:`solver.crb_cut.crb_cut`'s bound scored like errors, as
    :meth:`solver.crb.CRBResult.sigmas` (radians).

    The normal ``R z = (cos phi sin theta, sin phi sin theta, cos theta)`` moves by
    ``sin theta`` per radian of phi and by 1 per radian of theta, at right angles: its RMS
    error is bounded by ``sqrt(sin^2 theta var(phi) + var(theta))``. The geodesic error's bound
    is ``sqrt(trace cov(omega))`` with ``cov(omega) = K^-1 cov(angles) K^-T``
    (``K = d(phi, theta, gamma) / d omega``, :func:`solver.crb.angle_jacobian`); NaN where the
    roll is not observable (no finite bound), as ``gamma``; every entry NaN where an observable
    angle's variance is not positive (a singular Fisher matrix).
    """
    from solver.conventions import angles_from_rotation
    from solver.crb import angle_jacobian

    theta = float(angles_from_rotation(R)[1])
    cov = np.asarray(bound.cov, float)
    if not np.all(np.diag(cov) > 0):  # a singular Fisher matrix: no finite bound, not 0
        nan = float("nan")
        return dict.fromkeys(("phi", "theta", "gamma", "geodesic", "normal"), nan)
    normal = math.sqrt(math.sin(theta) ** 2 * cov[0, 0] + cov[1, 1])
    geodesic = float("nan")
    if len(bound.observable) == 3:
        k_inv = np.linalg.inv(angle_jacobian(R))
        geodesic = float(np.sqrt(max(np.trace(k_inv @ cov @ k_inv.T), 0.0)))
    sig = [float(v) for v in bound.sigma]
    return {"phi": sig[0], "theta": sig[1], "gamma": sig[2], "geodesic": geodesic,
            "normal": normal}


def label_bound(label: dict[str, Any], level: float, bound: bool = True,
                apex: str = FREE_APEX) -> dict[str, Any]:
    """The bound of one dataset sample from its label and its light level.

    The bound is that of the label's own corner (:func:`solver.sidecar.cube_of`: the cut,
    hollow or solid, chamfers, dihedral errors, wedge, mount), by the model
    :func:`corner_model` picks: its polygon (the triangle, hollow or not, with an entrance
    border, a wedge), its exact region (round and hex cuts, mounts, chamfer bands, dihedral
    errors), whose bound covers the observable angles only (a round cut's roll is not:
    ``gamma`` and ``geodesic`` NaN), or where that model does not apply (coherent light, a
    sensor PSF) the polygon (less its bands as strips) without what it lacks, which
    ``bound_omits`` says.

    Parameters
    ----------
    label : dict
        The sample's label (pose ``R``, ``pixel_mm``, ``width``, ``height``,
        ``image_center_mm``, ``l_mm``, ``n``, ``cube`` where the corner is not the ideal
        triangle, the ``sensor`` block and, where the image is diffraction-limited, the
        ``optics`` block: the bound is then taken through those optics, with the face's
        defocus and, for coherent light, the ghost's phase ``ghost_phase_rad``,
        :func:`solver.crb_optics.optics_image_jacobian`; for a region,
        :class:`solver.outline.optics.OpticsFrame`).
    level : float
        The lit level of the sample's irradiance (:func:`lit_level` of its linear EXR).
    bound : bool
        Compute the bound (False: only ``bright_e``, ``sigma`` None).
    apex : str
        :data:`FREE_APEX` (default): the apex position is a nuisance parameter, as the solver's
        default fits it; :data:`KNOWN_APEX`: it is known (the solver's ``--apex-on-axis``).
        Either way the image is the one with the label's apex (``t_mm``).

    Returns
    -------
    dict
        ``bright_e`` (electrons of a lit pixel) and ``sigma`` (the bounds scored like errors,
        radians: ``phi`` (NaN below 1 degree of tilt), ``theta``, ``gamma``, ``geodesic``,
        ``normal``; NaN where not observable), or ``sigma`` None where there is no bound: a
        noise-free sensor (no noise, no finite bound), an image with no lit pixel, a corner
        no bound models; ``apex``, the kind of bound; ``bound_model`` (:func:`corner_model`;
        None with ``sigma`` None) and ``bound_omits`` (what the bound leaves out, or why there
        is none).
    """
    from cornersim.sensor import SensorParams
    from solver.crb import fisher_bound, image_jacobian, jacobian_of
    from solver.optics import OpticalSystem
    from solver.pixel_grid import PixelGrid
    from solver.sidecar import cube_of, label_values

    if apex not in (FREE_APEX, KNOWN_APEX):
        raise ValueError(f"apex must be {FREE_APEX!r} or {KNOWN_APEX!r}, got {apex!r}")
    free = apex == FREE_APEX
    block = label["sensor"]
    sensor = SensorParams(**block["parameters"])
    bright_e = float(level) * float(block["electrons_at_unit_irradiance"])
    out: dict[str, Any] = {"bright_e": bright_e, "sigma": None, "apex": apex,
                           "bound_model": None, "bound_omits": ()}
    if not bound or sensor.noise_free or not bright_e > 0:
        return out
    values = label_values(label)
    cube = cube_of(values)
    cx, cy = label["image_center_mm"]
    grid = PixelGrid(int(label["width"]), int(label["height"]), float(label["pixel_mm"]),
                     float(cx), float(cy))
    fields = values.get("optics")
    system = OpticalSystem(**fields) if fields is not None else None
    blur = None if system is not None else blur_sigma_px(block)
    model, omits = corner_model(cube, system, blur or 0.0)
    out["bound_omits"] = omits
    if model is None:
        return out
    R = np.asarray(label["R"], float)
    t_xy = np.asarray(label.get("t_mm", (0.0, 0.0))[:2], float)
    noise = noise_terms(sensor)
    if model == REGION_MODEL:
        from solver.crb_cut import crb_cut

        cut = crb_cut(R, grid, bright_e, cube, dark_e=noise["dark_e"],
                      read_noise_e=noise["read_e"], quant_step_e=noise["quant_e"], t_xy=t_xy,
                      free_translation=free, system=system, prnu=noise["prnu"])
        return {**out, "sigma": region_sigmas(cut, R), "bound_model": model}
    if model == STRIPS_MODEL:
        from solver.edge_lines.band_image import chamfered_coverage

        jac = jacobian_of(lambda Rk, t: chamfered_coverage(Rk, cube, grid, t), R, cube.l, t_xy,
                          translation=free)
    else:
        block_o = label.get("optics") or {}
        # The coherent ghost's phase, where it interferes with the primary (the renders' label).
        phase = block_o.get("ghost_phase_rad") if block_o.get("ghost_interferes") else None
        jac = image_jacobian(R, grid, cube, t_xy=t_xy, translation=free, optics=system,
                             ghost_phase=phase)
    result = fisher_bound(jac, bright_e, **noise, blur=blur, free_translation=free)
    return {**out, "sigma": result.sigmas(), "bound_model": model}
