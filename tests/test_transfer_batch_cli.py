"""``fxlab transfer`` batch mode: one source onto many targets, a pairs file, --jobs, per-pair errors."""
import os
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from fxlab.cli import main
from fxlab.cli.transfer import MAX_EXIT, chunks, read_pairs
from fxlab.core.errors import InvalidInputError
from fxlab.core.images import read_image, write_image

PHOTOS = Path(__file__).resolve().parents[2] / "shared" / "photos"
NAMES = ["deca_exp_4.jpg", "d3d_000002.jpg", "d3d_000055.jpg", "deca_exp_6.jpg"]


def _square(path, size):
    im = read_image(path)
    h, w = im.shape[:2]
    m = min(h, w)
    y, x = (h - m) // 2, (w - m) // 2
    return cv2.resize(im[y:y + m, x:x + m], (size, size), interpolation=cv2.INTER_AREA)


@pytest.fixture(scope="module")
def photos(tmp_path_factory):
    if not all((PHOTOS / n).is_file() for n in NAMES):
        pytest.skip("the shared photos are not available")
    d = tmp_path_factory.mktemp("batch")
    for k, n in enumerate(NAMES):
        write_image(d / f"p{k}.png", _square(PHOTOS / n, 256))
    write_image(d / "blank.png", np.full((256, 256, 3), 0.5, np.float32))
    return d


def test_one_source_many_targets_equals_single_runs(photos, tmp_path, capsys):
    out = tmp_path / "out"
    rc = main(["transfer", str(photos / "p0.png"), str(photos / "p1.png"), str(photos / "p2.png"),
               "-o", str(out), "--quiet"])
    assert rc == 0, capsys.readouterr().err
    assert sorted(p.name for p in out.iterdir()) == ["p1_from_p0.png", "p2_from_p0.png"]
    # the same pixels as a run of the single pair (the batch reuses the source's fit)
    single = tmp_path / "single.png"
    assert main(["transfer", str(photos / "p0.png"), str(photos / "p2.png"), "-o", str(single), "--quiet"]) == 0
    np.testing.assert_array_equal(cv2.imread(str(single)), cv2.imread(str(out / "p2_from_p0.png")))
    assert np.abs(read_image(out / "p1_from_p0.png") - read_image(photos / "p1.png")).max() > 0.1


def test_pairs_file_reports_failures_and_goes_on(photos, tmp_path, capsys):
    csv = tmp_path / "pairs.csv"
    rel = os.path.relpath(photos, tmp_path)
    csv.write_text("source,target,output\n"
                   f"{rel}/p0.png,{rel}/p1.png,a.png\n"
                   f"{rel}/p1.png,{rel}/blank.png,\n"          # no face in the target
                   f"{rel}/missing.png,{rel}/p1.png,\n"        # no such photo
                   f"# a comment line\n"
                   f"{rel}/p1.png,{rel}/p0.png,\n")
    out = tmp_path / "out"
    rc = main(["transfer", "--pairs", str(csv), "-o", str(out)])
    cap = capsys.readouterr()
    assert rc == 2  # two pairs failed
    assert "pair 2" in cap.err and "blank.png" in cap.err and "pair 3" in cap.err and "missing.png" in cap.err
    assert "2 of 4 pairs written" in cap.out
    # relative CSV outputs go into OUTDIR (-o), as do the unnamed ones; the summary says where
    assert not (tmp_path / "a.png").exists()
    assert sorted(p.name for p in out.iterdir()) == ["a.png", "p0_from_p1.png"]
    assert f"2 of 4 pairs written to {out}," in cap.out


def test_jobs_give_the_same_images(photos, tmp_path):
    args = [str(photos / "p0.png"), str(photos / "p1.png"), str(photos / "p3.png")]
    assert main(["transfer"] + args + ["-o", str(tmp_path / "j1"), "--quiet"]) == 0
    assert main(["transfer"] + args + ["-o", str(tmp_path / "j2"), "--quiet", "--jobs", "2"]) == 0
    for name in ("p1_from_p0.png", "p3_from_p0.png"):
        np.testing.assert_array_equal(cv2.imread(str(tmp_path / "j1" / name)), cv2.imread(str(tmp_path / "j2" / name)))


