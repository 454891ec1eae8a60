"""Per-sample imperfections of the cube corner (docs/cube_corners.md) in a dataset.

The config's ``[cube]`` section may set the cut (``cut``, ``diameter_mm``); its
``[nuisance]`` section may draw every imperfection per sample from a distribution with its unit
(``{fixed = x}``, ``{uniform = [a, b]}``, ``{normal = [mu, sigma]}``, ``{choice = [...]}``;
:mod:`cornersim.dataset.nuisance`). Each key draws from its own stream (:data:`STREAMS`, after
the other nuisances'), so adding one changes no other draw, and ``fixed`` draws nothing.

A config that sets none of them is the ideal seed corner and records nothing new (its labels
and ``config.json`` keep their bytes). Otherwise each label gets an ``imperfections`` block
with every value of the sample's corner (flattened into ``labels.parquet`` as
``imperfections_KEY`` columns), and the sample's :class:`~solver.cube_corner.CubeCorner` is
built (its range checks apply per sample: one line, exit 2). The corner goes to the renderer
as ``RenderParams.cube`` (docs/renderer.md, "Real cube corners"), whose label then holds the
same description.
"""

from __future__ import annotations

from typing import Any

from cornersim.errors import CornersimError

#: ``[cube]`` keys (section, key) -> (default, unit, doc).
CUBE_KEYS: dict[str, tuple[Any, str, str]] = {
    "cut": ("triangle", "", "outline of the entrance face: triangle, round or hex"),
    "diameter_mm": (0.0, "mm", "round: diameter; hex: across flats; 0: the largest "
                    "(2 l / sqrt 2)"),
    "chamfer_finish": ("absorbing", "", "the chamfer strips absorb, or scatter as a Lambertian "
                       "surface (diffuse; renderer only)"),
    "chamfer_albedo": (1.0, "", "albedo of diffuse chamfer strips, in [0, 1]"),
}
#: ``[cube]`` keys of the chamfer's finish: in the ``imperfections`` block only for a diffuse
#: finish (the blocks of absorbing corners keep their bytes).
FINISH_KEYS = ("chamfer_finish", "chamfer_albedo")
#: Cuts :class:`~solver.cube_corner.CubeCorner` knows.
CUTS = ("triangle", "round", "hex")

#: ``[nuisance]`` keys of the imperfections -> (unit, doc, bounds).
NUISANCE_KEYS: dict[str, tuple[str, str, dict[str, Any]]] = {
    "chamfer_mm": ("mm", "width of the chamfer on each dihedral edge", {"lo": 0.0, "hi": 10.0}),
    "entrance_chamfer_mm": ("mm", "width of the non-transmitting entrance border",
                            {"lo": 0.0, "hi": 10.0}),
    "dihedral_error_1_arcsec": ("arcsec", "dihedral angle along edge e_1 minus 90 deg",
                                {"lo": -3600.0, "hi": 3600.0}),
    "dihedral_error_2_arcsec": ("arcsec", "dihedral angle along edge e_2 minus 90 deg",
                                {"lo": -3600.0, "hi": 3600.0}),
    "dihedral_error_3_arcsec": ("arcsec", "dihedral angle along edge e_3 minus 90 deg",
                                {"lo": -3600.0, "hi": 3600.0}),
    "apex_offset_x_mm": ("mm", "body x of the apex from a round/hex cut's axis",
                         {"lo": -100.0, "hi": 100.0}),
    "apex_offset_y_mm": ("mm", "body y of the apex from a round/hex cut's axis",
                         {"lo": -100.0, "hi": 100.0}),
    "wedge_arcsec": ("arcsec", "tilt of the entrance face", {"lo": 0.0, "hi": 3600.0}),
    "wedge_azimuth_deg": ("deg", "body azimuth of the wedge's tilt", {"lo": -360.0, "hi": 360.0}),
    "mount_diameter_mm": ("mm", "diameter of the mount's circular hole; 0: no mount",
                          {"lo": 0.0, "hi": 1e3}),
    "mount_x_mm": ("mm", "body x of the mount hole's centre from the cut's axis",
                   {"lo": -100.0, "hi": 100.0}),
    "mount_y_mm": ("mm", "body y of the mount hole's centre from the cut's axis",
                   {"lo": -100.0, "hi": 100.0}),
    "mount_height_mm": ("mm", "height of the mount plane above the entrance face",
                        {"lo": 0.0, "hi": 100.0}),
}
#: Spawn-key stream of each key (after :data:`cornersim.dataset.nuisance.STREAMS`' 2-6).
STREAMS = {key: 20 + i for i, key in enumerate(NUISANCE_KEYS)}


