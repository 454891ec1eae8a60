"""The one report writer of ``cornersim validate`` and ``cornersim score``.

Both commands end with the same thing: per-sample errors of some orientation estimates against
the dataset's labels (docs/conventions.md; :mod:`cornersim.scoring`), beside each sample's
Cramér–Rao bound (:mod:`cornersim.bounds`), summarised (RMS, p95, max, RMS / bound) with the
dataset's context (pixel size, optics, sensor, electrons of a lit pixel, tilt range). The report
folder gets, each file written atomically and ``report.md`` last:

``errors.csv``, ``errors.parquet``
    One row per sample; the Parquet file's ``sample_index`` is ``labels.parquet``'s, so
    ``labels.merge(errors, on="sample_index")`` joins them.
``error_vs_theta.png``, ``error_map.png``, ``sigma_vs_error.png``
    Geodesic error against the true tilt and over (phi, theta); the estimate's own sigma (the
    bound where the estimate has none) against its actual error.
``report.md``
    The context, the summary table and the failures.
"""

from __future__ import annotations

import contextlib
import csv
import io
import shutil
from pathlib import Path
from typing import Any

import numpy as np

from cornersim.atomic import atomic_path
from cornersim.bounds import models_text, omissions_text
from cornersim.errors import CornersimError
from cornersim.scoring import METRICS, error_stats, pose_errors, record_errors
from solver.conventions import ARCSEC_PER_RAD, angles_from_rotation

REPORT = "report.md"
ERRORS_CSV = "errors.csv"
ERRORS_PARQUET = "errors.parquet"
PLOTS = ("error_vs_theta.png", "error_map.png", "sigma_vs_error.png")
#: The report's contact sheet of the samples' previews (the first :data:`SHEET_SAMPLES`).
CONTACT_SHEET = "contact_sheet.png"
SHEET_SAMPLES = 48
#: Folder of the reports made without ``--out`` (``cornersim score``), inside the dataset.
REPORTS = "reports"


def _arcsec(value: float | None) -> float | None:
    """Radians to arcsec; None for None or NaN (not scored, not observable)."""
    if value is None:
        return None
    v = float(value) * ARCSEC_PER_RAD
    return None if np.isnan(v) else v


