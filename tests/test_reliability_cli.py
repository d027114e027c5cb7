"""Bad input of every kind on every command (a table, each case a fresh process), kills at random
moments, and the Python API's checks at the door."""
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from fxlab.core.errors import FxlabError, InvalidInputError, LandmarkFileError, ModelFileError

RUN = [sys.executable, "-c", "import sys; from fxlab.cli import main; sys.exit(main(sys.argv[1:]))"]


def _fxlab(args, cwd, timeout=120):
    return subprocess.run(RUN + [str(a) for a in args], cwd=cwd, capture_output=True, text=True, timeout=timeout)


def _tree(d):
    return sorted(str(p.relative_to(d)) for p in Path(d).rglob("*"))


@pytest.fixture()
def work(tmp_path, pair_files):
    """A folder with the pair's photos and landmark files, plus bad ones."""
    for f in pair_files.iterdir():
        (tmp_path / f.name).write_bytes(f.read_bytes())
    (tmp_path / "afile").write_text("x")
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "old.txt").write_text("a previous run")
    lm = json.loads((pair_files / "target.json").read_text())
    for name, size in (("other_size", [300, 256]), ("size_abc", "abc"), ("size_short", [10]), ("size_int", 5)):
        (tmp_path / f"{name}.json").write_text(json.dumps(dict(lm, image_size=size)))
    (tmp_path / "pairs_bad.csv").write_text("source,target\nsource.png\n")
    from fxlab.landmarks import write_pts
    write_pts(tmp_path / "target.pts", lm["landmarks"])  # a .pts file stores no image size
    (tmp_path / "pairs_dup.csv").write_text("source.png,target.png,x.png\ntarget.png,source.png,x.png\n")
    return tmp_path


LM = ["--landmarks-source", "source.json", "--landmarks-target", "target.json"]
T = ["transfer", "source.png", "target.png"]
F = ["fit-landmarks", "--landmarks", "target.json", "--image-size", "256", "256"]
R = ["reconstruct", "target.png", "--landmarks", "target.json"]

