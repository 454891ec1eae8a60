"""``cornersim sense``: turn an irradiance EXR into the DN image a camera gives.

    cornersim sense IN.exr --out OUT.png [--sensor NAME|FILE.toml] [--seed N]
                           [--exposure-scale X] [--channel NAME]

Writes ``OUT.png`` (16-bit, or 8-bit for sensors of <= 8 bits) or ``OUT.tif``/``.tiff``, and
``OUT.json``: the label ``IN.json`` beside the EXR (if any) plus a ``"sensor"`` block.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
from pathlib import Path

from cornersim.errors import CornersimError


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``sense`` sub-command."""
    p = subparsers.add_parser(
        "sense",
        help="apply a camera sensor model (EMVA 1288) to an irradiance EXR",
        description="Apply a camera sensor model (EMVA 1288) to an irradiance EXR and write "
        "the DN image (PNG/TIFF) and its label (JSON).",
    )
    p.add_argument("input", metavar="IN.exr", help="irradiance image (float32 OpenEXR)")
    p.add_argument("--out", required=True, metavar="OUT.png",
                   help="output image: .png (16- or 8-bit) or .tif/.tiff")
    p.add_argument("--sensor", default="default", metavar="NAME|FILE.toml",
                   help="sensor preset name or TOML file (default: %(default)s)")
    p.add_argument("--seed", type=int, default=0, metavar="N",
                   help="temporal-noise seed of this frame (default: %(default)s)")
    p.add_argument("--exposure-scale", type=float, default=1.0, metavar="X",
                   help="multiply the exposure time by X (default: %(default)s)")
    p.add_argument("--channel", default=None, metavar="NAME",
                   help="EXR channel to read (default: Y, the only one, or mean of R, G, B)")
    p.set_defaults(func=run)


def _read_label(exr: Path) -> dict:
    """The label JSON beside ``exr`` (same stem), or an empty dict if there is none."""
    from cornersim.io import read_json

    path = exr.with_suffix(".json")
    return read_json(path, "label") if path.is_file() else {}


def run(args: argparse.Namespace) -> int:
    """Run ``cornersim sense``; return the exit status."""
    from cornersim.io import check_image_path, json_text, read_exr, write_image, write_json
    from cornersim.sensor import apply_sensor
    from cornersim.sensor.presets import resolve_sensor

    exr = Path(args.input)
    out = Path(args.out)
    if args.seed < 0:
        raise CornersimError(f"--seed must be >= 0, got {args.seed}")
    if not (math.isfinite(args.exposure_scale) and args.exposure_scale > 0):
        raise CornersimError(f"--exposure-scale must be finite and > 0, got {args.exposure_scale}")
    params = resolve_sensor(args.sensor)
    check_image_path(out, params.output_dtype)
    label_path = out.with_suffix(".json")
    if label_path.resolve() == exr.resolve():
        raise CornersimError(f"output label {label_path} would overwrite the input")

    irradiance = read_exr(exr, args.channel)
    label = _read_label(exr)
    image, meta = apply_sensor(irradiance, params, seed=args.seed,
                               exposure_scale=args.exposure_scale)
    label["sensor"] = meta
    try:
        json_text(label)  # fail before writing anything
    except CornersimError as exc:
        raise CornersimError(f"label {exc}") from None

    write_image(out, image, meta["parameters"].get("bits"))
    try:
        write_json(label_path, label)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(out)
        raise
    return 0