def score_rows(labels: list[dict[str, Any]], records: list[dict[str, Any]],
               bounds: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per-sample error rows, arcsec (None where the estimate failed or is not scored).

    Parameters
    ----------
    labels : list of dict
        The dataset's labels, in index order.
    records : list of dict
        One estimate per label: ``status`` (``"ok"`` or ``"error"``), ``error``, and when
        ``ok`` the ``rotation`` (or, where the roll is not observable, null with ``phi_deg``
        and ``theta_deg``: :func:`cornersim.scoring.record_errors`); optional ``sigma_arcsec``
        (per angle) and ``residual_px``.
    bounds : list of dict
        :func:`cornersim.bounds.label_bound` of each label (``bright_e``, ``sigma``, and
        ``bound_model``, ``bound_omits`` where given: the rows' ``bound_model`` and
        ``bound_omits``, the omissions joined by ``"; "``).
    """
    rows = []
    for label, rec, bound in zip(labels, records, bounds, strict=True):
        R_true = np.asarray(label["R"], float)
        phi_t, theta_t, gamma_t = angles_from_rotation(R_true)
        ok = rec["status"] == "ok"
        sigma = rec.get("sigma_arcsec") if ok else None
        row: dict[str, Any] = {
            "index": label["sample"]["index"], "image": label["sample"]["image"],
            "status": rec["status"], "error": rec.get("error") or "",
            "phi_true_deg": float(np.rad2deg(phi_t)), "theta_true_deg": float(np.rad2deg(theta_t)),
            "gamma_true_deg": float(np.rad2deg(gamma_t)),
        }
        for m in METRICS:
            row[f"{m}_arcsec"] = None
        for k in ("phi", "theta", "gamma"):
            row[f"sigma_{k}_arcsec"] = sigma[k] if sigma else None
        row["residual_px"] = rec.get("residual_px")
        if ok and rec.get("rotation") is None:  # a round cut's roll: phi, theta, normal
            for m, err in record_errors(R_true, rec).items():
                row[f"{m}_arcsec"] = _arcsec(err)
        elif ok:
            R_est = np.asarray(rec["rotation"], float)
            for m, err in pose_errors(R_true, R_est, angles_from_rotation(R_est)).items():
                row[f"{m}_arcsec"] = _arcsec(err)
        row["bright_e"] = bound["bright_e"]
        for m in METRICS:
            row[f"crb_{m}_arcsec"] = _arcsec(bound["sigma"][m]) if bound["sigma"] else None
        row["bound_model"] = bound.get("bound_model")
        row["bound_omits"] = "; ".join(bound.get("bound_omits") or ())
        rows.append(row)
    return rows


def summarize(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """RMS, p95 and maximum of each |error| (arcsec), the bound's RMS and the failures.

    ``bound[m]`` holds the RMS of the bound and the ratio RMS error / RMS bound, both over the
    samples that have an error and a bound (None where none has both).
    """
    out: dict[str, Any] = {"samples": len(rows), "bound": {}}
    for m in METRICS:
        out[m] = error_stats([r[f"{m}_arcsec"] for r in rows if r[f"{m}_arcsec"] is not None])
        pairs = np.array([(r[f"{m}_arcsec"], r[f"crb_{m}_arcsec"]) for r in rows
                          if r[f"{m}_arcsec"] is not None and r[f"crb_{m}_arcsec"] is not None],
                         float).reshape(-1, 2)
        if len(pairs):
            rms_err, rms_bound = np.sqrt(np.mean(pairs**2, axis=0))
            out["bound"][m] = {"rms": float(rms_bound),
                               "ratio": float(rms_err / rms_bound) if rms_bound > 0 else None}
        else:
            out["bound"][m] = None
    out["failures"] = [{"index": r["index"], "image": r["image"], "error": r["error"]}
                       for r in rows if r["status"] != "ok"]
    return out


def _fmt(v: float | None, spec: str = ".4f") -> str:
    return "-" if v is None else format(v, spec)


def table(summary: dict[str, Any]) -> str:
    """The summary as a fixed-width text table (Markdown-compatible), then the failures."""
    lines = ["| error (arcsec) | RMS | p95 | max | n | bound RMS | RMS / bound |",
             "| --- | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for m in METRICS:
        s, b = summary[m], summary["bound"].get(m) or {}
        if s is None:
            lines.append(f"| {m} | - | - | - | 0 | {_fmt(b.get('rms'))} | - |")
        else:
            lines.append(f"| {m} | {s['rms']:.4f} | {s['p95']:.4f} | {s['max']:.4f} | "
                         f"{s['count']} | {_fmt(b.get('rms'))} | {_fmt(b.get('ratio'), '.2f')} |")
    fails = summary["failures"]
    lines.append("")
    lines.append(f"failures: {len(fails)} of {summary['samples']}")
    lines += [f"- sample {f['index']} ({f['image']}): {f['error']}" for f in fails]
    return "\n".join(lines)


def _span(values: list[Any], spec: str = "g", unit: str = "") -> str:
    """``a`` when every value is ``a``, else ``a .. b``."""
    vals = sorted({v for v in values if v is not None})
    if not vals:
        return "-"
    if len(vals) == 1:
        return f"{format(vals[0], spec)}{unit}"
    return f"{format(vals[0], spec)} .. {format(vals[-1], spec)}{unit}"


def context(info: dict[str, Any], labels: list[dict[str, Any]], rows: list[dict[str, Any]],
            hashed: int | None, apex: str = "known") -> list[tuple[str, str]]:
    """The dataset's facts the errors depend on, as (name, value) pairs for the report
    (``apex``: the bound's kind, :func:`cornersim.bounds.bound_apex`)."""
    params = [lb["sensor"]["parameters"] for lb in labels]
    poses = (info.get("config") or {}).get("poses") or {}
    cap = ""
    if "theta_max_deg" in poses and poses.get("distribution", "uniform") == "uniform":
        cap = f" (config: {poses.get('theta_min_deg', 0.0):g} .. {poses['theta_max_deg']:g})"
    bright = [r["bright_e"] for r in rows]
    psf = _span([f"{p['psf']} {p['psf_sigma_px']:g} px" if p["psf"] == "gaussian" else p["psf"]
                 for p in params], "s")
    # cornersim.bounds.label_bound images the coverage through a diffraction label's optics.
    through = (" through the label's optics (the solver's optical model: the face's defocus"
               " and the ghost as its fit has them)"
               if any((lb.get("optics") or {}).get("model") == "diffraction" for lb in labels)
               else "")
    cut = [(lb.get("cube") or {}).get("cut", "triangle") for lb in labels]
    cuts = f", cut {_span(cut, 's')}" if set(cut) != {"triangle"} else ""
    models = models_text([r.get("bound_model") for r in rows], through)
    omits = omissions_text([r.get("bound_omits") or "" for r in rows])
    return [
        ("samples", str(len(labels))),
        ("pixel size", _span([lb["pixel_mm"] for lb in labels], "g", " mm")),
        ("image", _span([f"{lb['width']} x {lb['height']}" for lb in labels], "s", " px")),
        ("cube", f"l = {_span([lb['l_mm'] for lb in labels])} mm, "
                 f"n = {_span([lb['n'] for lb in labels])}" + cuts),
        ("optics", f"acceptance half-angle {_span([lb['acceptance_deg'] for lb in labels])} "
                   f"deg, PSF {psf}"),
        ("sensor", "; ".join(sorted({f"{p['name']}, {p['bits']}-bit"
                                     + (", noise-free" if p["noise_free"] else "")
                                     for p in params}))),
        ("electrons of a lit pixel",
         f"{min(bright):.4g} .. {max(bright):.4g} e- (median {np.median(bright):.4g})"),
        ("tilt theta", f"{_span([round(r['theta_true_deg'], 3) for r in rows])} deg" + cap),
        ("bound", f"Cramér–Rao, per sample ({models}, the "
                  "sensor's noise, levels as nuisance, "
                  + ("apex position fitted (a nuisance too)" if apex == "free" else "apex known")
                  + ")"),
        *([("bound leaves out", omits)] if omits else []),
        ("integrity", "counts, files, tables, angles vs R checked; "
                      + (f"{hashed} SHA-256 verified" if hashed is not None
                         else "no sha256sums.txt (made before hashes were recorded)")),
    ]


def _plots(paths: list[Path], rows: list[dict[str, Any]]) -> None:
    """The three plots, saved to ``paths`` (in :data:`PLOTS` order)."""
    from matplotlib.ticker import NullFormatter

    from cornersim.study.plotting import new_figure, save_figure

    ok = [r for r in rows if r["geodesic_arcsec"] is not None]
    theta = np.array([r["theta_true_deg"] for r in ok])
    phi = np.array([r["phi_true_deg"] for r in ok])
    geo = np.array([r["geodesic_arcsec"] for r in ok])

    fig = new_figure()
    ax = fig.add_subplot()
    ax.plot(theta, geo, "o", ms=4)
    ax.set(xlabel="true theta (deg)", ylabel="geodesic error (arcsec)", title="error vs tilt")
    save_figure(fig, paths[0])

    fig = new_figure()
    ax = fig.add_subplot()
    sc = ax.scatter(phi, theta, c=geo, s=30, cmap="viridis")
    fig.colorbar(sc, ax=ax, label="geodesic error (arcsec)")
    ax.set(xlabel="true phi (deg)", ylabel="true theta (deg)", title="error over (phi, theta)")
    save_figure(fig, paths[1])

    own = any(r["sigma_theta_arcsec"] is not None for r in ok)
    prefix = "sigma" if own else "crb"
    fig = new_figure()
    ax = fig.add_subplot()
    for k, marker in (("theta", "o"), ("phi", "s"), ("gamma", "^")):
        pairs = [(r[f"{prefix}_{k}_arcsec"], abs(r[f"{k}_arcsec"])) for r in ok
                 if r[f"{prefix}_{k}_arcsec"] is not None and r[f"{k}_arcsec"] is not None]
        if pairs:
            s, e = np.array(pairs).T
            ax.loglog(s, np.maximum(e, 1e-6), marker, ms=4, label=k, linestyle="none")
    lim = ax.get_xlim()
    ax.loglog(lim, lim, "k--", lw=1, label="|error| = sigma")
    what = "estimated sigma" if own else "Cramér–Rao bound"
    ax.set(xlabel=f"{what} (arcsec)", ylabel="|actual error| (arcsec)",
           title=f"{what} vs actual error")
    ax.xaxis.set_minor_formatter(NullFormatter())  # decade labels only: minor ones overlap
    ax.yaxis.set_minor_formatter(NullFormatter())
    ax.legend()
    save_figure(fig, paths[2])


def report_dir(root: Path, out: str | Path | None, name: str) -> tuple[Path, bool]:
    """The report folder, created: ``out``, else a new ``root/reports/<name>-<k>``.

    Returns
    -------
    (Path, bool)
        The folder and whether this call created it (a new default folder is never one that
        held another report).

    Raises
    ------
    CornersimError
        If ``out`` is a file, lies under a file, or cannot be created.
    """
    if out is not None:
        path = Path(out)
        existed = path.is_dir()
        if path.exists() and not existed:
            raise CornersimError(f"--out {path} is a file, not a folder")
        for parent in path.parents:
            if parent.exists() and not parent.is_dir():
                raise CornersimError(f"--out {path}: {parent} is a file, not a folder")
        try:
            path.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise CornersimError(f"cannot create {path}: {exc.strerror or exc}") from None
        return path, not existed
    base = root / REPORTS
    try:
        base.mkdir(exist_ok=True)
        for k in range(1, 100_000):
            path = base / f"{name}-{k}"
            try:
                path.mkdir()
            except FileExistsError:
                continue
            return path, True
    except OSError as exc:
        raise CornersimError(f"cannot create a report folder in {base}: "
                             f"{exc.strerror or exc}") from None
    raise CornersimError(f"{base} holds too many reports named {name}-*")


def write_report(out: Path, created: bool, title: str, intro: str,
                 facts: list[tuple[str, str]], rows: list[dict[str, Any]],
                 summary: dict[str, Any], previews: list[Path] | None = None) -> None:
    """Write the per-sample tables, the plots, the contact sheet of ``previews`` (when there
    are any) and ``report.md`` (last) into ``out``.

    The files are written to temporaries and renamed into place together once all are
    written, so a failed write (a full disk) changes none of them; a folder ``created`` for
    this report is removed again then, so a failed report leaves nothing behind.
    """
    import pandas as pd

    def csv_text() -> str:
        buf = io.StringIO()
        writer = csv.DictWriter(buf, fieldnames=list(rows[0]), lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)
        return buf.getvalue()

    frame = pd.DataFrame(rows).rename(columns={"index": "sample_index"})
    for col in frame.columns:  # typed float64 even where every value is None (NaN)
        if col.endswith(("_arcsec", "_deg", "_px", "_e")):
            frame[col] = frame[col].astype("float64")
    report = [f"# {title}", "", intro, "", "## Dataset", "",
              *(f"- {k}: {v}" for k, v in facts), "", "## Errors", "", table(summary), "",
              f"Per-sample errors: `{ERRORS_CSV}`, `{ERRORS_PARQUET}` (joins `labels.parquet` on "
              "`sample_index`). Plots: " + ", ".join(f"`{p}`" for p in PLOTS) + "."]
    sheet = list(previews or [])[:SHEET_SAMPLES]
    if sheet:
        report += ["", "## Samples", "",
                   f"The first {len(sheet)} samples' previews (`previews/` of the dataset):", "",
                   f"![contact sheet]({CONTACT_SHEET})"]
    text = "\n".join(report) + "\n"
    try:
        with contextlib.ExitStack() as stack:
            # Every file goes to a temporary first and all are renamed together at the end
            # (report.md last): a failed write (a full disk) replaces none of them.
            names = (REPORT, *PLOTS, ERRORS_PARQUET, ERRORS_CSV, *([CONTACT_SHEET] * bool(sheet)))
            tmp = {name: stack.enter_context(atomic_path(out / name)) for name in names}
            if sheet:
                from cornersim.preview import contact_sheet

                contact_sheet(sheet, tmp[CONTACT_SHEET])
            tmp[ERRORS_CSV].write_text(csv_text(), encoding="utf-8")
            frame.to_parquet(tmp[ERRORS_PARQUET], index=False)
            _plots([tmp[p] for p in PLOTS], rows)
            tmp[REPORT].write_text(text, encoding="utf-8")
    except (OSError, CornersimError) as exc:
        if created:
            shutil.rmtree(out, ignore_errors=True)
        # name the report folder, not a temporary file (atomic_path: "cannot write X: why")
        why = exc.strerror if isinstance(exc, OSError) else str(exc).rsplit(": ", 1)[-1]
        raise CornersimError(f"cannot write the report in {out}: {why or exc}") from None
    except BaseException:
        if created:
            shutil.rmtree(out, ignore_errors=True)
        raise


def evaluate(root: Path, check: Any, records: list[dict[str, Any]], out: str | Path | None,
             name: str, title: str, intro: str, bound: bool = True,
             apex: str = "free") -> dict[str, Any]:
    """Score ``records`` against a checked dataset and write the report folder.

    Parameters
    ----------
    root : Path
        The dataset folder.
    check : cornersim.dataset.integrity.DatasetCheck
        The dataset as checked (labels, lit levels, hashes).
    records : list of dict
        One estimate per label (see :func:`score_rows`).
    out : path or None
        The report folder (None: a new ``root/reports/<name>-<k>``).
    name, title, intro : str
        Default folder stem, the report's title and its first paragraph.
    bound : bool
        Compute the per-sample Cramér–Rao bound (False: leave it out; faster).
    apex : str
        The bound's kind, matching how the samples were solved
        (:func:`cornersim.bounds.bound_apex`): ``"free"`` (the apex position fitted, the
        solver's default) or ``"known"``.

    Returns
    -------
    dict
        :func:`summarize`'s summary with ``bound_apex`` (``apex``), ``context`` (the facts)
        and ``report_dir``.
    """
    from cornersim.bounds import label_bound

    bounds = [label_bound(lb, lv, bound, apex) for lb, lv in zip(check.labels, check.levels,
                                                                  strict=True)]
    rows = score_rows(check.labels, records, bounds)
    summary = summarize(rows)
    summary["bound_apex"] = apex
    facts = context(check.info, check.labels, rows, check.hashed, apex)
    folder, created = report_dir(root, out, name)
    from cornersim.dataset import layout

    previews = [layout.preview_path(root, int(lb["sample"]["index"])) for lb in check.labels]
    write_report(folder, created, title, intro, facts, rows, summary,
                 [p for p in previews if p.is_file()])
    summary["context"] = [list(f) for f in facts]
    summary["report_dir"] = str(folder)
    return summary


def print_report(command: str, summary: dict[str, Any]) -> None:
    """Print what ``report.md`` says: the context, the table and where the files are."""
    out = Path(summary["report_dir"])
    print(command)
    for k, v in summary["context"]:
        print(f"  {k}: {v}")
    print(table(summary))
    print(f"report: {out / REPORT}, per-sample errors: {out / ERRORS_CSV}, {out / ERRORS_PARQUET}")
