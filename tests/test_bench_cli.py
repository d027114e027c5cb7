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
