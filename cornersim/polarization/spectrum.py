"""Source spectra and the wavelength quadrature that integrates an image over them.

A spectrum is normalised to unit total power; the quadrature gives wavelengths ``lambda_i``
and weights ``w_i`` (sum 1) so that ``sum_i w_i f(lambda_i)`` approximates the spectral mean
``int S(lambda) f(lambda) d lambda``. It is the Gauss quadrature of the spectrum's own
measure: one node for a laser; Gauss-Hermite nodes ``mu + sigma x_i`` for a Gaussian LED,
whose error for ``N`` nodes is ``N! / (2N)! sigma^(2N) f^(2N)(xi)`` (Abramowitz & Stegun
25.4.46, probabilists' form), so it integrates polynomials of degree ``2N - 1`` exactly; for a
tabulated spectrum (piecewise linear between its points) the nodes of the same Gauss rule,
built by the Lanczos (Stieltjes) procedure on a fine trapezoidal discretisation of the table.
The glass index at each node comes from the glass's Sellmeier formula
(:mod:`cornersim.render.glass`). See docs/polarization.md for the error on the B-point shift.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from numpy.polynomial.hermite_e import hermegauss
from numpy.typing import ArrayLike, NDArray

from cornersim.errors import CornersimError
from cornersim.polarization.options import Spectrum
from cornersim.render.glass import get_glass

#: Points of the trapezoidal discretisation of a tabulated spectrum.
TABLE_SAMPLES = 4001


def read_table_csv(path: str, option: str, column: str) -> tuple[NDArray, NDArray]:
    """Read a two-column table ``wavelength_nm,<column>`` (a header line and ``#`` comments
    allowed), wavelengths positive and strictly increasing, values >= 0 and not all zero.

    Raises
    ------
    CornersimError
        One line naming ``option`` (e.g. ``--spectrum``), the file and the line at fault.
    """
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise CornersimError(f"{option}: cannot read {path}: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise CornersimError(f"{option}: {path} is not UTF-8 text") from None
    rows: list[tuple[float, float]] = []
    header_allowed = True
    for number, line in enumerate(text.splitlines(), 1):
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        cells = [c.strip() for c in line.split(",")]
        try:
            values = [float(c) for c in cells]
        except ValueError:
            if header_allowed:  # the first line that is not a comment may be a header
                header_allowed = False
                continue
            raise CornersimError(
                f"{option}: {path} line {number}: expected two numbers "
                f"'wavelength_nm,{column}', got {line!r}") from None
        header_allowed = False
        if len(values) != 2 or not all(math.isfinite(v) for v in values):
            raise CornersimError(
                f"{option}: {path} line {number}: expected two finite numbers "
                f"'wavelength_nm,{column}', got {line!r}")
        rows.append((values[0], values[1]))
    if len(rows) < 2:
        raise CornersimError(f"{option}: {path} needs at least two rows, has {len(rows)}")
    lam, value = (np.array(c) for c in zip(*rows, strict=True))
    if lam[0] <= 0 or np.any(np.diff(lam) <= 0):
        raise CornersimError(
            f"{option}: {path}: wavelengths must be positive and strictly increasing")
    if np.any(value < 0) or not np.any(value > 0):
        raise CornersimError(f"{option}: {path}: {column} values must be >= 0 and not all zero")
    return lam, value


def read_spectrum_csv(path: str) -> Spectrum:
    """Read a spectrum table: lines ``wavelength_nm,relative_power`` (:func:`read_table_csv`)."""
    lam, power = read_table_csv(path, "--spectrum", "relative_power")
    area = np.trapezoid(power, lam)
    mean = float(np.trapezoid(power * lam, lam) / area)
    return Spectrum("table", mean, 0.0, tuple(lam.tolist()), tuple(power.tolist()), str(path))


def read_response_csv(path: str) -> Callable[[ArrayLike], NDArray]:
    """The camera's relative spectral response from a table ``wavelength_nm,qe``.

    Returns ``q(lambda_nm)``, linear between the rows; a wavelength outside the table raises a
    one-line CornersimError naming ``--qe`` (no extrapolation).
    """
    lam, qe = read_table_csv(path, "--qe", "qe")

    def response(wavelength_nm: ArrayLike) -> NDArray:
        w = np.asarray(wavelength_nm, dtype=np.float64)
        if np.any(w < lam[0]) or np.any(w > lam[-1]):
            raise CornersimError(f"--qe: {path} covers {lam[0]:g}-{lam[-1]:g} nm, the spectrum "
                                 f"needs {float(np.min(w)):.3f}-{float(np.max(w)):.3f} nm")
        return np.interp(w, lam, qe)

    return response


def _gauss_from_samples(x: NDArray, w: NDArray, n_nodes: int) -> tuple[NDArray, NDArray]:
    """Gauss nodes and weights of the discrete measure ``sum_j w_j delta(x - x_j)``."""
    scale = 0.5 * (x[-1] - x[0])
    centre = 0.5 * (x[-1] + x[0])
    t = (x - centre) / scale
    q = np.sqrt(w / w.sum())
    basis = [q]
    alpha, beta = [], []
    for k in range(n_nodes):
        v = t * basis[k]
        alpha.append(float(v @ basis[k]))
        for b in basis:  # full re-orthogonalisation keeps the recurrence stable
            v = v - (v @ b) * b
        if k == n_nodes - 1:
            break
        beta.append(float(np.linalg.norm(v)))
        basis.append(v / beta[-1])
    nodes, vecs = np.linalg.eigh(np.diag(alpha) + np.diag(beta, 1) + np.diag(beta, -1))
    return centre + scale * nodes, vecs[0] ** 2


def quadrature(spectrum: Spectrum, n_nodes: int = 1) -> tuple[NDArray, NDArray]:
    """Wavelengths (nm) and weights (sum 1) of the ``n_nodes``-point Gauss rule of a spectrum.

    A laser always has one node. ``n_nodes`` must be a positive integer (at most 40).
    """
    if isinstance(n_nodes, bool) or not isinstance(n_nodes, int | np.integer) or not (
            1 <= n_nodes <= 40):
        raise CornersimError(f"the number of wavelength nodes must be 1 to 40, got {n_nodes!r}")
    if spectrum.kind == "laser":
        return np.array([spectrum.center_nm]), np.array([1.0])
    if spectrum.kind == "led":
        x, w = hermegauss(int(n_nodes))
        return spectrum.center_nm + spectrum.sigma_nm * x, w / w.sum()
    if spectrum.kind == "table":
        lam = np.linspace(spectrum.wavelengths_nm[0], spectrum.wavelengths_nm[-1], TABLE_SAMPLES)
        density = np.interp(lam, spectrum.wavelengths_nm, spectrum.weights)
        trap = np.full(TABLE_SAMPLES, lam[1] - lam[0])
        trap[[0, -1]] *= 0.5
        return _gauss_from_samples(lam, density * trap, int(n_nodes))
    raise CornersimError(f"unknown spectrum kind {spectrum.kind!r}")


def hermite_error_bound(sigma_nm: float, n_nodes: int, derivative_bound: float) -> float:
    """Bound on the error of the ``n_nodes``-point Gauss-Hermite mean of ``f``:
    ``N! / (2N)! sigma^(2N) max |f^(2N)|`` (``derivative_bound`` in units of f per nm^(2N))."""
    n = int(n_nodes)
    return math.factorial(n) / math.factorial(2 * n) * sigma_nm ** (2 * n) * derivative_bound


def glass_indices(glass: str, wavelengths_nm: NDArray) -> NDArray:
    """Index of the named glass at each wavelength (its Sellmeier formula)."""
    g = get_glass(glass)
    return np.array([g.index(float(w)) for w in np.atleast_1d(wavelengths_nm)])


def integrate(fn: Callable[[float, float], Any], spectrum: Spectrum, glass: str,
              n_nodes: int = 1) -> Any:
    """Spectral mean of ``fn(wavelength_nm, n)`` (an image, a level, a centroid...).

    Returns ``sum_i w_i fn(lambda_i, n(lambda_i))`` over the Gauss nodes of the spectrum.
    """
    lam, w = quadrature(spectrum, n_nodes)
    n = glass_indices(glass, lam)
    total = None
    for li, ni, wi in zip(lam, n, w, strict=True):
        term = wi * np.asarray(fn(float(li), float(ni)), float)
        total = term if total is None else total + term
    return total


def integrate_with_error(fn: Callable[[float, float], Any], spectrum: Spectrum, glass: str,
                         n_nodes: int = 2) -> tuple[Any, float]:
    """Spectral mean with ``n_nodes`` nodes and its stated error ``max |Q_(N+1) - Q_N|``.

    Gauss rules of a smooth integrand converge geometrically (each node gains a factor of
    several hundred on the B-point shift of a 30 nm LED, docs/polarization.md), so the
    difference to the next rule estimates the error of ``Q_N`` to within a fraction of itself
    (a laser's single node is exact: error 0).
    """
    value = integrate(fn, spectrum, glass, n_nodes)
    if spectrum.kind == "laser":
        return value, 0.0
    finer = integrate(fn, spectrum, glass, n_nodes + 1)
    return value, float(np.max(np.abs(np.asarray(finer) - np.asarray(value))))
