"""Render parameters -> float32 irradiance image and label: the renderer's one entry point.

``render(params)`` is a pure function of its parameters (no files, no global state beyond the
Mitsuba variant it selects). Irradiance is normalised so that 1.0 is the whole incident beam
returned losslessly (uniform beam of unit irradiance; for a Gaussian beam, 1.0 is its peak).
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from cornersim.errors import CornersimError
from cornersim.render import coatings, polarized
from cornersim.render.label import make_label
from cornersim.render.params import RenderParams
from cornersim.render.variants import select_variant


def scene_spec(params: RenderParams):
    """The :class:`cornersim.render.scene.SceneSpec` of the render parameters."""
    from cornersim.render.scene import SceneSpec

    metal = None if params.coating == "tir" else coatings.metal_index(
        params.coating, params.wavelength_nm)
    return SceneSpec(
        cube=params.corner() if params.cube is not None else None,
        R=params.rotation(), t=np.asarray(params.t, float), l=params.l, n=params.index(),
        metal_index=metal, ar=params.ar_coating, width=int(params.width),
        height=int(params.height), pixel_mm=params.pixel_mm, center=tuple(params.center),
        acceptance_deg=params.acceptance_deg, spp=int(params.samples()), seed=int(params.seed))


def integrator_dict(params: RenderParams) -> dict[str, Any]:
    """The Mitsuba integrator dictionary of the render parameters (variant already set)."""
    if params.integrator == "path":
        # Primary image: entrance, 3 back faces, exit, then the source: 4 k + 2 vertices for
        # k round trips. Russian roulette off, so no extra noise beyond the branch choice.
        return {"type": "path", "max_depth": 4 * int(params.round_trips) + 2,
                "rr_depth": 10000, "hide_emitters": False}
    from cornersim.render.integrator import register

    metal = None if params.coating == "tir" else coatings.metal_index(
        params.coating, params.wavelength_nm)
    pol = {}
    options = polarized.options_of(params.polarization, params.analyzer, params.waveplate)
    if options is not None:
        pol = {"polarization": polarized.to_property(polarized.constants(*options))}
    real = real_corner(params)
    refine = int(real.pop("refine", params.refine))
    return {
        **real,
        "type": register(), "n": params.index(), "metal": metal is not None,
        "metal_eta": 0.0 if metal is None else metal.real,
        "metal_k": 0.0 if metal is None else metal.imag,
        "ar": bool(params.ar_coating), "acceptance_deg": float(params.acceptance_deg),
        "round_trips": int(params.round_trips),
        "refine": refine,
        "cell": int(params.cell_px),
        "beam_radius": float(params.beam_radius_mm),
        "beam_x": float(params.beam_center[0]), "beam_y": float(params.beam_center[1]),
        **pol,
    }


def real_corner(params: RenderParams) -> dict[str, Any]:
    """The plugin properties of a real corner (:mod:`cornersim.render.cuts`): its ``cut``
    constraints and the ``refine`` its curved boundaries need; empty for the ideal corner
    (and for corners that only the scene's planes describe: dihedral errors, wedge)."""
    if params.cube is None:
        return {}
    from cornersim.render.cuts import curved_refine, cut_geometry

    geo = cut_geometry(params.corner(), params.rotation(), np.asarray(params.t, float))
    if geo is None:
        return {}
    cells = np.sqrt(params.samples()) / int(params.cell_px)  # level-0 cells per pixel
    return {"cut": geo.to_json(),
            "refine": curved_refine(geo, params.theta_deg, params.pixel_mm, cells,
                                    int(params.refine))}


def render(params: RenderParams) -> tuple[NDArray[np.float32], dict[str, Any]]:
    """Render one image.

    Returns
    -------
    image : ndarray of float32, shape (height, width)
        Irradiance, 1.0 = the whole incident beam returned losslessly.
    label : dict
        The JSON label (see :mod:`cornersim.render.label`).
    """
    if params.spectrum is None:
        (image,), variant = _render_images(params, [{}])
        return image, make_label(params, variant)
    from cornersim.render.spectral import render_spectrum

    params.validate()

    def one(node: RenderParams) -> tuple[NDArray[np.float32], str]:
        (img,), var = _render_images(node, [{}])
        return img, var

    image, variant, entry = render_spectrum(params, one)
    label = make_label(replace(params, wavelength_nm=params.spectrum_center_nm()), variant)
    label["spectrum"] = entry
    return image, label


def render_paths(params: RenderParams) -> tuple[dict[str, NDArray[np.float32]], dict[str, Any]]:
    """Render the irradiance of each path class (:data:`cornersim.render.paths.PATH_CLASSES`).

    One render per class, each recording only its class's leaves (so each is refined along its
    own edges and exact like :func:`render`); their sum equals :func:`render`'s image up to the
    sampling error of the cells at polygon vertices. Specular integrator only.

    Returns
    -------
    images : dict of str to ndarray of float32, shape (height, width)
        ``"primary"``, ``"ghost"``, ``"rest"``: irradiance, 1.0 = the whole beam.
    label : dict
        The same label as :func:`render`'s.
    """
    from cornersim.render.paths import PATH_CLASSES, class_slots

    if params.integrator != "specular":
        raise CornersimError("path classes need the specular integrator")
    if params.spectrum is not None:
        raise CornersimError("path classes are rendered at one wavelength: no --spectrum")
    props = [{"slots": ",".join(str(s) for s in class_slots(c, params.round_trips))}
             for c in PATH_CLASSES]
    images, variant = _render_images(params, props)
    return dict(zip(PATH_CLASSES, images, strict=True)), make_label(params, variant)


def _render_images(params: RenderParams, extra: list[dict[str, Any]]
                   ) -> tuple[list[NDArray[np.float32]], str]:
    """One render per entry of ``extra`` (plugin properties added to the integrator's), of one
    scene; and the Mitsuba variant."""
    params.validate()
    variant = select_variant(params.variant)
    if params.integrator == "specular" and variant.startswith("scalar"):
        raise CornersimError(
            f"the specular integrator needs an llvm_* or cuda_* variant; {variant} is scalar "
            "(use --integrator path, or make libLLVM >= 16 available)")
    import mitsuba as mi

    from cornersim.render.scene import load_scene

    spec = scene_spec(params)
    scene = load_scene(spec, params.integrator)
    images = []
    for props in extra:
        integrator = mi.load_dict({**integrator_dict(params), **props})
        img = mi.render(scene, integrator=integrator, spp=int(params.samples()),
                        seed=int(params.seed))
        image = np.array(img, dtype=np.float32)
        images.append(image.reshape(spec.height, spec.width, -1)[..., 0].copy())
    return images, variant
