"""fxlab.core.images.read_image on what people have: gray, RGBA, 16-bit, palette, EXIF-rotated
JPEG; and clear ImageReadError for truncated, non-image, missing files."""
import numpy as np
import pytest
from PIL import Image

from fxlab.core.errors import ImageReadError
from fxlab.core.images import (as_rgb_float, linear_to_srgb, read_image, srgb_to_linear, to_uint8,
                               write_image)

H, W = 12, 20


def _rgb8(seed=0):
    return np.random.default_rng(seed).integers(0, 256, (H, W, 3), dtype=np.uint8)


def _check(img, shape=(H, W, 3)):
    assert img.dtype == np.float32 and img.shape == shape
    assert img.min() >= 0.0 and img.max() <= 1.0


def test_rgb_png_exact(tmp_path):
    a = _rgb8()
    Image.fromarray(a).save(tmp_path / "a.png")
    img = read_image(tmp_path / "a.png")
    _check(img)
    np.testing.assert_allclose(img, a / 255.0, atol=1e-7)


def test_grayscale(tmp_path):
    g = _rgb8()[..., 0]
    Image.fromarray(g, "L").save(tmp_path / "g.png")
    img = read_image(tmp_path / "g.png")
    _check(img)
    for c in range(3):
        np.testing.assert_allclose(img[..., c], g / 255.0, atol=1e-7)


def test_rgba_drop_and_composite(tmp_path):
    a = _rgb8()
    alpha = np.linspace(0, 255, W, dtype=np.uint8)[None].repeat(H, 0)
    Image.fromarray(np.dstack([a, alpha]), "RGBA").save(tmp_path / "a.png")
    img, al = read_image(tmp_path / "a.png", return_alpha=True)
    _check(img)
    np.testing.assert_allclose(img, a / 255.0, atol=1e-7)
    np.testing.assert_allclose(al, alpha / 255.0, atol=1e-7)
    white = read_image(tmp_path / "a.png", background=(1.0, 1.0, 1.0))
    ref = a / 255.0 * (alpha / 255.0)[..., None] + (1 - alpha / 255.0)[..., None]
    np.testing.assert_allclose(white, ref, atol=1e-6)
    # no alpha channel -> None
    Image.fromarray(a).save(tmp_path / "b.png")
    assert read_image(tmp_path / "b.png", return_alpha=True)[1] is None


def test_16bit_gray_and_rgb_keep_precision(tmp_path):
    import cv2
    g16 = np.random.default_rng(1).integers(0, 65536, (H, W), dtype=np.uint16)
    cv2.imwrite(str(tmp_path / "g16.png"), g16)
    img = read_image(tmp_path / "g16.png")
    _check(img)
    # 16-bit precision: values not on the 8-bit grid survive (error << 1/255)
    np.testing.assert_allclose(img[..., 0], g16 / 65535.0, atol=1e-6)
    rgb16 = np.random.default_rng(2).integers(0, 65536, (H, W, 3), dtype=np.uint16)
    cv2.imwrite(str(tmp_path / "c16.png"), rgb16[..., ::-1])   # OpenCV writes BGR
    img = read_image(tmp_path / "c16.png")
    _check(img)
    np.testing.assert_allclose(img, rgb16 / 65535.0, atol=1e-6)
    # write_image of uint16 gives 16-bit PNGs that read back exactly
    write_image(tmp_path / "w16.png", rgb16)
    np.testing.assert_allclose(read_image(tmp_path / "w16.png"), rgb16 / 65535.0, atol=1e-6)


def test_palette_png(tmp_path):
    a = _rgb8()
    pal = Image.fromarray(a).quantize(colors=16)
    pal.save(tmp_path / "p.png")
    ref = np.asarray(pal.convert("RGB")) / 255.0
    img = read_image(tmp_path / "p.png")
    _check(img)
    np.testing.assert_allclose(img, ref, atol=1e-7)
    # palette with a transparent entry -> RGBA -> alpha available
    pal.info["transparency"] = 0
    pal.save(tmp_path / "pt.png", transparency=0)
    img, al = read_image(tmp_path / "pt.png", return_alpha=True)
    idx = np.asarray(pal)
    assert al is not None and np.all(al[idx == 0] == 0) and np.all(al[idx != 0] == 1)


