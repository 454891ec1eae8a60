"""``cornersim study tolerance``: the argument parser and the command."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from cornersim.errors import CornersimError
from cornersim.study.tolerance.config import ToleranceConfig, imperfections
from solver.cube_corner import DEFAULT_L_MM, DEFAULT_N

#: Where the study's images may come from: the exact forward model; the renderer (not yet).
SOURCES = ("forward", "render")


def _names(text: str) -> tuple[str, ...]:
    return tuple(s.strip() for s in text.split(",") if s.strip())


def register(studies: argparse._SubParsersAction) -> None:
    """Add ``cornersim study tolerance``."""
    s = studies.add_parser(
        "tolerance", help="bias of the solved angles against each imperfection of a real corner",
        description="Noise-free bias of the lsq solver and the seed's method against each "
                    "imperfection alone (dihedral errors, chamfers, apex offset, wedge, errors "
                    "of the assumed n and l, mount), from the exact forward model of the "
                    "imperfect corner, for three tilts.")
    s.add_argument("--out", default="tolerance_study", metavar="DIR",
                   help="output folder (default ./tolerance_study)")
    s.add_argument("--quick", action="store_true",
                   help="two magnitudes per imperfection (none and the largest), middle pose only")
    s.add_argument("--only", type=_names, default=(), metavar="NAME,...",
                   help="only these imperfections: " + ", ".join(i.name for i in imperfections()))
    s.add_argument("--l", type=float, default=DEFAULT_L_MM, metavar="MM",
                   help=f"apex-to-entrance-face distance, mm (default {DEFAULT_L_MM:g})")
    s.add_argument("--n", type=float, default=DEFAULT_N, help=f"refractive index (default "
                   f"{DEFAULT_N:g})")
    s.add_argument("--defocus", type=float, default=ToleranceConfig.defocus_mm, metavar="MM",
                   help="focus of the telecentric camera from the entrance face's axis point, mm "
                        f"(default {ToleranceConfig.defocus_mm:g}; acts on the dihedral errors)")
    s.add_argument("--acceptance", type=float, default=ToleranceConfig.acceptance_deg,
                   metavar="DEG", help="telecentric acceptance half-angle, deg (default "
                   f"{ToleranceConfig.acceptance_deg:g})")
    s.add_argument("--images", action="store_true",
                   help="also solve the rasterised exact image (0.02 mm box pixels, no noise) "
                        "with the full solver")
    s.add_argument("--source", choices=SOURCES, default="forward",
                   help="image source: the exact forward model (default) or the renderer "
                        "(not yet supported)")
    s.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    if args.source == "render":
        raise CornersimError("--source render: not yet supported (the renderer does not render "
                             "imperfect corners yet); use --source forward")
    cfg = ToleranceConfig(l=args.l, n=args.n, defocus_mm=args.defocus,
                          acceptance_deg=args.acceptance, quick=args.quick, only=args.only,
                          images=args.images)
    cfg.validate()
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise CornersimError(f"--out {out} exists and is not a folder")
    argv = sys.argv[sys.argv.index("tolerance") + 1:] if "tolerance" in sys.argv else []
    command = " ".join(["cornersim study tolerance", *argv])
    # Imported here, not at the top: the study's kernels load scipy, which `--help` needs not.
    from cornersim.study.tolerance.report import markdown, write_outputs
    from cornersim.study.tolerance.run import tolerance_study

    results = tolerance_study(cfg, log=sys.stderr)
    paths = write_outputs(results, out, command)
    print(markdown(results))
    print(json.dumps({"rows": len(results["rows"]), "seconds": round(results["seconds"], 1)}))
    print("written: " + ", ".join(str(p) for p in paths))
    return 0
