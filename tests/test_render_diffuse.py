"""Diffuse chamfer strips (cornersim/render/diffuse.py) against the closed-form strip level.

A Lambertian strip of albedo rho, lit by the beam orders that reach it, seen by the
telecentric camera through the entrance face: its image level is (docs/renderer.md,
"Diffuse chamfer strips")

    V = T_view * rho NA^2 / n^2 * sum_S (cos i / cos t) T_in R_S cos(alpha_S),

the sum over the specular beam orders S (direct, 1-3 back-face reflections) that reach the
strip point the camera ray lands on. The references below are written out here in float64
(Snell, Fresnel, a reverse trace in the body frame), apart from the renderer's code; the
camera side of the tilted case is the independent ray trace :func:`solver.raytrace_cube.
trace_cube` (the pixels whose rays it loses at a chamfer before any reflection).
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import math
import os
import subprocess
import sys

import numpy as np
import pytest

from cornersim.render import RenderParams, render
from cornersim.render.cuts import cut_geometry
from solver.cube_corner import CubeCorner
from solver.errors import SolverError
from solver.raytrace_cube import LOST_CHAMFER, trace_cube

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
#: Main's renders of two absorbing corners (sha256 of the float32 image), before the diffuse
#: option existed: an absorbing corner must keep these bits. Renewed when the edge cells were
#: split along the lines after their last accepted leaf too (tests/test_render_later_lines.py):
#: the ghost's edges moved up to 4.8e-4 (triangle) and 1.5e-5 (hex) of the peak in a pixel,
#: towards the sum of the one-slot renders (pixels off it by > 1e-4 of the peak: 134 -> 12).
ABSORBING_BITS = {
    "triangle": "defdc9dfee5b4bb6b5e0c7ce95929b5f702520bfed4fbd5c075beea7eacf9ae3",
    "hex": "2934756aa88ae17c6636fa8853f26d370b3bc920206e3eb8b25bd3e2256004c8",
}
ABSORBING = {
    "triangle": CubeCorner(2.0, chamfer_mm=0.12),
    "hex": CubeCorner(2.0, cut="hex", chamfer_mm=0.1, entrance_chamfer_mm=0.05,
                      mount_diameter_mm=2.2),
}
#: The levels are float32 sums of float32 cell powers (eps 6e-8, a few hundred pieces per
#: pixel at most): 1e-5 relative leaves two orders of magnitude over that rounding, and lies
#: far below the smallest order (1e-2 of the direct one) a wrong visibility would add.
LEVEL_TOL = 1e-5
NA = math.sin(math.radians(0.5))  # the default stop, acceptance 0.5 deg


def _fresnel_t(cos_i: float, n: float) -> float:
    """Unpolarised transmittance of a smooth air-glass interface (index n), float64."""
    sin_t = math.sqrt(1.0 - cos_i * cos_i) / n
    cos_t = math.sqrt(1.0 - sin_t * sin_t)
    rs = ((cos_i - n * cos_t) / (cos_i + n * cos_t)) ** 2
    rp = ((n * cos_i - cos_t) / (n * cos_i + cos_t)) ** 2
    return 1.0 - 0.5 * (rs + rp)


@pytest.mark.parametrize("name", sorted(ABSORBING))
def test_absorbing_strips_keep_main_bits(name):
    p = RenderParams(phi_deg=20.0, theta_deg=10.0, gamma_deg=5.0, l=2.0, width=96, height=96,
                     pixel_mm=0.05, cube=ABSORBING[name])
    img, label = render(p)
    assert hashlib.sha256(img.tobytes()).hexdigest() == ABSORBING_BITS[name]
    assert label["cube"]["chamfer_finish"] == "absorbing"
    assert label["cube"]["chamfer_albedo"] is None
    # The plugin gets the very same constraint string as before (no diffuse key).
    assert "diffuse" not in cut_geometry(p.corner(), p.rotation(), np.zeros(3)).to_json()


def _levels(img: np.ndarray, level: float) -> int:
    return int(np.count_nonzero(np.abs(img / level - 1.0) < LEVEL_TOL))


@pytest.mark.slow
def test_normal_incidence_levels_and_zero_albedo():
    # theta = 0, AR-coated entrance (no glint, T = 1), TIR: the beam meets strip k directly
    # and after face k's reflection, both at cos(alpha) = sqrt(2/3) (every other order runs
    # parallel to the strip or away from it). A strip point lit by both is at 2 V1, by the
    # direct beam alone at V1 = rho NA^2 / n^2 sqrt(2/3) (1.36e-5 here, 1.36e-5 of the
    # retroreflected level 1).
    rho, n = 0.5, 1.51
    cube = CubeCorner(3.0, chamfer_mm=0.3, chamfer_finish="diffuse", chamfer_albedo=rho)
    kw = dict(phi_deg=0.0, theta_deg=0.0, gamma_deg=0.0, l=3.0, width=80, height=80,
              pixel_mm=0.06, ar_coating=True)
    img, label = render(RenderParams(**kw, cube=cube))
    img = img.astype(np.float64)
    v1 = rho * NA ** 2 / n ** 2 * math.sqrt(2.0 / 3.0)
    assert label["cube"]["chamfer_finish"] == "diffuse" and label["cube"]["chamfer_albedo"] == rho
    dark = (img > 0) & (img < 1e-3)  # no returned light: the strips' own level
    at1, at2 = _levels(img[dark], v1), _levels(img[dark], 2.0 * v1)
    # Most of the strips' image sits on the two levels (the rest are pixels on their edges,
    # and views through the triangle's corners); nothing is brighter than 2 V1 but edge
    # pixels of the returned region.
    assert at1 >= 80 and at2 >= 400 and at1 + at2 >= 0.7 * np.count_nonzero(
        dark & (img < 2.0 * v1 * (1 + LEVEL_TOL)))
    # Albedo 0: the absorbing render, bit for bit.
    black, _ = render(RenderParams(**kw, cube=dataclasses.replace(cube, chamfer_albedo=0.0)))
    absorbing, _ = render(RenderParams(**kw, cube=CubeCorner(3.0, chamfer_mm=0.3)))
    assert black.tobytes() == absorbing.tobytes()


def _reverse_visible(P, u, seq, planes):
    """Whether the body point ``P`` sees the entrance along ``u`` through the back faces
    ``seq`` (reversed beam order), nothing else met first: float64, body frame."""
    q, u = P.copy(), u.copy()
    for f in list(seq[::-1]) + [3]:
        rate = np.array([nk @ u for nk, _ in planes])
        dist = np.array([(c - nk @ q) / r if r > 1e-15 else np.inf
                         for (nk, c), r in zip(planes, rate, strict=True)])
        dist[dist < -1e-12] = np.inf
        hit = int(np.argmin(dist))
        if hit != f:
            return False
        q = q + dist[hit] * u
        if f < 3:
            nf = planes[f][0]
            u = u - 2.0 * (u @ nf) * nf
    return True


@pytest.mark.slow
def test_tilted_direct_view_levels_match_closed_form():
    rho, n, l, w = 0.5, 1.51, 3.0, 0.3  # noqa: E741 - the conventions' name
    cube = CubeCorner(l, chamfer_mm=w, entrance_chamfer_mm=0.0, chamfer_finish="diffuse",
                      chamfer_albedo=rho)
    p = RenderParams(phi_deg=20.0, theta_deg=10.0, gamma_deg=5.0, l=l, width=80, height=80,
                     pixel_mm=0.06, cube=cube)
    img, _ = render(p)
    img = img.astype(np.float64)
    R = p.rotation()
    # Body frame: beam along -R^T z, refracted at the entrance (normal +z_b).
    zb = -R[2, :]
    cos_i = -zb[2]
    t_in = _fresnel_t(cos_i, n)
    tang = zb - zb[2] * np.array([0.0, 0.0, 1.0])
    d0 = tang / n
    d0[2] = -math.sqrt(1.0 - d0 @ d0)
    cos_t = -d0[2]
    e = cube.face_normals()
    planes = [(-e[k], 0.0) for k in range(3)] + [(np.array([0.0, 0.0, 1.0]), l)]
    bevels = [-(e[(k + 1) % 3] + e[(k + 2) % 3]) / math.sqrt(2.0) for k in range(3)]
    planes += [(b, -w / 2.0) for b in bevels]
    orders = []  # (faces, direction at the strip): every sequence of distinct back faces
    for m in range(4):
        for seq in itertools.permutations(range(3), m):
            d = d0.copy()
            for f in seq:
                c = -(d @ e[f])  # towards face f's outward normal -e_f
                assert c <= 0 or math.sqrt(1 - c * c) > 1 / n  # TIR at every face: R_S = 1
                d = d - 2.0 * (d @ e[f]) * e[f]
            orders.append((seq, d))
    const = rho * NA ** 2 / n ** 2 * (cos_i / cos_t) * t_in * t_in  # T_view = T_in

    def level(x, y):
        """The closed-form level of the camera ray at world (x, y), and whether it lands on
        a strip before any reflection (None otherwise)."""
        tr = trace_cube(R, cube, [[x, y]])
        if tr.lost_at[0] != LOST_CHAMFER or tr.n_reflections[0] != 0:
            return None
        entry = np.array([x, y, 0.0]) @ R  # body point on the ray; then to the entrance
        s0 = (l - entry[2]) / zb[2]
        q = entry + s0 * zb
        s = [((c - b @ q) / (b @ d0)) if b @ d0 > 0 else np.inf for b, c in planes[4:]]
        k = int(np.argmin(s))
        P = q + s[k] * d0
        total = 0.0
        for seq, d in orders:
            cos_a = d @ bevels[k]
            if cos_a > 1e-9 and _reverse_visible(P, -d, seq, planes):
                total += cos_a
        return const * total

    px, half = p.pixel_mm, 40
    checked = 0
    seen = []
    worst = 0.0
    for v in range(0, 80, 2):
        for u in range(0, 80, 2):
            x0, y0 = (u - half) * px, (half - v) * px
            pts = [(x0 + px / 2, y0 - px / 2)] + [(x0 + a * px, y0 - b * px)
                                                   for a in (0, 1) for b in (0, 1)]
            vals = [level(x, y) for x, y in pts]
            if any(val is None for val in vals) or max(vals) - min(vals) > 1e-12 * max(vals):
                continue
            checked += 1
            seen.append(vals[0])
            worst = max(worst, abs(img[v, u] / vals[0] - 1.0))
    # Over a hundred uniform pixels, on eight levels: single orders and sums of two to four.
    assert checked >= 60 and len({round(x / const, 9) for x in seen}) >= 4
    assert worst < LEVEL_TOL


@pytest.mark.parametrize("args, message", [
    (("--chamfer-albedo", "0.5"), "--chamfer-albedo needs --chamfer-finish diffuse"),
    (("--chamfer-finish", "diffuse"), "needs a chamfer"),
    (("--chamfer", "0.1", "--chamfer-finish", "diffuse", "--chamfer-albedo", "1.5"),
     "chamfer_albedo must be in [0, 1]"),
    (("--chamfer", "0.1", "--chamfer-finish", "diffuse", "--analyzer", "linear:0"),
     "rendered unpolarised"),
])
def test_cli_refusals_one_line_exit_2(tmp_path, args, message):
    out = tmp_path / "x.exr"
    r = subprocess.run([sys.executable, "-m", "cornersim", "render", "--phi", "0", "--theta",
                        "5", "--gamma", "0", "--l", "2", "--width", "16", "--height", "16",
                        *args, "--out", str(out)], cwd=ROOT, capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0]
    assert list(tmp_path.iterdir()) == []


def test_cube_corner_finish_checks():
    cube = CubeCorner(chamfer_mm=0.2, chamfer_finish="diffuse")
    assert cube.chamfer_albedo == 1.0  # DEFAULT_CHAMFER_ALBEDO
    assert CubeCorner(chamfer_finish="diffuse").is_ideal_triangle  # no strip: no difference
    assert not cube.is_ideal_triangle
    for kw, text in (({"chamfer_finish": "matte"}, "chamfer_finish must be one of"),
                     ({"chamfer_albedo": 0.5}, "for a diffuse chamfer finish"),
                     ({"chamfer_finish": "diffuse", "chamfer_albedo": -0.1}, r"in \[0, 1\]")):
        with pytest.raises(SolverError, match=text):
            CubeCorner(chamfer_mm=0.2, **kw)