def configured(config: dict[str, Any]) -> bool:
    """Whether ``config`` sets any imperfection or a cut (else: the ideal corner)."""
    from cornersim.dataset.config import setting

    return (any(setting(config, "cube", k) != d for k, (d, _, _) in CUBE_KEYS.items())
            or any(setting(config, "nuisance", k) is not None
                   and setting(config, "nuisance", k) != {"fixed": 0.0}
                   for k in NUISANCE_KEYS))


def sample_imperfections(config: dict[str, Any], index: int) -> dict[str, Any] | None:
    """The imperfections of sample ``index`` (the ``imperfections`` label block), or None
    where the config sets none. Lengths mm, angles arcsec or deg as the keys say."""
    import numpy as np

    from cornersim.dataset.config import SCHEMA, setting
    from cornersim.dataset.nuisance import draw
    from cornersim.dataset.poses import sample_seed_sequence

    if not configured(config):
        return None
    diffuse = setting(config, "cube", "chamfer_finish") != "absorbing"
    out: dict[str, Any] = {k: setting(config, "cube", k) for k in CUBE_KEYS
                           if diffuse or k not in FINISH_KEYS}
    for key, stream in STREAMS.items():
        dist = setting(config, "nuisance", key)
        rng = np.random.default_rng(sample_seed_sequence(config["seed"], index, stream))
        item = SCHEMA["nuisance"][key].item
        out[key] = float(draw(dist, rng, item, f"config key nuisance.{key}"))
    return out


def cube_corner(config: dict[str, Any], values: dict[str, Any], n: float | None = None) -> Any:
    """The sample's :class:`~solver.cube_corner.CubeCorner` (one-line error when impossible).

    ``n`` is the index at the wavelength (a named glass's); default ``cube.n``.
    """
    from solver.cube_corner import CubeCorner
    from solver.errors import SolverError

    cube = config["cube"]
    v = values
    try:
        return CubeCorner(
            l=cube["l_mm"], n=cube["n"] if n is None else n, cut=v["cut"],
            diameter_mm=(v["diameter_mm"] or None) if v["cut"] != "triangle" else None,
            chamfer_mm=v["chamfer_mm"], entrance_chamfer_mm=v["entrance_chamfer_mm"],
            dihedral_errors_arcsec=(v["dihedral_error_1_arcsec"], v["dihedral_error_2_arcsec"],
                                    v["dihedral_error_3_arcsec"]),
            apex_offset_mm=(v["apex_offset_x_mm"], v["apex_offset_y_mm"]),
            wedge_arcsec=v["wedge_arcsec"], wedge_azimuth_deg=v["wedge_azimuth_deg"],
            mount_diameter_mm=v["mount_diameter_mm"] or None,
            mount_center_mm=(v["mount_x_mm"], v["mount_y_mm"]),
            mount_height_mm=v["mount_height_mm"],
            chamfer_finish=v.get("chamfer_finish", "absorbing"),
            chamfer_albedo=(v["chamfer_albedo"] if v.get("chamfer_finish", "absorbing")
                            != "absorbing" else None))
    except SolverError as exc:
        raise CornersimError(f"imperfections: {exc}") from None


def check_config(config: dict[str, Any]) -> None:
    """Refuse, before any work, a config whose first sample's corner cannot be built."""
    if not configured(config):
        return
    from cornersim.dataset.task import render_params

    n = render_params(config, (0.0, 0.0, 0.0)).index()
    cube_corner(config, sample_imperfections(config, 0), n)
