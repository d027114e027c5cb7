"""The benchmark report: the seed's Table 1 beside ours, the accuracy table, and their plots.

Inputs are plain data, so the report can be rebuilt from saved results:

* **timings**: a list of runs, each a dict ``{stage: seconds}`` with the stage names of
  :data:`STAGES` (missing stages are allowed);
* **metrics**: a list of per-face dicts as returned by
  :func:`fxlab.bench.accuracy.evaluate_sample` (keys of :data:`METRICS`, plus ``"yaw_deg"``,
  ``"item"`` and, for a failed face, ``"error"``).

Everything is written atomically (:func:`fxlab.core.atomic_write`): a report folder never holds a
half-written table or plot.
"""
from __future__ import annotations

import csv
import io
import math
import os
from pathlib import Path

import numpy as np

from ..core.io import atomic_write, write_json

#: Stages of Table 1: key -> (row label, the seed's figure in seconds or None where not given).
STAGES = {
    "landmarks": ("Landmark detection", 17.2),
    "camera": ("Camera fit", 57.0),
    "shape_expression": ("Shape + expression fit", 1.3),
    "colour": ("Colour fit", 132.0),
    "render_composite": ("Rendering and compositing", None),
    "total": ("Total", 526.0),
}

#: Accuracy metrics: key -> (label, unit, what it measures). Lower is better for all of them.
METRICS = {
    "landmark_nme": ("Landmark error (detector)", "% IOD",
                     "detected vs true 68 landmarks, mean point error / inter-ocular distance"),
    "fit_landmark_px": ("Landmark reprojection", "px",
                        "fitted model landmarks vs the landmarks fitted to, mean distance"),
    "photometric_rmse": ("Photometric error", "sRGB [0,1]",
                         "rendered fit vs photo, RMSE over the face pixels"),
    "vertex_rmse_mm": ("Shape recovery", "mm",
                       "fitted vs true geometry after removing the pose, RMSE over face vertices"),
    "expression_mae": ("Expression recovery", "weight",
                       "fitted vs true blendshape weights, mean absolute error"),
    "identity_rmse": ("Identity coefficients", "prior std",
                      "fitted vs true identity coefficients alpha, RMS (units of the N(0, 1) prior)"),
    "rotation_err_deg": ("Head rotation error", "deg", "angle between fitted and true head rotation"),
    "fov_err_deg": ("Field-of-view error", "deg", "fitted vs true horizontal field of view, absolute"),
    "albedo_rmse": ("Albedo recovery", "linear RGB", "fitted vs true albedo, RMSE over face vertices"),
    "transfer_rmse": ("Transfer error", "sRGB [0,1]",
                      "transferred image vs the true render of the target with the source's "
                      "expression, RMSE over the face"),
    "transfer_rmse_unchanged": ("Transfer error of doing nothing", "sRGB [0,1]",
                                "the untouched target photo vs the same truth (the baseline to beat)"),
}

#: Seed figures of Table 1, seconds (None: not given in the seed report).
SEED_TABLE1 = {k: v[1] for k, v in STAGES.items()}


def _fmt(x, digits=3):
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "n.a."
    if isinstance(x, (int, np.integer)):
        return str(int(x))
    ax = abs(x)
    if ax >= 100:
        return f"{x:.0f}"
    return f"{x:.{digits}g}" if ax > 0 else "0"


def speed_table(timings, *, cores=None):
    """Table 1: per stage, the seed's seconds, our median (and spread) and the speed-up.

    Parameters
    ----------
    timings : list of dict ``{stage: seconds}``
        One dict per run (several runs: the median is reported).
    cores : int, optional
        The machine's core count (default ``os.cpu_count()``), reported in the table's caption.

    Returns
    -------
    dict with ``"columns"`` (list of str), ``"rows"`` (list of lists, one per stage present in any
    run or in the seed's table) and ``"caption"`` (str).

    Examples
    --------
    >>> t = speed_table([{"camera": 0.02, "total": 0.5}, {"camera": 0.04, "total": 0.7}], cores=2)
    >>> t["columns"][:3]
    ['Stage', 'Seed (s)', 'fxlab median (s)']
    >>> [r[2] for r in t["rows"] if r[0] in ("Camera fit", "Total")]
    ['0.03', '0.6']
    """
    cores = cores or os.cpu_count() or 1
    rows = []
    for key, (label, seed) in STAGES.items():
        vals = [float(r[key]) for r in timings if r.get(key) is not None]
        med = float(np.median(vals)) if vals else None
        lo = float(np.min(vals)) if vals else None
        hi = float(np.max(vals)) if vals else None
        speedup = seed / med if (seed is not None and med) else None
        rows.append([label, _fmt(seed), _fmt(med), f"{_fmt(lo)} - {_fmt(hi)}" if vals else "n.a.",
                     (_fmt(speedup) + "x") if speedup else "n.a."])
    caption = (f"Seconds per transfer (one photo pair). fxlab: median of {len(timings)} run(s) on "
               f"{cores} CPU core(s); seed: the seed report's Table 1.")
    return {"columns": ["Stage", "Seed (s)", "fxlab median (s)", "fxlab min - max (s)", "Speed-up"],
            "rows": rows, "caption": caption}


