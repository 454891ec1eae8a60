"""The optics stage: the imaging optics between the returned light and the sensor.

:func:`resolve_optics` turns a :class:`~cornersim.pipeline.samples.SampleSpec`'s optics into a
system (the default: diffraction at the render's stop), :func:`optics_grid` the render
parameters the stage needs (``k x k`` finer), :func:`optics_stage` the image at the camera's
pixels (incoherent, coherent with the path classes' phases, or per wavelength of a spectrum
with :func:`spectral_optics` and :func:`spectral_image`), :func:`optics_label` the label's
``"optics"`` block.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray

from cornersim.pipeline.samples import DEFAULT_OPTICS
from cornersim.pipeline.stages import render_stage


def resolve_optics(params: Any, optics: Any = DEFAULT_OPTICS) -> Any:
    """The :class:`solver.optics.OpticalSystem` a sample is imaged through (None: ideal).

    Parameters
    ----------
    params : cornersim.render.RenderParams
        The camera's render parameters: their acceptance half-angle is the default stop
        (``NA = sin(acceptance_deg)``, one number for both) and their wavelength (a spectrum's
        centre) the system's.
    optics : solver.optics.OpticalSystem, str or None
        A system (returned as it is), ``"diffraction"`` (the default system of ``params``:
        incoherent light, defocus on, focused through B, fill factor 1), or ``None`` /
        ``"ideal"`` (the ideal geometric image).

    Raises
    ------
    CornersimError
        For any other value (one line).
    """
    if optics is None or optics == "ideal":
        return None
    if optics == "diffraction":
        from solver.optics import OpticalSystem, na_from_acceptance_deg

        return OpticalSystem(na=na_from_acceptance_deg(params.acceptance_deg),
                             wavelength_nm=float(params.spectrum_center_nm()))
    if isinstance(optics, str):
        from cornersim.errors import CornersimError

        raise CornersimError(f"optics must be 'ideal', 'diffraction', None or an OpticalSystem, "
                             f"got {optics!r}")
    return optics


def optics_grid(params: Any, optics: Any = None) -> tuple[Any, int]:
    """The render parameters the optics stage needs, and the supersampling factor ``k``.

    Ideal optics (``None``) render on the camera's grid (``k = 1``). Diffraction optics render
    the returned light ``k x k`` finer (:func:`cornersim.optics.supersampling_factor`), with the
    renderer's acceptance set to the system's stop, ``asin(NA)``: one number for both. The
    finer render traces the camera's own beam cells (``cell_px = k``: one level-0 cell per
    camera pixel and ``spp``, the same rays as the ideal render) and splats their footprints,
    exactly, onto the finer grid: its sub-pixel means are as exact as the camera's, at about the
    camera render's cost instead of ``k^2`` times it (docs/renderer.md). It covers the frame's
    :func:`~cornersim.pipeline.window.optics_window`: the frame, extended by whole pixels where
    returned light lies beyond it within the guard margin (the frame itself when it holds the
    whole glass).

    Raises
    ------
    CornersimError
        When the finer grid exceeds the renderer's largest side: named as the camera's size
        times ``k``, not as a size the user never gave.
    """
    if optics is None:
        return params, 1
    import dataclasses

    from cornersim.errors import CornersimError
    from cornersim.optics import supersampling_factor
    from cornersim.pipeline.window import optics_window, window_params
    from cornersim.render.params import MAX_SIDE

    k = supersampling_factor(optics, params.pixel_mm)
    window = optics_window(params, optics)
    base = window_params(params, window)
    side = max(int(base.width), int(base.height))
    if side * k > MAX_SIDE:
        framed = "" if not window else (
            f" (the {int(params.width)} x {int(params.height)} px frame with the light beyond "
            f"it: {int(base.width)} x {int(base.height)} px)")
        raise CornersimError(
            f"diffraction optics render {k} x {k} sub-pixels per pixel at {params.pixel_mm:g} mm: "
            f"{side} x {k} = {side * k} px per side exceeds {MAX_SIDE}{framed}; use a smaller "
            "frame (or the ideal optics)")
    fine = dataclasses.replace(
        base, pixel_mm=params.pixel_mm / k, width=int(base.width) * k,
        height=int(base.height) * k, acceptance_deg=optics.acceptance_deg,
        cell_px=int(params.cell_px) * k)
    return fine, k


def optics_stage(irradiance: NDArray[np.float32] | Mapping[str, NDArray[np.float32]],
                 optics: Any = None, params: Any = None, k: int = 1,
                 window: Any = None) -> NDArray[np.float32]:
    """The imaging optics: the irradiance at the camera's pixels.

    Parameters
    ----------
    irradiance : ndarray, shape (H' k, W' k), or dict of them
        The rendered returned light (mean irradiance per sub-pixel) over the frame's window
        (:func:`optics_grid`; ``H' = H``, ``W' = W`` for the ideal optics), or its path classes
        (:func:`cornersim.render.render_paths`: ``"primary"``, ``"ghost"``, ``"rest"``).
    optics : solver.optics.OpticalSystem or None
        ``None``: the ideal geometric image, returned unchanged (classes: their sum).
        Else diffraction at the stop (incoherent OTF, or for coherent light the amplitude
        transfer on the field of :func:`phased_field`: each class a plane wave of its own
        optical path, so the ghost interferes with the primary; a single image is one plane
        wave), defocus across the tilted entrance face (:func:`solver.optics.defocus_map`)
        when ``optics.defocus``, and integration over each pixel's active area
        (``optics.fill_factor``), of the window's lit part, cropped to the frame;
        docs/optics.md.
    params : cornersim.render.RenderParams
        The camera's render parameters (pose, cube, pixel grid); needed with optics.
    k : int
        Sub-pixels per pixel of ``irradiance`` (from :func:`optics_grid`).
    window : cornersim.pipeline.window.Window, optional
        The rendered window; default :func:`~cornersim.pipeline.window.optics_window` of
        ``params`` and ``optics`` (a spectrum's node images pass the spectrum's window).

    Returns
    -------
    ndarray of float32, shape (H, W)
        Irradiance, 1.0 = the whole beam returned losslessly; round-off below 0 is set to 0.

    Raises
    ------
    CornersimError
        When ``irradiance`` is not the window's size.
    """
    classes = irradiance if isinstance(irradiance, Mapping) else None
    if classes is not None and (optics is None or not optics.coherent):
        irradiance = _class_sum(classes)
    if optics is None:
        return irradiance
    from cornersim.optics import form_image
    from cornersim.pipeline.window import (
        corner_of,
        crop,
        lit_window,
        optics_window,
        window_params,
    )
    from solver.optics import defocus_map
    from solver.pixel_grid import PixelGrid

    window = optics_window(params, optics) if window is None else window
    want = window.shape(params, k)
    got = next(iter(classes.values())).shape if classes is not None else irradiance.shape
    if tuple(got) != want:
        from cornersim.errors import CornersimError

        raise CornersimError(f"the render is {got[1]} x {got[0]} sub-pixels, the optics "
                             f"window {want[1]} x {want[0]}: render optics_grid's parameters")
    if window:  # image only the lit part of the window (and the frame)
        window, cut = lit_window(classes if classes is not None else irradiance, window,
                                 params, k)
        if classes is not None:
            classes = {name: img[cut] for name, img in classes.items()}
        else:
            irradiance = irradiance[cut]
    base = window_params(params, window)
    grid = PixelGrid(int(base.width), int(base.height), params.pixel_mm,
                     float(base.center[0]), float(base.center[1]))
    depth = None
    if optics.defocus:
        depth = defocus_map(grid, k, params.rotation(), corner_of(params), params.t,
                            optics.focus_mm, dtype=np.float32)
    if not optics.coherent:
        field = irradiance
    elif classes is None:
        field = coherent_field(irradiance)
    else:
        field = phased_field(classes, params, optics.wavelength_mm)
    image = form_image(field, optics, params.pixel_mm, k, depth, optics.fill_factor)
    rest = None if classes is None else classes.get("rest")
    if optics.coherent and rest is not None and np.any(rest > 0):
        # The rest's phase is not modelled: imaged coherently by itself, added in intensity.
        image = image + form_image(coherent_field(rest), optics, params.pixel_mm, k, depth,
                                   optics.fill_factor)
    return np.maximum(crop(image, window, params), 0.0).astype(np.float32)


def spectral_optics(params: Any, optics: Any = None) -> Any:
    """The optics of a render over a source spectrum: ``optics`` with its ``spectrum`` set to
    the render's quadrature nodes and detected weights
    (:func:`cornersim.render.spectral.detected_weights`); unchanged without a spectrum or optics.

    Raises
    ------
    CornersimError
        Coherent optics with a spectrum (one line: a laser is one wavelength).
    """
    if optics is None or params.spectrum is None:
        return optics
    import dataclasses

    from cornersim.errors import CornersimError
    from cornersim.render.spectral import check_spectrum, detected_weights, rules

    if optics.coherent:
        raise CornersimError("coherent optics image one wavelength: give --wavelength "
                             "instead of --spectrum (a laser is one line)")
    nodes, weights = rules(check_spectrum(params), params.spectrum_nodes)[0]
    w = detected_weights(nodes, weights, params.qe)
    return dataclasses.replace(optics, spectrum=(tuple(float(v) for v in nodes),
                                                 tuple(float(v) for v in w)))


def spectral_image(fine: Any, optics: Any, params: Any, k: int
                   ) -> tuple[NDArray[np.float32], dict[str, Any]]:
    """The image at the camera's pixels of a render over a source spectrum, per wavelength.

    Each quadrature node's fine render (:func:`cornersim.render.spectral.node_params`: its own
    glass and metal index) is imaged by :func:`optics_stage` through the node's monochromatic
    system (its own wavelength: cutoff, edge spread and defocus phase) and the images are summed
    with the detected weights (:func:`cornersim.render.spectral.render_spectrum`, which also
    states the quadrature error of the imaged result). Incoherent light only.

    Returns
    -------
    image : ndarray of float32, shape (H, W)
    label : dict
        The render's label with its ``"spectrum"`` entry.
    """
    import dataclasses

    from cornersim.pipeline.window import optics_window
    from cornersim.render.spectral import node_params, render_spectrum

    window = optics_window(params, optics)  # the spectrum's (its longest wavelength's)

    def one(node: Any) -> tuple[NDArray[np.float32], str]:
        image, label = render_stage(node)
        lam = float(node.wavelength_nm)
        mono = dataclasses.replace(optics, wavelength_nm=lam, spectrum=None)
        return optics_stage(image, mono, node_params(params, lam), k, window), label["variant"]

    image, variant, entry = render_spectrum(fine, one)
    return image, {"variant": variant, "spectrum": entry}


def _class_sum(classes: Mapping[str, NDArray[np.float32]]) -> NDArray[np.float32]:
    """The path classes' irradiance summed, in their fixed order."""
    from cornersim.render.paths import PATH_CLASSES

    total = np.zeros_like(classes[PATH_CLASSES[0]], dtype=np.float64)
    for name in PATH_CLASSES:
        if name in classes:
            total += classes[name]
    return total.astype(np.float32)


