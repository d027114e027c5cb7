"""Transfer on real photos from ``../shared/photos``: a laughing source onto a neutral target.

No ground truth exists, so the measures are those of :func:`fxlab.transfer.quality.transfer_report`:
identity distance of output to target (dlib ResNet, < 0.6 = same person), expression distance of
output to source (landmarks after Procrustes, % IOD) against the target's own distance, background
PSNR (inf) and the seam score (1 = no added edge). A Markdown report with the images is written
(to ``$FXLAB_REPORT_DIR/transfer`` when set, else the test's temporary folder) and its path printed.

Measured (deca_exp_6 -> d3d_000055, default settings): identity 0.42 (source vs target: 0.96),
expression 5.4 % vs 12.4 % before (blendshape weights refitted on the output: mean |diff| to
the source's 0.126 vs 0.187 before), background inf, seam 1.06; whole run 1.9 s (landmarks 0.9 s).
Other pairs measured the same way: image02673 -> IMG_0392 identity 0.27, expression 3.6 % vs
8.8 %; d3d_000002 -> JianzhuGuo 0.32, 4.7 % vs 6.5 %; exp_4 -> d3d_015259 0.36, 5.5 % vs 6.1 %.
"""
import os
from pathlib import Path

import numpy as np
import pytest

import fxlab
from fxlab.bench.batch import shared_photos
from fxlab.core.images import read_image
from fxlab.transfer.mesh import MOUTH
from fxlab.transfer.pipeline import transfer_expression
from fxlab.transfer.quality import transfer_report, write_report

PHOTOS = Path(__file__).resolve().parents[2] / "shared" / "photos"
SOURCE, TARGET = PHOTOS / "deca_exp_6.jpg", PHOTOS / "d3d_000055.jpg"

pytestmark = pytest.mark.skipif(not (SOURCE.is_file() and TARGET.is_file()),
                                reason=f"needs the development photos in {PHOTOS}")


def test_real_photo_transfer_report(tmp_path):
    model = fxlab.load_model()
    src, tgt = read_image(SOURCE), read_image(TARGET)
    res = transfer_expression(src, tgt, model=model)
    rep = transfer_report(res, source_image=src, target_image=tgt, model=model)
    out_dir = Path(os.environ.get("FXLAB_REPORT_DIR", tmp_path)) / "transfer"
    from fxlab.cli.transfer import transfer_figure
    path = write_report(out_dir, {**rep, "source": SOURCE.name, "target": TARGET.name,
                                  **{f"time_{k}_ms": round(v, 1) for k, v in res.timings_ms.items()}},
                        {"source": src, "target": tgt, "output": res.image,
                         "fits": transfer_figure(model, src, tgt, res, height=256)})
    print(f"\nreport: {path}")
    print({k: v for k, v in rep.items() if not isinstance(v, np.ndarray)})
    print(res.timing_table())
    assert path.is_file() and (out_dir / "output.png").is_file()
    # only the face changed, at full resolution, without a seam
    assert res.image.shape == tgt.shape
    assert rep["background_psnr_db"] == float("inf")
    assert np.array_equal(res.image[~res.blend_mask], tgt[~res.blend_mask])
    assert rep["seam_score"] < 1.3
    # still the target person, now with (much more of) the source's expression
    assert "identity_distance_output_target" in rep, rep.get("output_landmarks_error")
    assert rep["identity_distance_output_target"] < 0.6 < rep["identity_distance_source_target"]
    assert rep["expression_distance_output_source"] < 0.7 * rep["expression_distance_target_source"]
    assert rep["blendshape_distance_output_source"] < rep["blendshape_distance_target_source"]


#: Isolated speckle pixels outside the new mouth interior (fxlab.metrics.speckle_count, threshold
#: 0.1) of the transfer before the image-formation redesign, measured on these pairs with the same
#: landmarks and fits (transfer/render.py at commit 8248057, default settings). The last pair closes
#: a wide open mouth (the old code's count there was not recorded: None).
OLD_SPECKLE = {("deca_exp_6.jpg", "d3d_000055.jpg"): 33, ("deca_exp_8.jpg", "d3d_000031.jpg"): 37,
               ("deca_exp_0.jpg", "deca_AFLW2000_image00302.jpg"): 17, ("d3d_000055.jpg", "deca_exp_6.jpg"): None}