def _metric_values(metrics, key):
    vals = [m.get(key) for m in metrics if "error" not in m]
    return np.array([float(v) for v in vals if v is not None and np.isfinite(v)], float)


def accuracy_table(metrics):
    """Accuracy over a synthetic set: per metric, faces, median, mean, 90th percentile, max.

    Parameters
    ----------
    metrics : list of dict
        Per-face results (see :data:`METRICS`). Faces with an ``"error"`` key are counted as
        failures and left out of the statistics.

    Returns
    -------
    dict with ``"columns"``, ``"rows"`` (one per metric that any face reports) and ``"caption"``.

    Examples
    --------
    >>> t = accuracy_table([{"vertex_rmse_mm": 1.0}, {"vertex_rmse_mm": 3.0}, {"error": "x"}])
    >>> t["rows"][0][:4]
    ['Shape recovery', 'mm', '2', '2']
    >>> "1 of 3 faces failed" in t["caption"]
    True
    >>> accuracy_table([{"vertex_rmse_mm": 1.0}, {"kind": "pair"}])["caption"]
    'Accuracy over 1 synthetic face(s) and 1 transfer pair(s) with ground truth.'
    """
    rows = []
    for key, (label, unit, _) in METRICS.items():
        v = _metric_values(metrics, key)
        if v.size == 0:
            continue
        rows.append([label, unit, str(v.size), _fmt(float(np.median(v))), _fmt(float(np.mean(v))),
                     _fmt(float(np.percentile(v, 90))), _fmt(float(np.max(v)))])
    failed = sum(1 for m in metrics if "error" in m)
    n_pairs = sum(1 for m in metrics if m.get("kind") == "pair")
    what = f"{len(metrics) - n_pairs} synthetic face(s)"
    if n_pairs:
        what += f" and {n_pairs} transfer pair(s)"
    caption = f"Accuracy over {what} with ground truth."
    if failed:
        caption += f" {failed} of {len(metrics)} faces failed and are not in the statistics."
    missed = sum(1 for m in metrics if m.get("detected") is False)
    if missed:
        tried = sum(1 for m in metrics if "detected" in m)
        caption += f" The landmark detector found no face in {missed} of {tried} images."
    return {"columns": ["Metric", "Unit", "Faces", "Median", "Mean", "90th pct", "Max"],
            "rows": rows, "caption": caption}


def to_markdown(table, *, title=None):
    """A table dict (``columns``, ``rows``, ``caption``) as a GitHub-flavoured Markdown string."""
    lines = []
    if title:
        lines += [f"### {title}", ""]
    cols = table["columns"]
    lines.append("| " + " | ".join(cols) + " |")
    lines.append("|" + "|".join("---" if i == 0 else "---:" for i in range(len(cols))) + "|")
    for r in table["rows"]:
        lines.append("| " + " | ".join(str(c) for c in r) + " |")
    if table.get("caption"):
        lines += ["", table["caption"]]
    return "\n".join(lines) + "\n"


def to_text(table):
    """A table dict as aligned plain text, for printing to a terminal."""
    cols = table["columns"]
    cells = [cols] + [[str(c) for c in r] for r in table["rows"]]
    w = [max(len(r[i]) for r in cells) for i in range(len(cols))]
    out = []
    for j, r in enumerate(cells):
        out.append("  ".join(c.ljust(w[i]) if i == 0 else c.rjust(w[i]) for i, c in enumerate(r)))
        if j == 0:
            out.append("  ".join("-" * x for x in w))
    if table.get("caption"):
        out.append(table["caption"])
    return "\n".join(out)


def write_csv(path, table):
    """Write a table dict as CSV (header row, then the rows), atomically."""
    buf = io.StringIO()
    wr = csv.writer(buf)
    wr.writerow(table["columns"])
    wr.writerows(table["rows"])
    with atomic_write(path, "w") as f:
        f.write(buf.getvalue())


