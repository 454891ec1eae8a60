"""Command-line options of the imaging optics and the camera, shared by the commands that render.

One description (:class:`solver.optics.OpticalSystem`): the object-side NA of the telecentric
lens is its stop (``--na``, or the same stop as an acceptance half-angle ``--acceptance``; one
number, not two), the wavelength is the render's (``--wavelength``, also the glass index's), the
illumination, defocus and focus plane; the camera is the object-space pixel pitch
(``--pixel-size``) or the datasheet pair ``--sensor-pitch-um`` and ``--magnification``.
"""

from __future__ import annotations

import argparse
import math

from cornersim.errors import CornersimError

#: Optics models: the geometric image, or diffraction at the stop.
OPTICS_MODELS = ("ideal", "diffraction")
#: Default optics of the commands that render: the physical default, diffraction at the stop
#: (incoherent light, defocus on, the default stop); ``--optics ideal`` is the geometric image.
DEFAULT_OPTICS = "diffraction"


def add_optics_arguments(p: argparse.ArgumentParser) -> None:
    """Add ``--optics``, ``--na``/``--acceptance``, ``--illumination``, ``--defocus``,
    ``--focus-mm``, ``--fill-factor``, ``--sensor-pitch-um`` and ``--magnification``."""
    p.add_argument("--optics", choices=OPTICS_MODELS, default=DEFAULT_OPTICS,
                   help=f"imaging optics (default {DEFAULT_OPTICS}): 'diffraction' is the "
                        "diffraction-limited image of the stop, 'ideal' the geometric image")
    stop = p.add_mutually_exclusive_group()
    stop.add_argument("--na", type=float, default=None, metavar="NA",
                      help="object-side numerical aperture of the telecentric stop "
                           "(default sin 0.5 deg = 0.0087)")
    stop.add_argument("--acceptance", type=float, default=None, metavar="DEG",
                      help="the same stop as an acceptance half-angle, asin(NA) (default 0.5)")
    p.add_argument("--illumination", choices=("incoherent", "coherent"), default="incoherent",
                   help="incoherent (LED, lamp: intensities add; default) or coherent (laser: "
                        "fields add)")
    p.add_argument("--defocus", choices=("on", "off"), default="on",
                   help="defocus across the tilted entrance face (default on)")
    p.add_argument("--focus-mm", type=float, default=0.0, metavar="Z",
                   help="best-focus plane, mm from the point B where the apex ray crosses the "
                        "entrance face, > 0 nearer the lens (default 0)")
    p.add_argument("--fill-factor", type=float, default=1.0, metavar="F",
                   help="active area fraction of a pixel, (0, 1] (default 1)")
    p.add_argument("--sensor-pitch-um", type=float, default=None, metavar="UM",
                   help="sensor pixel pitch, um (with --magnification, instead of --pixel-size)")
    p.add_argument("--magnification", type=float, default=None, metavar="M",
                   help="lens magnification (image / object), with --sensor-pitch-um")


def acceptance_deg(args: argparse.Namespace, default_deg: float) -> float:
    """The stop as the renderer's acceptance half-angle, degrees."""
    if args.na is not None:
        if not (math.isfinite(args.na) and 0.0 < args.na < 1.0):
            raise CornersimError(f"--na must be in (0, 1), got {args.na}")
        return math.degrees(math.asin(args.na))
    return default_deg if args.acceptance is None else float(args.acceptance)


def pixel_mm(args: argparse.Namespace) -> float:
    """Object-space pixel pitch: ``--pixel-size``, or sensor pitch / magnification."""
    pitch, mag = args.sensor_pitch_um, args.magnification
    if (pitch is None) != (mag is None):
        raise CornersimError("--sensor-pitch-um and --magnification go together")
    if pitch is None:
        return float(args.pixel_size)
    if args.pixel_size_given:
        raise CornersimError("give either --pixel-size or --sensor-pitch-um with "
                             "--magnification, not both")
    for name, v in (("--sensor-pitch-um", pitch), ("--magnification", mag)):
        if not (math.isfinite(v) and v > 0):
            raise CornersimError(f"{name} must be a positive number, got {v}")
    return pitch * 1e-3 / mag


def optical_system(args: argparse.Namespace, wavelength_nm: float, default_deg: float):
    """The :class:`solver.optics.OpticalSystem` of the options (None for ``--optics ideal``).

    Raises
    ------
    CornersimError
        One line, for any bad value.
    """
    if args.optics == "ideal":
        return None
    from solver.optics import OpticalSystem, OpticsError, na_from_acceptance_deg

    stop_deg = acceptance_deg(args, default_deg)
    na = float(args.na) if args.na is not None else na_from_acceptance_deg(stop_deg)
    try:
        return OpticalSystem(na=na, wavelength_nm=float(wavelength_nm),
                             illumination=args.illumination, defocus=args.defocus == "on",
                             focus_mm=float(args.focus_mm), fill_factor=float(args.fill_factor))
    except OpticsError as exc:
        raise CornersimError(str(exc)) from None
