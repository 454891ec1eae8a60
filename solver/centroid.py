"""Centre of a centrally symmetric polygon from its edge lines (least squares).

The lines are ``u_i . w = o_i`` with ``u_i = (cos a_i, sin a_i)``. About the centre ``c`` two
opposite lines have opposite normals and equal distances ``o_i - u_i . c``, so the centre solves
the 2x2 normal equations of the linear conditions ``v_k . c = b_k`` with either

* ``v_k = u_i``, ``b_k = o_i`` over all lines (no pairing needed: the distances of a pair
  cancel), or
* ``v_k = u_i - u_j``, ``b_k = o_i - o_j`` over the opposite pairs ``(i, j)``.

:func:`least_squares_point` solves them, batched.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray


def least_squares_point(
    vx: ArrayLike,
    vy: ArrayLike,
    b: ArrayLike,
    weight: ArrayLike | None = None,
    axis: int = -1,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Point ``c`` minimising ``sum_k w_k (v_k . c - b_k)^2``, batched over the other axes.

    Parameters
    ----------
    vx, vy : array_like
        Components of the condition vectors ``v_k``.
    b : array_like
        Right-hand sides ``b_k``, mm.
    weight : array_like, optional
        Weight of each condition (0 leaves it out; default all 1).
    axis : int
        Axis over the conditions of one point.

    Returns
    -------
    cx, cy : ndarray
        The point, mm (finite where ``det`` is not 0).
    det : ndarray
        Determinant of the normal matrix (test it against a threshold for a regular fit).
    """
    c, s, o = (np.asarray(x, float) for x in (vx, vy, b))
    wc = c if weight is None else weight * c
    ws = s if weight is None else weight * s
    red = np.add.reduce
    suu, suv, svv = red(wc * c, axis), red(wc * s, axis), red(ws * s, axis)
    bu, bv = red(wc * o, axis), red(ws * o, axis)
    det = suu * svv - suv * suv
    d = np.where(det != 0.0, det, 1.0)
    return (svv * bu - suv * bv) / d, (suu * bv - suv * bu) / d, det