def test_exif_rotated_jpeg(tmp_path):
    # a wide image whose left half is dark and right half bright, stored with orientation 6
    # (rotate 90 deg clockwise to display): it must come back tall, with the dark half on top
    a = np.zeros((40, 64, 3), np.uint8)
    a[:, 32:] = 230
    im = Image.fromarray(a)
    exif = Image.Exif()
    exif[0x0112] = 6
    im.save(tmp_path / "r.jpg", exif=exif.tobytes(), quality=95)
    img = read_image(tmp_path / "r.jpg")
    _check(img, (64, 40, 3))
    assert img[:24].mean() < 0.1 and img[40:].mean() > 0.8


def test_errors(tmp_path):
    with pytest.raises(ImageReadError, match="not found.*missing.png"):
        read_image(tmp_path / "missing.png")
    (tmp_path / "notes.png").write_text("this is not an image\n")
    with pytest.raises(ImageReadError, match="notes.png"):
        read_image(tmp_path / "notes.png")
    with pytest.raises(ImageReadError, match="folder"):
        read_image(tmp_path)
    # truncated PNG and JPEG: an error naming the file, not a partly black image
    Image.fromarray(_rgb8()).save(tmp_path / "full.png")
    data = (tmp_path / "full.png").read_bytes()
    (tmp_path / "cut.png").write_bytes(data[: len(data) // 2])
    with pytest.raises(ImageReadError, match="cut.png"):
        read_image(tmp_path / "cut.png")
    big = np.random.default_rng(3).integers(0, 256, (200, 300, 3), dtype=np.uint8)
    Image.fromarray(big).save(tmp_path / "full.jpg", quality=90)
    data = (tmp_path / "full.jpg").read_bytes()
    (tmp_path / "cut.jpg").write_bytes(data[: len(data) // 2])
    with pytest.raises(ImageReadError, match="cut.jpg"):
        read_image(tmp_path / "cut.jpg")
    (tmp_path / "empty.jpg").write_bytes(b"")
    with pytest.raises(ImageReadError, match="empty.jpg"):
        read_image(tmp_path / "empty.jpg")


def test_srgb_round_trip_and_helpers(tmp_path):
    x = np.linspace(0, 1, 1001)
    np.testing.assert_allclose(linear_to_srgb(srgb_to_linear(x)), x, atol=1e-12)
    # the IEC 61966-2-1 reference points
    assert srgb_to_linear(0.5) == pytest.approx(0.21404, abs=1e-5)
    assert linear_to_srgb(0.0031308) == pytest.approx(0.04045, abs=1e-6)
    np.testing.assert_array_equal(to_uint8(np.array([0, 0.5, 1.0, 1.7, -1])), [0, 128, 255, 255, 0])
    assert as_rgb_float(np.zeros((4, 5), np.uint8)).shape == (4, 5, 3)
    a = _rgb8(4)
    write_image(tmp_path / "x.png", a / 255.0)
    np.testing.assert_allclose(read_image(tmp_path / "x.png"), a / 255.0, atol=1e-7)


def test_written_files_get_the_usual_permissions(tmp_path):
    """atomic_write's temporary file is 0600 (mkstemp); the final file follows the umask."""
    import os
    from fxlab.core.images import write_image
    p = tmp_path / "a.png"
    write_image(p, np.zeros((4, 4, 3)))
    mask = os.umask(0)
    os.umask(mask)
    assert os.stat(p).st_mode & 0o777 == 0o666 & ~mask


def test_image_without_a_finite_pixel_is_refused():
    from fxlab.core.errors import InvalidInputError
    from fxlab.core.images import as_rgb_float
    for bad in (np.full((4, 4, 3), np.nan, np.float32), np.full((4, 4), np.inf)):
        with pytest.raises(InvalidInputError, match="no finite pixel"):
            as_rgb_float(bad)
    ok = np.full((4, 4, 3), 0.5, np.float32)
    ok[0, 0] = np.nan  # one bad pixel is the data's problem, not a refusal
    assert np.isfinite(as_rgb_float(ok)[1:, 1:]).all()


def test_srgb_conversions_in_place_and_dtype():
    """``out=`` writes into the given array (the input itself too) with the same values; float32
    stays float32, to float32 precision of the float64 result; dark values take the linear branch."""
    x64 = np.concatenate([np.linspace(0, 1, 2001), [0.001, 0.04045, 0.0031308]])
    x = x64.astype(np.float32)
    for f in (srgb_to_linear, linear_to_srgb):
        ref = f(x64)
        y = f(x)
        assert y.dtype == np.float32 and np.abs(y - ref).max() < 3e-7
        buf = x.copy()
        assert f(buf, out=buf) is buf and np.array_equal(buf, y)
    assert srgb_to_linear(0.02) == pytest.approx(0.02 / 12.92, rel=1e-12)
    assert linear_to_srgb(0.002) == pytest.approx(0.002 * 12.92, rel=1e-12)


def test_as_rgb_float_does_not_copy_a_clean_float_image():
    """A C-contiguous float32 RGB image in [0, 1] comes back as a read-only view (a 100 MP photo
    is not copied at each check); out-of-range, non-contiguous or other images as new arrays."""
    a = np.random.default_rng(0).random((6, 7, 3), dtype=np.float32)
    v = as_rgb_float(a)
    assert np.shares_memory(v, a) and not v.flags.writeable and np.array_equal(v, a)
    with pytest.raises(ValueError):
        v[0, 0, 0] = 1.0
    for other in (a * 1.2, a[:, ::2], a.astype(np.float64)):
        w = as_rgb_float(other)
        assert not np.shares_memory(w, a) and w.flags.writeable and w.dtype == np.float32


def test_plain_pngs_are_read_by_opencv_with_pillows_pixels(tmp_path):
    """8-bit gray / RGB / RGBA PNGs without metadata take OpenCV's decoder (faster, no Pillow import);
    every other PNG takes Pillow's path; both give the same image."""
    from fxlab.core.images import _read_plain_png

    rng = np.random.default_rng(5)
    rgba = rng.integers(0, 256, (37, 53, 4), dtype=np.uint8)
    exif = Image.Exif()
    exif[0x0112] = 6  # rotated: must be applied, so not the plain path
    cases = {  # name -> (PIL image, save options, plain?)
        "gray": (Image.fromarray(rgba[..., 0], "L"), {}, True),
        "rgb": (Image.fromarray(rgba[..., :3], "RGB"), {"compress_level": 9}, True),
        "rgba": (Image.fromarray(rgba, "RGBA"), {}, True),
        "la": (Image.fromarray(rgba[..., :2], "LA"), {}, False),
        "palette": (Image.fromarray(rgba[..., :3], "RGB").quantize(16), {}, False),
        "transparent colour": (Image.fromarray(rgba[..., :3], "RGB"), {"transparency": (1, 2, 3)}, False),
        "text": (Image.fromarray(rgba[..., :3], "RGB"), {"pnginfo": _text_chunk()}, False),
        "exif": (Image.fromarray(rgba[..., :3], "RGB"), {"exif": exif.tobytes()}, False),
    }
    for name, (im, opts, plain) in cases.items():
        p = tmp_path / f"{name.replace(' ', '_')}.png"
        im.save(p, **opts)
        got = _read_plain_png(p)
        assert (got is not None) == plain, name
        if plain:
            assert np.array_equal(got, np.asarray(Image.open(p))), name
        img, alpha = read_image(p, return_alpha=True)
        ref = Image.open(p)
        if name == "exif":
            assert img.shape == (53, 37, 3)  # rotated by its orientation
            continue
        ref = np.asarray(ref.convert("RGBA")).astype(np.float32) / 255.0
        assert img.shape == (37, 53, 3) and np.array_equal(img, ref[..., :3]), name
        if name in ("rgba", "la"):
            assert np.array_equal(alpha, ref[..., 3]), name
    # cv2-written files (fxlab's own outputs) are plain; a truncated one goes to Pillow's error
    p = tmp_path / "out.png"
    write_image(p, rgba[..., :3])
    assert _read_plain_png(p) is not None and np.array_equal(to_uint8(read_image(p)), rgba[..., :3])
    p.write_bytes(p.read_bytes()[:-30])
    assert _read_plain_png(p) is None
    with pytest.raises(ImageReadError):
        read_image(p)


def _text_chunk():
    from PIL import PngImagePlugin

    info = PngImagePlugin.PngInfo()
    info.add_text("Comment", "made by a test")
    return info
