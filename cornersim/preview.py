"""Quick-look images: 8-bit tone-mapped previews of sensor images, and contact sheets.

A dataset's sensor images hold raw digital numbers (12-bit data in 16-bit PNGs look black in
most viewers); :func:`tone_map` turns one into an 8-bit image anyone can open, and
:func:`contact_sheet` tiles several into one PNG for a report. Previews are for looking only:
solvers read the sensor images.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

#: Display gamma of the tone curve (sRGB's is close to 2.2).
GAMMA = 2.2

#: Percentile of the image mapped to white: the bright polygon, not its few hottest pixels.
WHITE_PERCENTILE = 99.5

#: Side of one contact-sheet tile, pixels.
TILE_PX = 256

#: Outline colour (BGR) of the ideal polygon on a preview.
OUTLINE_BGR = (0, 0, 255)


def tone_map(image: NDArray, black: float = 0.0) -> NDArray[np.uint8]:
    """An 8-bit display image of a DN (or irradiance) image.

    ``black`` (the sensor's black offset, DN) maps to 0 and the :data:`WHITE_PERCENTILE`-th
    percentile to 255, with a :data:`GAMMA` display curve between; the result depends only on
    the image, so equal images give equal previews.

    Parameters
    ----------
    image : ndarray, shape (H, W)
        Digital numbers (any integer dtype) or float irradiance.
    black : float
        Value shown as black, in the image's units.
    """
    x = np.asarray(image, dtype=np.float64)
    white = max(float(np.percentile(x, WHITE_PERCENTILE)), black + 1e-12)
    if white <= black + 1e-12:  # an empty image: all black
        return np.zeros(x.shape, np.uint8)
    v = np.clip((x - black) / (white - black), 0.0, 1.0) ** (1.0 / GAMMA)
    return np.round(255.0 * v).astype(np.uint8)


def draw_outline(gray: NDArray[np.uint8], vertices_px: Any) -> NDArray[np.uint8]:
    """A BGR copy of ``gray`` with the closed polygon ``vertices_px`` drawn on it.

    Parameters
    ----------
    gray : ndarray of uint8, shape (H, W)
    vertices_px : array_like, shape (K, 2)
        Polygon vertices in pixel coordinates (x right, y down; pixel ``i`` spans [i, i + 1]),
        as in a label's ``ideal_polygon.vertices_px``.
    """
    import cv2

    out = cv2.cvtColor(gray, cv2.COLOR_GRAY2BGR)
    pts = np.asarray(vertices_px, dtype=np.float64).reshape(-1, 2)
    if len(pts) >= 2 and np.all(np.isfinite(pts)):
        # OpenCV puts pixel centres at integers; 4 fractional bits for sub-pixel vertices
        fixed = np.round((pts - 0.5) * 16).astype(np.int32).reshape(-1, 1, 2)
        cv2.polylines(out, [fixed], True, OUTLINE_BGR, 1, cv2.LINE_AA, shift=4)
    return out


def sample_preview(dn: NDArray, label: dict[str, Any], outline: bool = False) -> NDArray[np.uint8]:
    """The quick-look image of one sample: its sensor image tone-mapped, optionally outlined.

    The black level is the label's sensor black offset (0 when it has none).
    """
    params = label.get("sensor", {}).get("parameters", {})
    gray = tone_map(dn, float(params.get("black_offset_dn") or 0.0))
    if outline:
        return draw_outline(gray, label.get("ideal_polygon", {}).get("vertices_px", []))
    return gray


def contact_sheet(paths: list[str | os.PathLike], out_png: str | os.PathLike,
                  tile_px: int = TILE_PX) -> Path:
    """Tile images into one 8-bit PNG, each scaled into a ``tile_px`` square and captioned.

    Parameters
    ----------
    paths : list of path-like
        Images OpenCV can read (previews, or sensor images, which are tone-mapped first).
    out_png : path-like
        The sheet, written atomically.
    tile_px : int
        Side of a tile, pixels.

    Returns
    -------
    Path
        ``out_png``.

    Raises
    ------
    CornersimError
        For no paths or an unreadable image (one line naming it).
    """
    import cv2

    from cornersim.errors import CornersimError
    from cornersim.io import write_image

    if not paths:
        raise CornersimError("contact sheet: no images")
    cols = math.ceil(math.sqrt(len(paths)))
    rows = math.ceil(len(paths) / cols)
    sheet = np.zeros((rows * tile_px, cols * tile_px, 3), np.uint8)
    for k, path in enumerate(paths):
        img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if img is None:
            raise CornersimError(f"contact sheet: cannot read image {path}")
        if img.dtype != np.uint8:
            img = tone_map(img if img.ndim == 2 else img.mean(axis=-1))
        if img.ndim == 2:
            img = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
        scale = tile_px / max(img.shape[:2])
        size = (max(1, round(img.shape[1] * scale)), max(1, round(img.shape[0] * scale)))
        small = cv2.resize(img[..., :3], size, interpolation=cv2.INTER_AREA)
        r, c = divmod(k, cols)
        y, x = r * tile_px, c * tile_px
        sheet[y:y + size[1], x:x + size[0]] = small
        cv2.putText(sheet, Path(path).stem, (x + 4, y + 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45,
                    (0, 255, 255), 1, cv2.LINE_AA)
    write_image(out_png, sheet)
    return Path(out_png)
