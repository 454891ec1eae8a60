"""PNG ``sBIT`` chunks, quick-look previews and contact sheets (issue 13, item 4)."""

import struct
import zlib

import cv2
import numpy as np
import pytest

from cornersim.errors import CornersimError
from cornersim.io import write_image
from cornersim.png import SIGNATURE, add_sbit, chunks, read_sbit
from cornersim.preview import contact_sheet, draw_outline, sample_preview, tone_map


def _raw_chunks(data: bytes):
    """Chunk types and CRCs, parsed here by hand from the PNG byte layout (not cornersim.png)."""
    assert data[:8] == SIGNATURE
    pos, out = 8, []
    while pos < len(data):
        (length,) = struct.unpack(">I", data[pos:pos + 4])
        kind, body = data[pos + 4:pos + 8], data[pos + 8:pos + 8 + length]
        (crc,) = struct.unpack(">I", data[pos + 8 + length:pos + 12 + length])
        out.append((kind, body, crc == zlib.crc32(kind + body)))
        pos += 12 + length
    return out


def test_12_bit_png_carries_sbit_after_ihdr_with_pixels_unchanged(tmp_path):
    rng = np.random.default_rng(3)
    image = rng.integers(0, 4096, (37, 53), dtype=np.uint16)
    write_image(tmp_path / "a.png", image, significant_bits=12)
    data = (tmp_path / "a.png").read_bytes()
    parsed = _raw_chunks(data)
    kinds = [k for k, _, _ in parsed]
    assert kinds[0] == b"IHDR" and kinds[1] == b"sBIT" and kinds[-1] == b"IEND"
    assert kinds.index(b"sBIT") < kinds.index(b"IDAT")  # PNG spec: before PLTE and IDAT
    assert parsed[1][1] == bytes([12]) and all(ok for _, _, ok in parsed)
    back = cv2.imread(str(tmp_path / "a.png"), cv2.IMREAD_UNCHANGED)
    assert back.dtype == np.uint16 and np.array_equal(back, image)
    assert read_sbit(data) == (12,)


def test_full_depth_images_get_no_sbit(tmp_path):
    image = np.arange(64, dtype=np.uint8).reshape(8, 8)
    write_image(tmp_path / "a.png", image, significant_bits=8)
    write_image(tmp_path / "b.png", image.astype(np.uint16), significant_bits=16)
    write_image(tmp_path / "c.png", image)
    for name in "abc":
        assert read_sbit((tmp_path / f"{name}.png").read_bytes()) is None
    write_image(tmp_path / "d.png", image, significant_bits=6)
    assert read_sbit((tmp_path / "d.png").read_bytes()) == (6,)


def test_sbit_per_channel_and_bad_input():
    ok, rgb = cv2.imencode(".png", np.zeros((4, 4, 3), np.uint16))
    assert ok and read_sbit(add_sbit(rgb.tobytes(), 10)) == (10, 10, 10)
    with pytest.raises(CornersimError, match=r"in \[1, 16\]"):
        add_sbit(rgb.tobytes(), 17)
    with pytest.raises(CornersimError, match="not a PNG"):
        chunks(b"GIF89a")
    with pytest.raises(CornersimError, match="truncated or corrupt"):
        chunks(rgb.tobytes()[:-3] + b"\0\0\0")


def test_tone_map_black_to_white():
    dn = np.full((10, 10), 64, np.uint16)
    dn[2:8, 2:8] = 4000
    out = tone_map(dn, black=64)
    assert out.dtype == np.uint8 and out[0, 0] == 0 and out[5, 5] == 255
    assert np.array_equal(tone_map(np.zeros((4, 4))), np.zeros((4, 4), np.uint8))
    # the gamma curve: a quarter of white shows as 255 * 0.25 ** (1 / 2.2), rounded
    dn[0, 0] = 64 + (4000 - 64) // 4
    assert abs(int(tone_map(dn, black=64)[0, 0]) - 255 * 0.25 ** (1 / 2.2)) <= 1


def test_outline_is_drawn_on_the_polygon():
    gray = np.zeros((40, 40), np.uint8)
    square = [[10, 10], [30, 10], [30, 30], [10, 30]]
    out = draw_outline(gray, square)
    assert out.shape == (40, 40, 3)
    red = out[..., 2] > 0
    assert red[10, 20] or red[9, 20]        # on the top edge (pixel 9.5 .. 10.5 straddles it)
    assert not red[20, 20] and not red[0, 0]  # not inside, not far outside
    label = {"sensor": {"parameters": {"black_offset_dn": 0.0}},
             "ideal_polygon": {"vertices_px": square}}
    assert sample_preview(gray, label, outline=True).ndim == 3
    assert sample_preview(gray, label).ndim == 2


def test_contact_sheet_tiles_every_image(tmp_path):
    paths = []
    for k in range(5):
        img = np.full((64, 32), 40 * (k + 1), np.uint8)
        write_image(tmp_path / f"{k:06d}.png", img)
        paths.append(tmp_path / f"{k:06d}.png")
    out = contact_sheet(paths, tmp_path / "sheet.png", tile_px=64)
    sheet = cv2.imread(str(out), cv2.IMREAD_UNCHANGED)
    assert sheet.shape == (2 * 64, 3 * 64, 3)  # 5 images: 3 columns, 2 rows
    for k in range(5):
        r, c = divmod(k, 3)
        assert sheet[r * 64 + 40, c * 64 + 16, 0] == 40 * (k + 1)  # below the caption
    assert sheet[64 + 40, 2 * 64 + 16, 0] == 0  # the sixth tile is empty
    with pytest.raises(CornersimError, match="cannot read"):
        contact_sheet([tmp_path / "missing.png"], tmp_path / "x.png")
    with pytest.raises(CornersimError, match="no images"):
        contact_sheet([], tmp_path / "x.png")
