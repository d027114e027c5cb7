"""The report writer: tables and plots from a tiny fake metrics list, written atomically."""
import csv
import json

import numpy as np
import pytest

from fxlab.bench import report

TIMINGS = [{"landmarks": 0.30, "camera": 0.010, "shape_expression": 0.020, "colour": 0.05,
            "render_composite": 0.4, "total": 0.80},
           {"landmarks": 0.50, "camera": 0.030, "shape_expression": 0.040, "colour": 0.07,
            "render_composite": 0.6, "total": 1.20},
           {"landmarks": 0.40, "camera": 0.020, "shape_expression": 0.030, "colour": 0.06,
            "render_composite": 0.5, "total": 1.00}]
METRICS = [{"item": f"s{i}", "yaw_deg": y, "vertex_rmse_mm": v, "landmark_nme": n}
           for i, (y, v, n) in enumerate([(-30, 2.0, 3.0), (0, 1.0, 2.0), (30, 3.0, 4.0), (10, 5.0, 1.0)])]
METRICS.append({"item": "s9", "error": "NoFaceError: no face"})
METRICS[0]["detected"] = False
METRICS[1]["detected"] = True


def test_speed_table_medians_and_speedups():
    t = report.speed_table(TIMINGS, cores=2)
    rows = {r[0]: r for r in t["rows"]}
    assert rows["Camera fit"][1] == "57" and rows["Camera fit"][2] == "0.02"
    assert rows["Camera fit"][4] == "2850x"  # 57 / 0.02
    assert rows["Total"][2] == "1" and rows["Total"][4] == "526x"
    assert rows["Rendering and compositing"][1] == "n.a." and rows["Rendering and compositing"][4] == "n.a."
    assert rows["Landmark detection"][3] == "0.3 - 0.5"
    assert "median of 3 run(s) on 2 CPU core(s)" in t["caption"]


def test_accuracy_table_statistics_skip_failures():
    t = report.accuracy_table(METRICS)
    rows = {r[0]: r for r in t["rows"]}
    v = [2.0, 1.0, 3.0, 5.0]
    r = rows["Shape recovery"]
    assert r[2] == "4" and float(r[3]) == pytest.approx(np.median(v)) and float(r[4]) == pytest.approx(np.mean(v))
    assert float(r[5]) == pytest.approx(np.percentile(v, 90), rel=1e-2) and float(r[6]) == 5.0
    assert "Transfer error" not in rows  # no face reports it
    assert "1 of 5 faces failed" in t["caption"]
    assert "found no face in 1 of 2 images" in t["caption"]


def test_markdown_and_text():
    md = report.to_markdown(report.speed_table(TIMINGS, cores=2), title="Table 1")
    lines = md.splitlines()
    assert lines[0] == "### Table 1"
    assert lines[2].startswith("| Stage | Seed (s) |") and lines[3].startswith("|---|---:")
    assert sum(1 for l in lines if l.startswith("| ")) == 1 + len(report.STAGES)
    txt = report.to_text(report.accuracy_table(METRICS))
    assert "Shape recovery" in txt and "Median" in txt.splitlines()[0]


def test_write_report_files(tmp_path):
    paths = report.write_report(tmp_path / "out", timings=TIMINGS, metrics=METRICS, cores=2,
                                extra={"runs": 3})
    for key in ("report_md", "speed_csv", "accuracy_csv", "results_json", "speed_png",
                "histograms_png", "error_vs_yaw_png"):
        assert paths[key].is_file() and paths[key].stat().st_size > 0, key
    for key in ("speed_png", "histograms_png", "error_vs_yaw_png"):
        assert paths[key].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with open(paths["speed_csv"]) as f:
        rows = list(csv.reader(f))
    assert rows[0][0] == "Stage" and len(rows) == 1 + len(report.STAGES)
    res = json.loads(paths["results_json"].read_text())
    assert res["cores"] == 2 and len(res["metrics"]) == 5 and res["settings"] == {"runs": 3}
    md = paths["report_md"].read_text()
    assert "![error versus yaw](error_vs_yaw.png)" in md and "Shape recovery" in md
    # nothing half-written: no temporary files left beside the outputs
    assert not [p for p in (tmp_path / "out").iterdir() if p.name.startswith(".")]


def test_write_report_is_atomic_on_failure(tmp_path, monkeypatch):
    out = tmp_path / "out"
    report.write_report(out, timings=TIMINGS)
    before = (out / "speed.csv").read_text()

    def boom(*a, **k):
        raise RuntimeError("disk full")

    monkeypatch.setattr(report, "plot_speed", boom)
    with pytest.raises(RuntimeError):
        report.write_report(out, timings=[{"total": 99.0}])
    # the CSV was rewritten completely (new figures) or not at all; never a partial file
    text = (out / "speed.csv").read_text()
    assert text != before and "99" in text and text.count("\n") == 1 + len(report.STAGES)
    assert not [p for p in out.iterdir() if p.name.startswith(".")]


def test_save_figure_leaves_nothing_on_error(tmp_path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = plt.figure()
    fig.savefig = lambda *a, **k: (_ for _ in ()).throw(OSError("no space"))
    with pytest.raises(OSError):
        report._save_figure(fig, tmp_path / "a.png")
    assert list(tmp_path.iterdir()) == []


def test_transfer_figure(tmp_path):
    a, b, c = np.zeros((40, 30, 3)), np.ones((50, 50, 3)), np.full((50, 50, 3), 0.5)
    report.plot_transfer(a, b, c, tmp_path / "t.png")
    assert (tmp_path / "t.png").read_bytes()[:4] == b"\x89PNG" and len(list(tmp_path.iterdir())) == 1
