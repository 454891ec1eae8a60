"""``cornersim validate``: check a dataset, solve every sample and score it against its label.

The dataset's integrity is checked first (:mod:`cornersim.dataset.integrity`). Scoring follows
docs/conventions.md: geodesic error modulo the 120-degree roll, normal error, and per-angle
errors (phi only where the true tilt is at least 1 degree, gamma modulo 120 degrees), all in
arcseconds, beside each sample's Cramér–Rao bound; the report is :mod:`cornersim.report`'s,
shared with ``cornersim score``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from cornersim.bounds import AIRY_GAUSSIAN_SIGMA, blur_sigma_px  # noqa: F401 - re-exported
from cornersim.errors import CornersimError
from cornersim.report import ERRORS_CSV, PLOTS, REPORT, table  # noqa: F401 - re-exported
from solver.solve import METHODS, SolveOptions, solve_files


def _options(label: dict[str, Any], method: str, apex_on_axis: bool = False) -> SolveOptions:
    """The solver's options of a sample: camera, cube and optics from its label
    (:func:`solver.sidecar.label_values`, as ``python -m solver solve`` reads them); the apex
    fitted unless ``apex_on_axis``."""
    from solver.optics import OpticalSystem
    from solver.sidecar import cube_of, label_values

    values = label_values(label)
    optics = values.get("optics")
    return SolveOptions(pixel_mm=values["pixel_mm"], center_x=values["center_x"],
                        center_y=values["center_y"], cube=cube_of(values),
                        method=method, free_translation=not apex_on_axis,
                        blur_sigma_px=blur_sigma_px(label.get("sensor")),
                        optics=None if optics is None else OpticalSystem(**optics))


def solve_dataset(root: Path, labels: list[dict[str, Any]], method: str,
                  apex_on_axis: bool = False) -> list[dict[str, Any]]:
    """Solve every sample with the label's pixel size, centre, cube and sensor blur (the apex
    fitted unless ``apex_on_axis``)."""
    records: list[dict[str, Any] | None] = [None] * len(labels)
    # Samples with equal options (hashable: frozen dataclasses) are solved together.
    groups: dict[SolveOptions, list[int]] = {}
    for i, label in enumerate(labels):
        groups.setdefault(_options(label, method, apex_on_axis), []).append(i)
    for opts, members in groups.items():
        paths = [root / labels[i]["sample"]["image"] for i in members]
        for i, rec in zip(members, solve_files(paths, opts), strict=True):
            records[i] = rec
    return records  # type: ignore[return-value]


def validate(root: str | Path, method: str = "lsq", out: str | Path | None = None,
             bound: bool = True, apex_on_axis: bool = False) -> dict[str, Any]:
    """Check the dataset in ``root``, solve and score every sample; write the report files.

    Parameters
    ----------
    root : path
        The dataset folder.
    method : str
        The solver's method (``lsq`` or ``paper``).
    out : path, optional
        The report folder; by default the dataset folder itself (``DIR/report.md``,
        ``DIR/errors.csv``, ...), as before ``--out`` existed.
    bound : bool
        Compute each sample's Cramér–Rao bound.
    apex_on_axis : bool
        Solve ``lsq`` with the apex known on the axis (``python -m solver solve
        --apex-on-axis``) instead of fitting it. The bound matches the solve
        (:func:`cornersim.bounds.bound_apex`): the apex a nuisance for ``lsq`` by default,
        known with ``apex_on_axis`` and for ``paper`` and ``edge-lines``.

    Returns
    -------
    dict
        The summary (RMS, p95, max per metric; the bound's RMS and ratio; its kind
        ``bound_apex``, ``"free"`` or ``"known"``; failures; the dataset's context and the
        report folder), as also written to ``report.md``.

    Raises
    ------
    CornersimError
        For an unknown method, or a dataset that fails its integrity check
        (:func:`cornersim.dataset.integrity.check_dataset`): nothing is written then.
    """
    from cornersim.bounds import bound_apex
    from cornersim.dataset.integrity import check_dataset
    from cornersim.report import evaluate

    if method not in METHODS:
        raise CornersimError(f"--method must be one of {', '.join(METHODS)}, got {method!r}")
    root = Path(root)
    check = check_dataset(root)
    records = solve_dataset(root, check.labels, method, apex_on_axis)
    how = f"--method {method}" + (" --apex-on-axis" if apex_on_axis else "")
    summary = evaluate(
        root, check, records, root if out is None else out, method,
        f"Validation of {root.name} ({method})",
        f"{len(records)} samples solved with `{how}` and scored against their "
        "labels (docs/conventions.md).", bound, bound_apex(method, apex_on_axis))
    summary["method"] = method
    return summary
