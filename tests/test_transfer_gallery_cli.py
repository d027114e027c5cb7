"""``fxlab transfer-gallery``: every ordered pair written as source | target | output | 2x mouth."""
from pathlib import Path

import cv2
import numpy as np
import pytest

from fxlab.cli import main
from fxlab.core.images import read_image
from fxlab.viz.gallery import _fit_height

PHOTOS = Path(__file__).resolve().parents[1].parent / "shared" / "photos"
NAMES = ("deca_exp_6.jpg", "d3d_000055.jpg")


@pytest.fixture(scope="module")
def photos(tmp_path_factory):
    if not all((PHOTOS / n).is_file() for n in NAMES):
        pytest.skip("the shared photos are not here")
    d = tmp_path_factory.mktemp("gallery")
    out = []
    for n in NAMES:
        im = cv2.imread(str(PHOTOS / n))
        s = 320 / max(im.shape[:2])
        p = d / (Path(n).stem + ".png")
        cv2.imwrite(str(p), cv2.resize(im, None, fx=s, fy=s, interpolation=cv2.INTER_AREA))
        out.append(p)
    return out


def test_gallery_writes_every_ordered_pair(photos, tmp_path, capsys):
    out = tmp_path / "g"
    assert main(["transfer-gallery", *map(str, photos), "-o", str(out), "--height", "128"]) == 0
    pngs = sorted(out.glob("pair_*.png"))
    assert [p.name for p in pngs] == ["pair_d3d_000055__deca_exp_6.png", "pair_deca_exp_6__d3d_000055.png"]
    index = (out / "index.md").read_text()
    # panel widths at height 128 (gallery_row: source | target | output | mouth, 4 px gaps)
    widths = {}
    for ph in photos:
        h, w = cv2.imread(str(ph)).shape[:2]
        widths[ph.stem] = max(1, int(round(w * 128 / h)))
    for p in pngs:
        assert p.name in index
        row = read_image(p)
        assert row.shape[0] == 128 and row.shape[1] >= 4 * 64  # four panels side by side
        # the output panel differs from the target panel (the expression arrived somewhere)
        src, tgt = p.stem[len("pair_"):].split("__")
        ws, wt = widths[src], widths[tgt]
        target = row[:, ws + 4:ws + 4 + wt]
        output = row[:, ws + 8 + wt:ws + 8 + 2 * wt]
        assert target.shape == output.shape and output.shape[1] == wt
        # the slice is the target panel (the photo at 128 px high, 8-bit)
        ref = _fit_height(read_image(next(ph for ph in photos if ph.stem == tgt)), 128)
        assert np.abs(target - ref).max() <= 1.01 / 255
        assert np.abs(output - target).max() > 0


@pytest.mark.parametrize("args, message", [
    (["one.png"], "at least two photos"),
    (["missing_a.png", "missing_b.png"], "not found"),
    (["{p0}", "{p1}", "--height", "8"], "--height"),
])
def test_gallery_bad_input_is_one_line_and_writes_nothing(photos, tmp_path, capsys, args, message):
    args = [a.format(p0=photos[0], p1=photos[1]) for a in args]
    out = tmp_path / "g"
    assert main(["transfer-gallery", *args, "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1
    assert not out.exists()


def test_gallery_output_that_is_a_file_is_refused_before_work(photos, tmp_path, capsys):
    f = tmp_path / "afile"
    f.write_text("x")
    assert main(["transfer-gallery", *map(str, photos), "-o", str(f)]) == 2
    assert "is a file" in capsys.readouterr().err
