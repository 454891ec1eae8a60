"""A render over a source spectrum: monochromatic renders at the wavelength quadrature's nodes.

``--spectrum laser:NM|led:NM:FWHM|FILE.csv`` (:mod:`cornersim.polarization.options`) replaces
the single ``wavelength_nm``: the image is ``sum_i w_i I(lambda_i)`` over the ``N``-node Gauss
rule of the spectrum's own measure (:func:`cornersim.polarization.spectrum.quadrature`), each
node rendered with its own glass index (the named glass's Sellmeier formula; a fixed ``n``
stays fixed) and metal index. The stated quadrature error is that of
:func:`cornersim.polarization.spectrum.integrate_with_error`, ``max |Q_(N+1) - Q_N|`` over the
pixels (the ``N + 1`` rule is rendered for it, so a spectral render costs ``2 N + 1``
monochromatic ones; a laser costs one and its error is 0).

The camera's relative spectral response ``q(lambda)`` (``--qe FILE.csv``, optional; none: flat)
weights the nodes: ``I = sum_i w_i q_i I(lambda_i) / sum_i w_i q_i``, the response-weighted
mean irradiance, so the sensor's own quantum efficiency still sets the electrons (at the
spectrum's effective wavelength) and a flat response gives the source-weighted mean exactly.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from cornersim.errors import CornersimError
from cornersim.polarization.options import Spectrum, parse_spectrum

#: Default number of wavelength nodes (two are enough for the B-point shift of a 30 nm LED to
#: 0.03 nm, docs/polarization.md).
DEFAULT_SPECTRUM_NODES = 2


def rules(spectrum: Spectrum, n_nodes: int) -> list[tuple[NDArray, NDArray]]:
    """The quadrature rules rendered: ``[(nodes, weights)]`` for ``N`` (and ``N + 1`` for the
    stated error, unless the spectrum is a laser line)."""
    # Imported here: cornersim.polarization.spectrum takes its glass data from this package.
    from cornersim.polarization.spectrum import quadrature

    if spectrum.kind == "laser":
        return [quadrature(spectrum, 1)]
    return [quadrature(spectrum, int(n_nodes)), quadrature(spectrum, int(n_nodes) + 1)]


def detected_weights(nodes: NDArray, weights: NDArray, qe: str | None) -> NDArray:
    """The quadrature weights times the camera's response at the nodes, normalised to sum 1
    (``qe`` None: the source weights unchanged)."""
    if qe is None:
        return np.asarray(weights, dtype=np.float64)
    from cornersim.polarization.spectrum import read_response_csv

    w = np.asarray(weights, dtype=np.float64) * read_response_csv(qe)(nodes)
    if not w.sum() > 0:
        raise CornersimError(f"--qe: {qe} is zero over the whole spectrum")
    return w / w.sum()


def node_params(params: Any, wavelength_nm: float) -> Any:
    """The monochromatic render parameters of one node (``spectrum`` and ``qe`` dropped)."""
    return dataclasses.replace(params, wavelength_nm=float(wavelength_nm), spectrum=None, qe=None)


def check_spectrum(params: Any) -> Spectrum:
    """Parse ``params.spectrum`` and check every node's glass and metal index (one-line
    CornersimError naming ``--spectrum`` otherwise)."""
    spectrum = parse_spectrum(params.spectrum)
    for nodes, weights in rules(spectrum, params.spectrum_nodes):
        detected_weights(nodes, weights, params.qe)  # the table covers every node
        for lam in nodes:
            if not lam > 0:
                raise CornersimError(f"--spectrum: a quadrature node at {lam:g} nm is not "
                                     "a wavelength; use fewer --spectrum-nodes")
            try:
                node_params(params, lam).validate_wavelength()
            except CornersimError as exc:
                raise CornersimError(f"--spectrum: node {lam:.3f} nm: {exc}") from None
    return spectrum


def render_spectrum(params: Any, render_one: Callable[[Any], tuple[NDArray, str]]
                    ) -> tuple[NDArray[np.float32], str, dict[str, Any]]:
    """The spectral-mean image, the variant and the label's ``spectrum`` entry.

    ``render_one(params)`` renders one monochromatic image (float32) and returns it with the
    variant. Images are summed in float64 in node order.
    """
    spectrum = check_spectrum(params)
    means, variant = [], ""
    for nodes, weights in rules(spectrum, params.spectrum_nodes):
        total = None
        for lam, w in zip(nodes, detected_weights(nodes, weights, params.qe), strict=True):
            image, variant = render_one(node_params(params, lam))
            term = float(w) * image.astype(np.float64)
            total = term if total is None else total + term
        means.append(total)
    error = 0.0 if len(means) == 1 else float(np.max(np.abs(means[1] - means[0])))
    nodes, weights = rules(spectrum, params.spectrum_nodes)[0]
    entry = {
        "source": str(params.spectrum),
        "nodes": int(params.spectrum_nodes) if spectrum.kind != "laser" else 1,
        "kind": spectrum.kind,
        "center_nm": float(spectrum.center_nm),
        "fwhm_nm": float(spectrum.fwhm_nm) if spectrum.kind == "led" else None,
        "nodes_nm": [float(v) for v in nodes],
        "weights": [float(v) for v in weights],
        "qe": None if params.qe is None else str(params.qe),
        "detected_weights": [float(v) for v in detected_weights(nodes, weights, params.qe)],
        "n_at_nodes": [node_params(params, lam).index() for lam in nodes],
        "quadrature_error": error,
        "quadrature_error_note": "max over pixels of |Q_(N+1) - Q_N|, irradiance units",
    }
    return means[0].astype(np.float32), variant, entry