#: Speckle of the current image formation on these pairs (at the same place, at the warp's source
#: points: ``speckle_count(..., source_xy=...)``), measured with the landmarks transfer_expression
#: detects (the counts' history and causes: docs/method.md). Not zero: the issue's target is not met.
NEW_SPECKLE = {("deca_exp_6.jpg", "d3d_000055.jpg"): (14, 3), ("deca_exp_8.jpg", "d3d_000031.jpg"): (6, 3),
               ("deca_exp_0.jpg", "deca_AFLW2000_image00302.jpg"): (0, 0),
               ("d3d_000055.jpg", "deca_exp_6.jpg"): (14, 1)}

#: How much a pair's speckle count moves with the landmark detector's build (the count itself is
#: deterministic for one build): the same four pairs from an earlier landmark run's fits gave
#: 8/2, 5/2, 0/0, 13/0 against 7/1, 3/1, 0/0, 11/1, changes of at most 2 per pair and on average
#: 1.25 (same place) and 0.75 (at the source points) per pair.
SPECKLE_BUILD_MAX = 2
SPECKLE_BUILD_MEAN = (1.25, 0.75)


@pytest.mark.parametrize("pair", sorted(OLD_SPECKLE))
def test_real_pairs_have_no_new_speckle_and_no_seam(pair):
    """Speckle outside the mouth interior at most half the old code's; the blend adds no seam.

    Measured (landmarks detected by transfer_expression): speckle 14, 6, 0, 14 (same place) and
    3, 3, 0, 1 at the warp's source points (the photo's own dots carried by the warp excused); old
    code, same place, dlib landmarks: 33, 37, 17. Seam score at the changed region's boundary
    0.981, 0.995, 0.959, 0.976 (hard paste 0.982, 0.995, 0.955, 0.976): the change ends where the
    continued displacement is below 1/64 px, so no edge is cut into the photo. Bounds: the issue's
    seam target 1.02; speckle the measured count plus the largest change a landmark build made to
    one pair (SPECKLE_BUILD_MAX).
    """
    import cv2
    from fxlab.metrics import seam_score, speckle_count
    src_p, tgt_p = PHOTOS / pair[0], PHOTOS / pair[1]
    if not (src_p.is_file() and tgt_p.is_file()):
        pytest.skip(f"needs {pair}")
    model = fxlab.load_model()
    src, tgt = read_image(src_p), read_image(tgt_p)
    res = transfer_expression(src, tgt, model=model)
    rend = res.render
    mouth = cv2.dilate((rend.kind == 1).astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
    sp = speckle_count(res.image, tgt, ~mouth, source_xy=rend.source_xy)
    sp_same = speckle_count(res.image, tgt, ~mouth)
    seam = seam_score(res.image, tgt, rend.mask)
    hard = seam_score(rend.image, tgt, rend.mask)
    print(f"\n{pair}: speckle {sp} at the source points, {sp_same} at the same place (old {OLD_SPECKLE[pair]}), "
          f"seam {seam:.3f} (hard paste {hard:.3f})")
    assert np.array_equal(res.image[~res.blend_mask], tgt[~res.blend_mask])
    if OLD_SPECKLE[pair] is not None:
        assert sp_same <= OLD_SPECKLE[pair] // 2
    assert sp_same <= NEW_SPECKLE[pair][0] + SPECKLE_BUILD_MAX and sp <= NEW_SPECKLE[pair][1] + SPECKLE_BUILD_MAX
    assert seam <= hard + 0.005 and seam <= 1.02


#: The 14 ordered pairs of the speckle total: every ordered pair of four development photos and one
#: more pair both ways.
FOUR = ("deca_exp_6.jpg", "d3d_000055.jpg", "deca_exp_8.jpg", "d3d_000031.jpg")
SPECKLE_PAIRS = [(a, b) for a in FOUR for b in FOUR if a != b] + \
    [("deca_exp_0.jpg", "deca_AFLW2000_image00302.jpg"), ("deca_AFLW2000_image00302.jpg", "deca_exp_0.jpg")]

#: Speckle outside the mouth interior summed over SPECKLE_PAIRS (same place, at the warp's source
#: points), measured with the landmarks prepare_photo detects and the Jacobian-matched elliptical
#: prefilter (docs/method.md: what the pixels are). Not zero: the issue's target is not met.
SPECKLE_TOTAL = (192, 74)


def test_speckle_total_on_fourteen_pairs():
    """The speckle total over SPECKLE_PAIRS at most the measured level plus what a landmark build
    moves it by: the measured mean change per pair (SPECKLE_BUILD_MEAN) times the 14 pairs, 18 /
    11 (the count is deterministic for one build, not a Poisson draw), so a change that adds dots
    anywhere on these pairs fails."""
    import cv2
    from fxlab.metrics import speckle_count
    from fxlab.transfer.pipeline import load_photo, prepare_photo, transfer_photos
    names = sorted({n for pr in SPECKLE_PAIRS for n in pr})
    if not all((PHOTOS / n).is_file() for n in names):
        pytest.skip("needs the development photos")
    model = fxlab.load_model()
    fits = {n: prepare_photo(model, *load_photo(read_image(PHOTOS / n))) for n in names}
    tot = np.zeros(2, int)
    for a, b in SPECKLE_PAIRS:
        res = transfer_photos(model, fits[a], fits[b])
        mouth = cv2.dilate((res.render.kind == MOUTH).astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
        tgt = fits[b].image
        tot += [speckle_count(res.image, tgt, ~mouth), speckle_count(res.image, tgt, ~mouth, source_xy=res.render.source_xy)]
    print(f"\nspeckle over {len(SPECKLE_PAIRS)} pairs: {tot[0]} same place / {tot[1]} at the source points "
          f"(measured {SPECKLE_TOTAL})")
    for got, ref, per_pair in zip(tot, SPECKLE_TOTAL, SPECKLE_BUILD_MEAN):
        assert got <= ref + np.ceil(per_pair * len(SPECKLE_PAIRS))


def test_transfer_gallery_writes_one_figure_per_pair(tmp_path):
    from fxlab.viz.gallery import transfer_gallery
    a, b = PHOTOS / "deca_exp_8.jpg", PHOTOS / "d3d_000031.jpg"
    if not (a.is_file() and b.is_file()):
        pytest.skip("needs the development photos")
    paths = transfer_gallery([a, b], tmp_path / "g", pairs=[(0, 1)], model=fxlab.load_model(), height=128)
    assert [p.name for p in paths] == ["pair_deca_exp_8__d3d_000031.png", "index.md"]
    row = read_image(paths[0])
    assert row.shape[0] == 128 and row.shape[1] > 4 * 100
    assert "pair_deca_exp_8__d3d_000031.png" in paths[1].read_text()


def test_closing_a_wide_open_mouth_shows_lips_not_its_old_interior():
    """Closing lips close: a laughing target (mouth wide open) given a closed-mouth expression shows
    lip colour between the new lips, no dark dots of the old cavity or line of old teeth.

    Counted: output pixels inside the new outer-lip contour (the new mesh's landmarks 48-59) darker
    than half the target's median lip luminance. Measured 0 (of about 1000; 1 before the warp's
    discontinuities were anti-aliased); before the mouth's
    sub-pixel slivers were resolved (:func:`fxlab.transfer.warp.resolve_slivers`), 17 -- a dotted
    dark line between the lips. Bound 3: a couple of pixels of the lips' own dark corners.
    """
    import cv2
    src_p, tgt_p = PHOTOS / "d3d_000055.jpg", PHOTOS / "deca_exp_6.jpg"
    if not (src_p.is_file() and tgt_p.is_file()):
        pytest.skip("needs the development photos")
    model = fxlab.load_model()
    src, tgt = read_image(src_p), read_image(tgt_p)
    res = transfer_expression(src, tgt, model=model)
    H, W = tgt.shape[:2]

    def poly(p):
        m = np.zeros((H, W), np.uint8)
        cv2.fillPoly(m, [np.round(p).astype(np.int32)], 1)
        return m > 0

    L = res.landmarks_target
    luma = np.array([0.2126, 0.7152, 0.0722])
    lip_luma = float(np.median(tgt[poly(L[48:60]) & ~poly(L[60:68])] @ luma))
    Ln = res.fit_target.camera.project_camera(res.render.vertices_new[model.landmark_ids])
    new_lips = poly(Ln[48:60])
    dark = int(np.count_nonzero(new_lips & (res.image @ luma < 0.5 * lip_luma)))
    print(f"\ndark pixels between the new lips: {dark} of {int(new_lips.sum())}")
    assert res.render.opening_mm < 2.0  # the source's closed mouth was transferred
    assert dark <= 3


def test_a_warp_discontinuity_leaves_no_lone_slice_of_a_thin_line():
    """A one-pixel slice of a dark line cut off by an occlusion boundary (the source points of the
    columns jump by 20 px) is an isolated outlier in a point-sampled output; anti-aliased
    (:func:`fxlab.transfer.warp.antialias_discontinuities`) it keeps a quarter of its contrast
    (the tent's centre weight), below the speckle threshold, while the pixels away from the
    boundary keep their samples exactly."""
    from fxlab.metrics import outlier_pixels
    from fxlab.transfer.warp import antialias_discontinuities, discontinuities
    H, W = 12, 12
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float32)
    q = np.stack([xx + np.where(xx >= 6, 20.0, 0.0), yy], -1)  # a jump between columns 5 and 6
    d = discontinuities(q)
    assert np.array_equal(np.flatnonzero(d.any(0)), [5, 6]) and d[:, 5:7].all()
    out = np.full((H, W, 3), 0.6, np.float32)
    out[6, 5] = 0.2  # the line's lone slice beside the boundary (contrast 0.4)
    assert outlier_pixels(out)[6, 5]
    ref = out.copy()
    antialias_discontinuities(out, d)
    assert not outlier_pixels(out).any()
    assert abs(float(out[6, 5, 0]) - (0.6 - 0.4 * 0.25)) < 1e-6  # the centre weight 1/2 x 1/2
    assert np.array_equal(out[:, :5], ref[:, :5]) and np.array_equal(out[:, 7:], ref[:, 7:])


#: Pale pixels between the closed lips (:func:`fxlab.transfer.quality.pale_seam_count`) when a
#: closed-mouth source closes the screaming target's wide open mouth, measured (same fits as
#: the tests above). Not zero: the faint pale line of the lips' rim is still there (docs/method.md).
PALE = {("deca_exp_8.jpg", "deca_exp_6.jpg"): 16, ("lenna.png", "deca_exp_6.jpg"): 21}


@pytest.mark.parametrize("pair", sorted(PALE))
def test_closed_lips_over_an_open_mouth_pale_line_no_worse(pair):
    """Where the moved lips cover the target's open mouth, count the pale pixels on the meeting
    line (band pixels beyond the output lips' own colour spread, chi-square 99 %, and brighter).
    A pure lip band of N pixels gives 0.01 N of them on average; measured 16 and 21 of ~300
    (a faint line remains). Bound: the measured count plus three Poisson deviations of it (a
    regression guard, not the issue's target of about 0.01 N)."""
    import cv2
    from fxlab.transfer.quality import pale_seam_count
    by_name = {p.name: p for p in shared_photos(PHOTOS)} if PHOTOS.is_dir() else {}
    if not all(n in by_name for n in pair):
        pytest.skip(f"needs {pair}")
    paths = [by_name[n] for n in pair]
    model = fxlab.load_model()
    src, tgt = read_image(paths[0]), read_image(paths[1])
    res = transfer_expression(src, tgt, model=model)
    Ln = res.fit_target.camera.project_camera(res.render.vertices_new[model.landmark_ids])
    interior = cv2.dilate((res.render.kind == MOUTH).astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
    n, band = pale_seam_count(res.image, res.landmarks_target, Ln, exclude=interior)
    assert not np.isnan(n), "the output's lips too few to fit their colour"
    print(f"\n{pair}: pale {n} of {band} band pixels (measured {PALE[pair]}; pure lip ~{0.01 * band:.1f})")
    assert res.render.opening_mm < 2.0  # the closed mouth was transferred
    assert n <= PALE[pair] + 3 * np.sqrt(PALE[pair])