#: (id, argv, text the one-line message must contain)
CASES = [
    ("transfer-out-under-a-file", T + ["-o", "afile/x.png"] + LM, "is a file"),
    ("transfer-out-suffix", T + ["-o", "out.txt"] + LM, "must end in"),
    ("transfer-figure-suffix", T + ["-o", "o.png", "--figure", "fig.json"] + LM, "--figure"),
    ("transfer-figure-unwritable", T + ["-o", "o.png", "--figure", "/proc/fig.png"] + LM, "cannot write"),
    ("transfer-figure-same-as-out", T + ["-o", "o.png", "--figure", "o.png"] + LM, "same file"),
    ("transfer-landmarks-other-image", T + ["-o", "o.png", "--landmarks-source", "source.json",
                                           "--landmarks-target", "other_size.json"], "300x256"),
    ("transfer-landmarks-size-abc", T + ["-o", "o.png", "--landmarks-target", "size_abc.json"], "image_size"),
    ("transfer-missing-photo", ["transfer", "nope.png", "target.png", "-o", "o.png"] + LM, "not found"),
    ("transfer-one-photo", ["transfer", "source.png", "-o", "o.png"], "SOURCE TARGET"),
    ("transfer-intensity", T + ["-o", "o.png", "--intensity", "-1"] + LM, "intensity"),
    ("transfer-face-index", T + ["-o", "o.png", "--face-index", "-1"] + LM, "--face-index"),
    ("transfer-jobs", T + ["target.png", "-o", "outdir", "--jobs", "0"], "--jobs"),
    ("transfer-model-missing", T + ["-o", "o.png", "--model", "none.h5"] + LM, "none.h5"),
    ("transfer-pairs-missing", ["transfer", "--pairs", "nope.csv", "-o", "outdir"], "nope.csv"),
    ("transfer-pairs-bad-line", ["transfer", "--pairs", "pairs_bad.csv", "-o", "outdir"], "line 2"),  # the file's line
    ("transfer-batch-into-image", T + ["target.png", "-o", "x.png"], "output folder"),
    ("transfer-pairs-same-output", ["transfer", "--pairs", "pairs_dup.csv", "-o", "outdir"], "lines 1 and 2"),
    ("transfer-out-is-target", T + ["-o", "target.png"] + LM, "is the target photo"),
    ("fit-pts-without-size", ["fit-landmarks", "--landmarks", "target.pts", "--out", "fit.json"], "--image-size"),
    ("fit-out-folder", F + ["--out", "full"], "is a folder"),
    ("fit-out-suffix", F + ["--out", "fit.png"], ".json"),
    ("fit-out-under-a-file", F + ["--out", "afile/fit.json"], "is a file"),
    ("fit-image-size-huge", ["fit-landmarks", "--landmarks", "target.json", "--image-size", "1000000", "1000000",
                             "--out", "fit.json"], "not supported"),
    ("fit-focal-huge", F + ["--out", "fit.json", "--focal-px", "1e12"], "focal"),
    ("fit-image-size-mismatch", F[:3] + ["--image-size", "300", "256", "--out", "fit.json"], "256x256"),
    ("fit-size-abc", ["fit-landmarks", "--landmarks", "size_abc.json", "--image-size", "256", "256",
                      "--out", "fit.json"], "image_size"),
    ("fit-size-int", ["fit-landmarks", "--landmarks", "size_int.json", "--image-size", "256", "256",
                      "--out", "fit.json"], "image_size"),
    ("reconstruct-existing-folder", R + ["-o", "full"], "--force"),
    ("reconstruct-force-other-folder", R + ["-o", "full", "--force"], "not an fxlab reconstruct output"),
    ("reconstruct-force-cwd", R + ["-o", ".", "--force"], "holds the input photo"),
    ("reconstruct-out-is-a-file", R + ["-o", "afile"], "is a file"),
    ("reconstruct-out-under-a-file", R + ["-o", "afile/rec"], "is a file"),
    ("reconstruct-max-side", R + ["-o", "rec", "--max-side", "10"], "--max-side"),
    ("reconstruct-landmarks-other-image", ["reconstruct", "target.png", "--landmarks", "other_size.json",
                                           "-o", "rec"], "300x256"),
    ("reconstruct-missing-photo", ["reconstruct", "nope.png", "-o", "rec"], "not found"),
    ("bench-out-is-a-file", ["bench", "--out", "afile", "--no-accuracy"], "is a file"),
    ("convert-ict-suffix", ["convert-ict", ".", "model.txt"], ".h5"),
]