def test_read_pairs_and_exit_cap(tmp_path):
    f = tmp_path / "p.csv"
    f.write_text("a.jpg, b.jpg\n\nc.jpg,d.jpg,o/x.png\n")
    assert read_pairs(f) == [(tmp_path / "a.jpg", tmp_path / "b.jpg", None),
                             (tmp_path / "c.jpg", tmp_path / "d.jpg", tmp_path / "o" / "x.png")]
    # relative outputs resolve under output_dir (-o DIR) when it is given
    assert read_pairs(f, output_dir=tmp_path / "out")[1][2] == tmp_path / "out" / "o" / "x.png"
    f.write_text("# pairs\na.jpg,b.jpg,x.png\nc.jpg,d.jpg,y.png\nc.jpg,b.jpg,./x.png\n")
    with pytest.raises(InvalidInputError, match="lines 2 and 4"):
        read_pairs(f)
    f.write_text("source,target\n")
    with pytest.raises(InvalidInputError, match="no pairs"):
        read_pairs(f)
    f.write_text("a.jpg,b.jpg,c.png,d\n")
    with pytest.raises(InvalidInputError, match="line 1"):
        read_pairs(f)
    assert MAX_EXIT < 126  # above are the shell's own statuses


def test_chunks_keep_order_and_shrink_towards_the_end():
    for n, workers in ((0, 2), (1, 2), (5, 2), (40, 2), (41, 3), (200, 2)):
        c = chunks(list(range(n)), workers)
        assert [j for ch in c for j in ch] == list(range(n))
        sizes = [len(ch) for ch in c]
        assert all(1 <= s <= 4 for s in sizes) and sizes == sorted(sizes, reverse=True)
        if n >= 4 * workers:  # the last chunk of every worker holds one pair
            assert sizes[-workers:] == [1] * workers
    assert [len(ch) for ch in chunks(list(range(40)), 2)][:3] == [4, 4, 4]  # pairs kept together first


@pytest.mark.slow
def test_bench_batch_pairs_per_second(photos, tmp_path):
    """Warm batch throughput at 512 x 512 (target: >= 5 pairs/s on 2 cores); prints the figures."""
    d = tmp_path / "p512"
    d.mkdir()
    for k, n in enumerate(NAMES):
        write_image(d / f"p{k}.png", _square(PHOTOS / n, 512))
    pairs = [(f"p{i}.png", f"p{j}.png") for i in range(4) for j in range(4) if i != j]
    (d / "pairs.csv").write_text("\n".join(f"{a},{b}" for a, b in pairs * 2) + "\n")
    run = [sys.executable, "-c", "import sys; from fxlab.cli import main; sys.exit(main(sys.argv[1:]))"]
    for jobs in (1, 2):
        t = time.perf_counter()
        r = subprocess.run(run + ["transfer", "--pairs", str(d / "pairs.csv"), "-o", str(tmp_path / f"o{jobs}"),
                                  "--jobs", str(jobs)], capture_output=True, text=True)
        dt = time.perf_counter() - t
        assert r.returncode == 0, r.stderr[-2000:]
        line = [x for x in r.stdout.splitlines() if "pairs/s" in x][-1]
        print(f"\n--jobs {jobs}: {len(pairs) * 2} pairs (12 distinct, 4 photos) at 512x512: {line}; "
              f"wall incl. start-up {dt:.1f} s")


def test_command_defaults_are_the_library_defaults():
    """A plain ``fxlab transfer`` passes transfer_expression's own defaults (what batch.stage_profile times)."""
    import argparse

    from fxlab.cli import transfer as transfer_cli
    from fxlab.transfer.pipeline import default_options

    parser = argparse.ArgumentParser()
    transfer_cli.add_arguments(parser)
    assert transfer_cli.options(parser.parse_args(["a.png", "b.png", "-o", "out.png"])) == default_options()
