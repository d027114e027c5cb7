"""The dlib backend on real photos: accuracy against human annotations, image variants, scale.

Uses ``../shared/photos`` (beside the repository); skipped when it is absent.
"""
import functools
from pathlib import Path

import numpy as np
import pytest

from fxlab.core import ImageReadError, InvalidInputError, LandmarkFileError, NoFaceError
from fxlab.core.images import read_image, to_uint8
from fxlab.landmarks import (MIRROR, LandmarkModelError, detect_faces, match_face, nme, read_pts)
from fxlab.landmarks import detect_landmarks as _detect_landmarks

#: this file checks the dlib backend (the default, "auto", picks MediaPipe where its files exist)
detect_landmarks = functools.partial(_detect_landmarks, backend="dlib")

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
ANNOTATED = SHARED / "photos" / "annotated"
FACES = ["lenna.png", "einstein.jpg", "breakingbad.jpg", "takeo.ppm"]
#: photos with a second, unannotated face
GROUPS_OF_TWO = {"breakingbad.jpg"}
#: the issue's target: NME (outer-eye-corner normalised) below 5 % on every face found
NME_TARGET = 0.05

needs_photos = pytest.mark.skipif(not ANNOTATED.is_dir(), reason=f"development photos not found at {ANNOTATED}")
pytestmark = needs_photos