@pytest.mark.parametrize("argv,needle", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_bad_input_exits_2_with_one_line_and_writes_nothing(work, argv, needle):
    before = _tree(work)
    r = _fxlab(argv, work)
    err = r.stderr.strip()
    assert r.returncode == 2, (r.returncode, err[-2000:])
    lines = err.splitlines()
    assert lines[0].startswith(f"fxlab {argv[0]}: error:"), err[-2000:]
    # one line, except the model-file error, which adds how to get a model
    assert len(lines) == 1 or "how to" in argv[-1] or "convert-ict" in err, err[-2000:]
    assert needle in lines[0], err
    assert "Traceback" not in err
    assert _tree(work) == before  # no output, no temporary file left behind


@pytest.mark.parametrize("out,needle", [("afile", "is a file"), ("afile/set", "is a file"),
                                         ("/proc/synth", "cannot write")])
def test_data_synth_checks_its_output_first(work, out, needle):
    before = _tree(work)
    r = subprocess.run([sys.executable, "-m", "data_synth", "generate", "--n", "2", "--size", "64", "--out", out],
                       cwd=work, capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and needle in r.stderr and "Traceback" not in r.stderr, r.stderr[-2000:]
    assert _tree(work) == before


def test_api_checks_arguments_at_the_door(model, pair_files):
    from fxlab.landmarks import read_landmarks
    from fxlab.transfer.pipeline import fit_photo, transfer_expression, transfer_fits

    src = str(pair_files / "source.png")
    tgt = str(pair_files / "target.png")
    lms = dict(landmarks_source=str(pair_files / "source.json"), landmarks_target=str(pair_files / "target.json"))
    good = read_landmarks(pair_files / "target.json").points
    cases = [
        (dict(model=42), "model"),
        (dict(model="/nonexistent/model.h5"), "model.h5"),
        (dict(fit_max_side=-5), "fit_max_side"),
        (dict(fit_max_side=10), "fit_max_side"),
        (dict(fit_max_side=2.5), "fit_max_side"),
        (dict(intensity=float("nan")), "intensity"),
        (dict(mode="sideways"), "mode"),
        (dict(composite_method="paint"), "composite_method"),
        (dict(mouth_fill="teeth"), "mouth_fill"),
        (dict(regions=["ears"]), "ears"),
        (dict(target_face=-1), "target_face"),
        (dict(landmarks_target={"landmarks": good.tolist()}), "landmarks_target"),
        (dict(landmarks_target=[["a", "b"]] * 68), "landmarks_target"),
        (dict(landmarks_target=good[:60]), "landmarks_target"),
        (dict(landmarks_target=good + 5000), "68 of 68 landmarks"),  # one short line, not 68 indices
    ]
    for kw, needle in cases:
        args = dict(lms, model=model)
        args.update(kw)
        with pytest.raises((InvalidInputError, ModelFileError, LandmarkFileError)) as e:
            transfer_expression(src, tgt, **args)
        assert needle in str(e.value), (kw, str(e.value))
    for img, needle in ((np.zeros((0, 0, 3)), "empty"), (np.zeros((20, 20, 3)), "32x32"),
                        (np.full((64, 64, 3), -3, np.int64), "values"), ("nope.png", "not found"),
                        (3.5, "file path or an image array")):
        with pytest.raises(FxlabError) as e:
            transfer_expression(img, tgt, model=model, **lms)
        assert needle in str(e.value), str(e.value)
        assert isinstance(img, str) or "source image" in str(e.value), str(e.value)
    with pytest.raises(LandmarkFileError, match="300x256"):
        big = np.zeros((256, 300, 3), np.float32)
        fit_photo(model, big, str(pair_files / "target.json"))
    with pytest.raises(InvalidInputError, match="target_fit"):
        transfer_fits(model, tgt, "fit", "fit")
    with pytest.raises(InvalidInputError, match="source_image"):
        transfer_fits(model, tgt, object(), object(), mouth_fill="source")


def test_integer_images_of_any_width_give_the_same_fit(model, pair_files):
    """uint8, uint16, int32 and int64 arrays holding 0..255 are the same 8-bit photo."""
    from fxlab.core.images import read_image, to_uint8
    from fxlab.transfer.pipeline import fit_photo

    img8 = to_uint8(read_image(pair_files / "target.png"))
    lm = str(pair_files / "target.json")
    ref, _, _ = fit_photo(model, img8, lm, dense=True)
    for dt in (np.uint16, np.int32, np.int64):
        p, _, _ = fit_photo(model, img8.astype(dt), lm, dense=True)
        np.testing.assert_allclose(p.gamma, ref.gamma, atol=1e-9)
        np.testing.assert_allclose(p.beta, ref.beta, atol=1e-9)
    p, _, _ = fit_photo(model, str(pair_files / "target.png"), lm)  # a path works too
    np.testing.assert_allclose(p.beta, ref.beta, atol=1e-9)


def _kill_trials(argv, cwd, outputs, complete, seed, trials, t_max):
    """Start a command, SIGKILL it after a random delay; the outputs are absent or complete."""
    rng = np.random.default_rng(seed)
    outcomes = []
    for k in range(trials):
        delay = float(rng.uniform(0.2, t_max))
        p = subprocess.Popen(RUN + [str(a) for a in argv], cwd=cwd, stdout=subprocess.DEVNULL,
                             stderr=subprocess.DEVNULL)
        time.sleep(delay)
        finished = p.poll() is not None
        if not finished:
            os.kill(p.pid, signal.SIGKILL)
        p.wait()
        for o in outputs:
            if o.exists():
                assert complete(o), f"trial {k}: partial output {o} after a kill at {delay:.2f} s"
        outcomes.append(finished)
        for o in outputs:  # the next trial starts from nothing
            if o.is_dir():
                import shutil
                shutil.rmtree(o)
            elif o.exists():
                o.unlink()
    return outcomes


def test_kill_at_random_moments_leaves_no_partial_output(work):
    """SIGKILL ``reconstruct`` and ``transfer`` at random moments (seeded): every output is either
    absent or complete; the next run cleans what a killed one left beside its folder; re-running
    into a finished folder needs --force and replaces it whole (never mixes two runs)."""
    from fxlab.cli.reconstruct import OUTPUT_FILES
    from fxlab.core.images import read_image

    rec = work / "rec"
    _kill_trials(["reconstruct", "target.png", "--landmarks", "target.json", "-o", rec, "--no-refine"], work,
                 [rec], lambda o: all((o / f).is_file() for f in OUTPUT_FILES), seed=1, trials=2, t_max=3.5)
    out = work / "t.png"
    _kill_trials(T + ["-o", out] + LM, work, [out], lambda o: read_image(o).shape == (256, 256, 3),
                 seed=2, trials=2, t_max=3.5)
    r = _fxlab(["reconstruct", "target.png", "--landmarks", "target.json", "-o", rec, "--no-refine"], work)
    assert r.returncode == 0, r.stderr
    assert not [p for p in work.iterdir() if p.name.startswith(".rec.")]  # stale temporary folders removed
    first = json.loads((rec / "fit.json").read_text())
    (rec / "stray.txt").write_text("not from fxlab")
    r = _fxlab(["reconstruct", "source.png", "--landmarks", "source.json", "-o", rec, "--no-refine"], work)
    assert r.returncode == 2 and "--force" in r.stderr
    r = _fxlab(["reconstruct", "source.png", "--landmarks", "source.json", "-o", rec, "--no-refine", "--force"], work)
    assert r.returncode == 0, r.stderr
    second = json.loads((rec / "fit.json").read_text())
    assert second["landmarks"] != first["landmarks"]
    assert not (rec / "stray.txt").exists()  # the old folder was replaced whole
    assert all((rec / f).is_file() for f in OUTPUT_FILES)
    assert not [p for p in work.iterdir() if p.name.startswith(".rec.")]


PHOTOS = Path(__file__).resolve().parents[2] / "shared" / "photos"


@pytest.mark.skipif(not (PHOTOS / "d3d_000031.jpg").exists(), reason=f"needs the development photos in {PHOTOS}")
def test_transfer_says_when_the_target_holds_several_faces(tmp_path):
    """Two people side by side: the largest face is used, and the output says so and names --face-index."""
    from fxlab.core.images import read_image, write_image
    a = read_image(PHOTOS / "d3d_000055.jpg")
    b = read_image(PHOTOS / "d3d_000031.jpg")[: a.shape[0]]
    h = min(a.shape[0], b.shape[0])
    write_image(tmp_path / "two.png", np.concatenate([a[:h], b[:h]], axis=1))
    r = _fxlab(["transfer", PHOTOS / "deca_exp_0.jpg", "two.png", "-o", "o.png"], tmp_path, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "target photo holds 2 faces; using face 0" in r.stdout and "--face-index" in r.stdout, r.stdout
    assert (tmp_path / "o.png").exists()
