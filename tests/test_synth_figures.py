"""data_synth.figures.readme_figure: the README's tiles of synthetic faces (command: python -m data_synth.figures)."""
import numpy as np

from data_synth.figures import main, readme_figure


def test_readme_figure_tiles(model, tmp_path):
    img = readme_figure(3, seed=0, size=64, spp=1, cols=2, model=model)
    cap = 18  # caption strip: max(18, size // 14) pixels
    assert img.shape == (2 * (64 + cap), 2 * 64, 3) and img.dtype == np.uint8
    assert (img[64 + cap:, 64:] == 255).all()  # the empty fourth tile
    assert img[:64, :64].std() > 5  # a render, not a blank
    assert (img[64:64 + cap, :64] < 128).any()  # the caption's text
    out = tmp_path / "f.png"
    assert main(["--out", str(out), "--n", "1", "--size", "64", "--spp", "1"]) == 0 and out.stat().st_size > 1000