def _save_figure(fig, path):
    with atomic_write(path, "wb") as f:
        fig.savefig(f, format="png", dpi=110, bbox_inches="tight")
    import matplotlib.pyplot as plt
    plt.close(fig)


def _plt():
    # No backend switching here: matplotlib itself falls back to Agg without a display, and a
    # notebook keeps its inline backend (so the figures returned here show up there).
    import matplotlib.pyplot as plt
    return plt


def plot_speed(timings, path=None):
    """Bar chart of seconds per stage, seed vs fxlab median, log scale. Returns the figure.

    Parameters
    ----------
    timings : list of dict ``{stage: seconds}``
    path : str or Path, optional
        Write the figure there as PNG (atomically) and close it.
    """
    plt = _plt()
    keys = [k for k in STAGES if any(r.get(k) is not None for r in timings) or STAGES[k][1] is not None]
    ours = [float(np.median([r[k] for r in timings if r.get(k) is not None]))
            if any(r.get(k) is not None for r in timings) else np.nan for k in keys]
    seed = [STAGES[k][1] if STAGES[k][1] is not None else np.nan for k in keys]
    fig, ax = plt.subplots(figsize=(7, 3.6))
    x = np.arange(len(keys))
    ax.bar(x - 0.2, seed, 0.4, label="seed report", color="#bbbbbb")
    ax.bar(x + 0.2, ours, 0.4, label="fxlab (median)", color="#1f77b4")
    ax.set_yscale("log")
    ax.set_xticks(x, [STAGES[k][0].replace(" + ", "+\n").replace(" and ", " &\n") for k in keys], fontsize=8)
    ax.set_ylabel("seconds per transfer (log)")
    ax.set_title("Speed per stage")
    ax.legend(fontsize=8)
    fig.tight_layout()
    if path is not None:
        _save_figure(fig, path)
    return fig


def plot_transfer(source, target, result, path=None, *, titles=("source S", "target T", "T with the expression of S")):
    """Source, target and transferred photo side by side (the README's front-page figure).

    Parameters
    ----------
    source, target, result : (H, W, 3) float sRGB images in [0, 1] (any sizes).
    path : str or Path, optional, PNG output (atomic; the figure is closed after writing).
    """
    plt = _plt()
    ims = [np.clip(np.asarray(x, np.float32), 0, 1) for x in (source, target, result)]
    widths = [im.shape[1] / im.shape[0] for im in ims]
    fig, axes = plt.subplots(1, 3, figsize=(3.2 * sum(widths), 3.6), gridspec_kw={"width_ratios": widths})
    for ax, im, t in zip(axes, ims, titles):
        ax.imshow(im)
        ax.set_title(t, fontsize=10)
        ax.axis("off")
    fig.tight_layout()
    if path is not None:
        _save_figure(fig, path)
    return fig


def _present(metrics):
    return [k for k in METRICS if _metric_values(metrics, k).size]