def phased_field(classes: Mapping[str, NDArray[np.float32]], params: Any,
                 wavelength_mm: float) -> NDArray[np.complex128]:
    """The coherent field of the plane-wave path classes: ``sum_c coherent_field(E_c)
    exp(i k OPL_c)`` over ``"primary"`` and ``"ghost"``
    (:func:`cornersim.render.paths.class_phases_rad`, the phase reference the world plane
    ``z = 0``); the ``"rest"`` is not part of it (see :func:`optics_stage`)."""
    from cornersim.render.paths import CLASS_TRIPS, class_phases_rad

    phases = class_phases_rad(params, wavelength_mm)
    field = None
    for name in CLASS_TRIPS:
        if name not in classes or not np.any(classes[name] > 0):
            continue
        term = coherent_field(classes[name]) * np.exp(1j * phases[name])
        field = term if field is None else field + term
    if field is None:
        field = np.zeros(next(iter(classes.values())).shape, np.complex128)
    return field


def coherent_field(irradiance: NDArray[np.float32]) -> NDArray[np.float64]:
    """The mean field per sub-pixel of a rendered irradiance image, for coherent imaging.

    The returned light of a perfect corner is a plane wave of uniform phase, so inside the
    polygon the field is ``sqrt(E)``. A sub-pixel that the polygon covers by the fraction ``c``
    has the mean irradiance ``c E`` but the mean field ``c sqrt(E)``, not ``sqrt(c E)``: the
    field is ``irradiance / sqrt(E_local)`` with ``E_local`` the largest irradiance of the
    sub-pixel's 3 x 3 neighbourhood (the level of the lit side of an edge; exact wherever a
    fully lit sub-pixel touches the edge sub-pixel, i.e. everywhere but at the polygon's
    sharpest corners).
    """
    import cv2

    e = irradiance.astype(np.float32)
    local = cv2.dilate(e, np.ones((3, 3), np.uint8), borderType=cv2.BORDER_REPLICATE)
    local = local.astype(np.float64)
    return np.where(local > 0, e / np.sqrt(np.where(local > 0, local, 1.0)), 0.0)


def optics_label(optics: Any = None, k: int = 1, params: Any = None) -> dict[str, Any]:
    """The label's ``"optics"`` block.

    Coherent optics with the render ``params`` add how the first ghost interferes:
    ``ghost_interferes`` (its field is added to the primary's), ``ghost_opd_mm`` (its optical
    path in excess of the primary's, ``4 n l cos theta_t``), ``ghost_phase_rad`` (``k`` times
    that, in ``[0, 2 pi)``) and ``ghost_phase_model`` (``"scalar"``: no polarisation change at
    the back faces; docs/optics.md); :mod:`cornersim.render.paths`.
    """
    if optics is None:
        return {"model": "ideal"}
    block = {"model": "diffraction", **optics.to_dict(), "supersampling": int(k)}
    if optics.coherent and params is not None:
        from cornersim.render.paths import ghost_opd_mm, ghost_phase_rad

        block["ghost_interferes"] = int(params.round_trips) >= 3 and not params.ar_coating
        block["ghost_opd_mm"] = ghost_opd_mm(params.rotation(), params.l, params.index())
        block["ghost_phase_rad"] = ghost_phase_rad(params, optics.wavelength_mm)
        block["ghost_phase_model"] = "scalar"
    return block
