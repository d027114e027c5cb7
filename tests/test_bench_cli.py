"""`fxlab bench`: argument checks (fast) and a real end-to-end run (slow, prints its figures)."""
import json

import pytest

from fxlab.cli import main


@pytest.mark.parametrize("argv, message", [
    (["--runs", "0"], "--runs must be at least 1"),
    (["--jobs", "0"], "--jobs must be at least 1"),
    (["--source", "a.jpg"], "give both --source and --target"),
    (["--source", "nope.jpg", "--target", "nope2.jpg"], "no such file"),
    (["--synthetic", "/nonexistent/synth"], "no such folder"),
    (["--no-speed", "--no-accuracy"], "nothing to do"),
    (["--n-synthetic", "1"], "at least 2"),
    (["--cold-runs", "-1"], "--cold-runs"),
    (["--eos", "--eos-faces", "0"], "--eos-faces must be at least 1"),
    (["--eos", "--no-speed"], "drop --no-speed"),
])
def test_bad_arguments_are_clean_errors(argv, message, capsys):
    assert main(["bench", *argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith("fxlab bench: error:") and message in err
    assert "Traceback" not in err


@pytest.mark.slow
def test_bench_end_to_end(tmp_path, capsys):
    out = tmp_path / "report"
    rc = main(["bench", "--runs", "3", "--n-synthetic", "4", "--size", "192", "--jobs", "2",
               "--out", str(out), "--no-progress"])
    printed = capsys.readouterr().out
    with capsys.disabled():
        print("\n" + printed)
    assert rc == 0
    for name in ("report.md", "speed.csv", "accuracy.csv", "results.json", "speed_per_stage.png",
                 "error_histograms.png", "error_vs_yaw.png", "transfer_result.png", "transfer_figure.png"):
        assert (out / name).is_file(), name
    res = json.loads((out / "results.json").read_text())
    assert len(res["timings"]) == 3 and res["cores"] >= 1
    assert all(t["total"] >= t["camera"] + t["shape_expression"] + t["colour"] for t in res["timings"])
    faces = [m for m in res["metrics"] if m.get("kind") == "face"]
    pairs = [m for m in res["metrics"] if m.get("kind") == "pair"]
    assert len(faces) == 4 and len(pairs) == 2, res["metrics"]
    assert all(m["rotation_err_deg"] < 15 for m in faces)
    assert "Shape + expression fit" in printed and "Transfer error" in printed


def test_speed_arguments(tmp_path):
    from fxlab.bench import speed
    from fxlab.core import InvalidInputError
    with pytest.raises(InvalidInputError, match="default benchmark photos not found"):
        speed.default_pair(tmp_path)
    with pytest.raises(InvalidInputError, match="runs must be at least 1"):
        speed.benchmark_speed("a.jpg", "b.jpg", runs=0)
    if speed.PHOTOS_DIR.is_dir():
        src, tgt = speed.default_pair()
        assert src.is_file() and tgt.is_file() and src != tgt


def test_cold_table_and_report(tmp_path):
    from fxlab.bench import cold, report
    res = {"transfer": {"wall": [1.9, 2.5, 1.7, 2.0, 2.2], "cpu": [1.5, 1.6, 1.4, 1.5, 1.7]},
           "landmarks": {"wall": [0.4, 0.45, 0.5, 0.41, 0.6], "cpu": [0.3] * 5}}
    t = cold.cold_table(res)
    rows = {r[0]: r for r in t["rows"]}
    assert rows["fxlab transfer"][1:] == ["2.00", "1.70 - 2.50", "1.50", "2", "yes"]
    assert rows["fxlab landmarks"][1] == "0.45" and rows["fxlab landmarks"][5] == "yes"
    assert "median of 5 fresh processes" in t["caption"]
    paths = report.write_report(tmp_path, timings=[{"total": 0.5}], cold=res)
    md = paths["report_md"].read_text()
    assert "Cold command line" in md and "Table 1" in md
    assert paths["cold_csv"].read_text().splitlines()[1].startswith("fxlab transfer,2.00,")


@pytest.mark.slow
def test_bench_cold_command_line(tmp_path):
    """Cold wall time per command, fresh processes, median of 5; prints the table."""
    from fxlab.bench import cold, report
    res = cold.benchmark_cold(tmp_path, runs=5, progress=False)
    print("\n" + report.to_text(cold.cold_table(res)))
    assert set(res) == set(cold.TARGETS)
    assert all(len(v["wall"]) == 5 and min(v["wall"]) > 0 and min(v["cpu"]) > 0 for v in res.values())