def _box_iou(a, b):
    ix = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    iy = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = ix * iy
    return inter / ((a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter)


@pytest.fixture(scope="module")
def annotated():
    """name -> (LandmarkResult of the matching face or None, truth (68, 2), n_faces)."""
    out = {}
    for name in FACES:
        path = ANNOTATED / name
        truth = read_pts(path.with_suffix(".pts"))
        res = detect_landmarks(path)
        k = match_face(res.faces, truth)
        if k is not None and k != res.face_index:
            res = detect_landmarks(path, face_index=k)
        out[name] = (res if k is not None else None, truth, res.n_faces)
    return out


@pytest.mark.parametrize("name", [
    "lenna.png", "breakingbad.jpg", "takeo.ppm", "einstein.jpg"])
def test_nme_below_target_on_each_face_found(annotated, name):
    res, truth, _ = annotated[name]
    if res is None:
        pytest.skip(f"the detector does not find the annotated face in {name}")
    e = nme(res.points, truth)
    print(f"{name}: NME {100 * e:.2f} %")
    assert e < NME_TARGET


def test_nme_all_faces_bounded(annotated):
    errs = {n: nme(r.points, t) for n, (r, t, _) in annotated.items() if r is not None}
    print({n: round(100 * e, 2) for n, e in errs.items()})
    assert len(errs) >= 3, f"the annotated face was found in only {sorted(errs)}"
    assert max(errs.values()) < NME_TARGET


def test_merged_levels_find_the_harder_face():
    """Searching both pyramid levels finds Einstein's tilted, low-contrast face too (the default
    single level misses it); dlib's 68 points are less accurate there (about 6.7 % NME)."""
    path = ANNOTATED / "einstein.jpg"
    truth = read_pts(path.with_suffix(".pts"))
    res = detect_landmarks(path, merge_levels=True)
    assert res.n_faces >= 2
    k = match_face(res.faces, truth)
    assert k is not None
    e = nme(detect_landmarks(path, merge_levels=True, face_index=k).points, truth)
    print(f"einstein.jpg (merged levels): NME {100 * e:.2f} %")
    assert e < 0.08


@pytest.mark.parametrize("name", sorted(GROUPS_OF_TWO))
def test_several_faces_found_and_the_annotated_one_chosen(annotated, name):
    res, truth, n = annotated[name]
    assert n >= 2
    assert res is not None and res.n_faces == n and len(res.faces) == n
    areas = (res.faces[:, 2] - res.faces[:, 0]) * (res.faces[:, 3] - res.faces[:, 1])
    assert np.all(np.diff(areas) <= 0)  # numbered by decreasing size
    # the chosen face's landmarks lie in its box
    b = res.box
    c = res.points.mean(0)
    assert b[0] < c[0] < b[2] and b[1] < c[1] < b[3]


def test_result_fields(annotated):
    res, _, _ = annotated["lenna.png"]
    assert res.points.shape == (68, 2) and res.points.dtype == np.float64
    assert res.image_size == (512, 512) and res.backend == "dlib" and res.face_index == 0
    assert res.confidence > 0 and res.weights.shape == (68,) and res.weights[0] == 0.5
    assert np.all(res.points > 0) and np.all(res.points < 512)


def test_face_index_out_of_range_names_the_image():
    with pytest.raises(NoFaceError, match=r"face 7 .* found in .*lenna\.png"):
        detect_landmarks(ANNOTATED / "lenna.png", face_index=7)
    with pytest.raises(InvalidInputError):
        detect_landmarks(ANNOTATED / "lenna.png", face_index=-1)


# -- image variants: the same face read from differently stored files --------------------------

@pytest.fixture(scope="module")
def portrait():
    """A non-square crop of lenna (W=440, H=512: a W/H mix-up shows) and its landmarks."""
    img = to_uint8(read_image(ANNOTATED / "lenna.png"))[:, 40:480]
    return np.ascontiguousarray(img), detect_landmarks(img)


def _write_variant(kind, img, folder):
    from PIL import Image
    im = Image.fromarray(img)
    if kind == "gray":
        p = folder / "gray.png"
        im.convert("L").save(p)
    elif kind == "rgba":
        a = np.full(img.shape[:2], 255, np.uint8)
        a[:40, :40] = 0  # a transparent corner, far from the face
        p = folder / "rgba.png"
        Image.fromarray(np.dstack([img, a]), "RGBA").save(p)
    elif kind == "16bit":
        import cv2
        p = folder / "deep.png"
        cv2.imwrite(str(p), (img.astype(np.uint16) * 257)[..., ::-1])
    elif kind == "palette":
        p = folder / "palette.png"
        im.quantize(256, dither=Image.Dither.NONE).save(p)
    elif kind == "exif":
        # stored rotated 90 degrees counter-clockwise, Orientation 6 asks viewers to turn it back
        p = folder / "rotated.jpg"
        exif = Image.Exif()
        exif[0x0112] = 6
        im.transpose(Image.Transpose.ROTATE_90).save(p, quality=95, exif=exif)
    elif kind == "jpeg":
        p = folder / "plain.jpg"
        im.save(p, quality=95)
    return p


@pytest.mark.parametrize("kind, tol", [("gray", 0.02), ("rgba", 1e-9), ("16bit", 1e-9), ("palette", 0.02),
                                       ("exif", 0.02), ("jpeg", 0.02)])
def test_image_variants_give_the_same_landmarks(portrait, tmp_path, kind, tol):
    img, ref = portrait
    path = _write_variant(kind, img, tmp_path)
    if kind == "16bit":
        assert read_image(path).dtype == np.float32  # read at 16 bits
    res = detect_landmarks(path)
    assert res.image_size == (440, 512)
    e = nme(res.points, ref.points)
    print(f"{kind}: NME vs original {100 * e:.3f} %")
    assert e <= tol


def test_exif_rotation_is_applied_not_ignored(portrait, tmp_path):
    """Without the Orientation tag the face lies on its side: no landmarks in the upright place."""
    from PIL import Image
    img, ref = portrait
    p = tmp_path / "no_tag.jpg"
    Image.fromarray(img).transpose(Image.Transpose.ROTATE_90).save(p, quality=95)
    try:
        res = detect_landmarks(p)
    except NoFaceError:
        return
    assert res.image_size == (512, 440)


def test_non_contiguous_and_float_arrays(portrait):
    img, ref = portrait
    W = img.shape[1]
    flipped = img[:, ::-1]  # a negative-stride view: dlib needs contiguous memory
    assert not flipped.flags["C_CONTIGUOUS"]
    res = detect_landmarks(flipped.astype(np.float32) / 255.0)
    back = res.points[MIRROR].copy()
    back[:, 0] = W - 1 - back[:, 0]
    assert nme(back, ref.points) < 0.03  # the predictor is nearly, not exactly, mirror symmetric


def test_large_image_detected_downscaled_and_mapped_back(portrait):
    import cv2
    img, ref = portrait
    s = 4
    big = cv2.resize(img, (img.shape[1] * s, img.shape[0] * s), interpolation=cv2.INTER_CUBIC)
    res = detect_landmarks(big, max_side=1600)
    assert res.image_size == (img.shape[1] * s, img.shape[0] * s)
    expected = (ref.points + 0.5) * s - 0.5
    e = nme(res.points, expected)
    print(f"4x upscaled: NME vs original mapped {100 * e:.3f} %")
    assert e < 0.02
    # The face box is in full-image pixels (box edges scale by s exactly); the detector's boxes come
    # in pyramid steps of 6/5 in size, so the two boxes agree to about that, not exactly.
    assert _box_iou(res.box, ref.box * s) > 0.7
    boxes, _ = detect_faces(big, max_side=400)  # a much smaller detection copy
    assert len(boxes) >= 1 and _box_iou(boxes[0], ref.box * s) > 0.7


@pytest.mark.parametrize("kind", ["noise", "blank"])
def test_no_face_raises_naming_the_file(tmp_path, kind):
    from PIL import Image
    rng = np.random.default_rng(7)
    a = rng.integers(0, 256, (180, 240, 3), dtype=np.uint8) if kind == "noise" else np.full((180, 240, 3), 128, np.uint8)
    p = tmp_path / f"{kind}_photo.png"
    Image.fromarray(a).save(p)
    with pytest.raises(NoFaceError, match=f"{kind}_photo.png"):
        detect_landmarks(p)
    boxes, scores = detect_faces(a)
    assert boxes.shape == (0, 4) and scores.shape == (0,)


def test_bad_inputs(tmp_path):
    with pytest.raises(ImageReadError, match="not found"):
        detect_landmarks(tmp_path / "missing.jpg")
    (tmp_path / "fake.jpg").write_text("not an image")
    with pytest.raises(ImageReadError):
        detect_landmarks(tmp_path / "fake.jpg")
    with pytest.raises(InvalidInputError, match="backend"):
        detect_landmarks(ANNOTATED / "lenna.png", backend="magic")
    with pytest.raises(InvalidInputError, match="model_path"):
        detect_landmarks(ANNOTATED / "lenna.png", backend="onnx")
    with pytest.raises(InvalidInputError):
        detect_landmarks(np.zeros((10, 10, 7)))
    with pytest.raises(InvalidInputError, match="upsample"):
        detect_faces(np.zeros((50, 50, 3), np.uint8), upsample=9)
    bad = tmp_path / "bad.dat"
    bad.write_bytes(b"\x00" * 64)
    with pytest.raises(LandmarkModelError, match="bad.dat"):
        detect_landmarks(ANNOTATED / "lenna.png", model_path=bad)
    with pytest.raises(LandmarkModelError, match="not found"):
        detect_landmarks(ANNOTATED / "lenna.png", model_path=tmp_path / "none.dat")


def test_given_box_skips_the_detector(portrait):
    img, ref = portrait
    res = detect_landmarks(img, box=ref.box)
    assert res.n_faces == 1 and res.confidence == 1.0
    assert np.array_equal(res.points, ref.points)
    with pytest.raises(InvalidInputError):
        detect_landmarks(img, box=[10, 10, 5, 50])


def test_file_backend(tmp_path):
    import shutil
    img = tmp_path / "takeo.ppm"
    shutil.copy(ANNOTATED / "takeo.ppm", img)
    with pytest.raises(LandmarkFileError, match="no landmark file"):
        detect_landmarks(img, backend="file")
    shutil.copy(ANNOTATED / "takeo.pts", tmp_path / "takeo.pts")
    res = detect_landmarks(img, backend="file")
    truth = read_pts(ANNOTATED / "takeo.pts")
    assert np.array_equal(res.points, truth) and res.backend == "file" and res.image_size == (150, 225)
    # a JSON made for another image size is refused
    res.image_size = (300, 450)
    res.save(tmp_path / "other.json")
    with pytest.raises(LandmarkFileError, match="300x450"):
        detect_landmarks(img, backend="file", landmarks_file=tmp_path / "other.json")