def plot_histograms(metrics, path=None):
    """One histogram per accuracy metric over the faces. Returns the figure (or None if no metric).

    Parameters
    ----------
    metrics : list of dict (per face)
    path : str or Path, optional
        PNG output (atomic); the figure is closed after writing.
    """
    keys = _present(metrics)
    if not keys:
        return None
    plt = _plt()
    nc = min(3, len(keys))
    nr = int(math.ceil(len(keys) / nc))
    fig, axes = plt.subplots(nr, nc, figsize=(3.4 * nc, 2.6 * nr), squeeze=False)
    for ax, k in zip(axes.flat, keys):
        v = _metric_values(metrics, k)
        ax.hist(v, bins=max(5, min(30, v.size // 2 or 1)), color="#1f77b4", alpha=0.85)
        ax.axvline(np.median(v), color="k", lw=1, ls="--", label=f"median {_fmt(float(np.median(v)))}")
        ax.set_title(METRICS[k][0], fontsize=9)
        ax.set_xlabel(METRICS[k][1], fontsize=8)
        ax.legend(fontsize=7)
    for ax in list(axes.flat)[len(keys):]:
        ax.axis("off")
    fig.suptitle("Error distributions over the synthetic set", fontsize=10)
    fig.tight_layout()
    if path is not None:
        _save_figure(fig, path)
    return fig


def plot_error_vs_yaw(metrics, path=None):
    """Each metric against the true head yaw (degrees), one panel per metric. None if no yaw."""
    keys = _present(metrics)
    ok = [m for m in metrics if "error" not in m and m.get("yaw_deg") is not None]
    if not keys or not ok:
        return None
    plt = _plt()
    nc = min(3, len(keys))
    nr = int(math.ceil(len(keys) / nc))
    fig, axes = plt.subplots(nr, nc, figsize=(3.4 * nc, 2.6 * nr), squeeze=False)
    for ax, k in zip(axes.flat, keys):
        pts = [(m["yaw_deg"], m[k]) for m in ok if m.get(k) is not None and np.isfinite(m[k])]
        if pts:
            yaw, val = np.array(pts, float).T
            ax.scatter(yaw, val, s=10, alpha=0.7)
        ax.set_title(METRICS[k][0], fontsize=9)
        ax.set_xlabel("true yaw (deg)", fontsize=8)
        ax.set_ylabel(METRICS[k][1], fontsize=8)
    for ax in list(axes.flat)[len(keys):]:
        ax.axis("off")
    fig.suptitle("Error versus head yaw", fontsize=10)
    fig.tight_layout()
    if path is not None:
        _save_figure(fig, path)
    return fig


def write_report(out_dir, *, timings=None, metrics=None, cores=None, extra=None, cold=None):
    """Write the whole report into ``out_dir``: Markdown, CSV, JSON and PNG files.

    Parameters
    ----------
    out_dir : str or Path
        Created if needed.
    timings : list of dict, optional
        Runs of the speed benchmark (see :func:`speed_table`).
    metrics : list of dict, optional
        Per-face accuracy results (see :func:`accuracy_table`).
    cores : int, optional
        Core count for the caption (default ``os.cpu_count()``).
    extra : dict, optional
        Settings and notes stored in ``results.json`` beside the raw timings and metrics.
    cold : dict command -> list of seconds, optional
        Cold command-line wall times (:func:`fxlab.bench.cold.benchmark_cold`), shown beside
        Table 1 (``cold_csv``).

    Returns
    -------
    dict name -> Path of every file written: ``report_md``, ``speed_csv``, ``accuracy_csv``,
    ``results_json``, ``speed_png``, ``histograms_png``, ``error_vs_yaw_png`` (those that apply).

    Examples
    --------
    >>> import tempfile
    >>> d = tempfile.mkdtemp()
    >>> paths = write_report(d, timings=[{"camera": 0.05, "total": 0.4}],
    ...                      metrics=[{"vertex_rmse_mm": 1.2, "yaw_deg": 10.0}])
    >>> sorted(paths)   # doctest: +NORMALIZE_WHITESPACE
    ['accuracy_csv', 'error_vs_yaw_png', 'histograms_png', 'report_md', 'results_json',
     'speed_csv', 'speed_png']
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {}
    md = ["# fxlab benchmark report", ""]
    if timings:
        st = speed_table(timings, cores=cores)
        md += [to_markdown(st, title="Table 1: speed per stage"), ""]
        write_csv(out / "speed.csv", st)
        paths["speed_csv"] = out / "speed.csv"
        plot_speed(timings, out / "speed_per_stage.png")
        paths["speed_png"] = out / "speed_per_stage.png"
        md += ["![speed per stage](speed_per_stage.png)", ""]
    if cold:
        from .cold import cold_table
        ct = cold_table(cold)
        md += [to_markdown(ct, title="Cold command line: what one call costs"), ""]
        write_csv(out / "cold_cli.csv", ct)
        paths["cold_csv"] = out / "cold_cli.csv"
    if metrics:
        at = accuracy_table(metrics)
        md += [to_markdown(at, title="Accuracy on synthetic faces"), ""]
        md += ["| Metric | Meaning |", "|---|---|"]
        md += [f"| {METRICS[k][0]} | {METRICS[k][2]} |" for k in _present(metrics)]
        md.append("")
        write_csv(out / "accuracy.csv", at)
        paths["accuracy_csv"] = out / "accuracy.csv"
        if plot_histograms(metrics, out / "error_histograms.png") is not None:
            paths["histograms_png"] = out / "error_histograms.png"
            md += ["![error histograms](error_histograms.png)", ""]
        if plot_error_vs_yaw(metrics, out / "error_vs_yaw.png") is not None:
            paths["error_vs_yaw_png"] = out / "error_vs_yaw.png"
            md += ["![error versus yaw](error_vs_yaw.png)", ""]
    write_json(out / "results.json", {"cores": cores or os.cpu_count(), "timings": timings or [], "cold_cli_s": cold or {},
                                      "metrics": metrics or [], "settings": extra or {}})
    paths["results_json"] = out / "results.json"
    with atomic_write(out / "report.md", "w") as f:
        f.write("\n".join(md))
    paths["report_md"] = out / "report.md"
    return paths
