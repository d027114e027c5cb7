"""Reading and writing photos.

fxlab works on images as ``float32`` arrays of shape ``(H, W, 3)``, RGB, sRGB-encoded values in
``[0, 1]``; pixel ``(row, col)`` has its centre at image coordinates ``x = col, y = row``
(OpenCV's convention, used by :mod:`fxlab.camera`).

:func:`read_image` accepts what people actually have: 8- and 16-bit, grayscale, RGBA (alpha
dropped, or composited over a background), palette PNGs and EXIF-rotated JPEGs.
"""
from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from .errors import ImageReadError, InvalidInputError
from .io import atomic_write

#: Images larger than this many pixels are refused (a decompression-bomb guard; 400 megapixels).
MAX_PIXELS = 400_000_000


def _srgb_float(arr, *, by_values=False):
    """Pixel values -> float32 in [0, 1].

    uint8 is divided by 255 and uint16 by 65535. With ``by_values`` (in-memory arrays, whose
    dtype says nothing about the bit depth), every integer type wider than 8 bits is read by its
    values: 0..255 as 8-bit, else 0..65535 as 16-bit; negative or larger values are refused.
    """
    if arr.dtype == np.uint8:
        return arr.astype(np.float32) / 255.0
    if arr.dtype == bool:
        return arr.astype(np.float32)
    if np.issubdtype(arr.dtype, np.integer):
        if arr.dtype == np.uint16 and not by_values:
            return arr.astype(np.float32) / 65535.0
        lo, hi = (int(arr.min()), int(arr.max())) if arr.size else (0, 0)
        if lo < 0 or hi > 65535:
            raise InvalidInputError(f"integer image ({arr.dtype}) holds values in [{lo}, {hi}]; fxlab reads "
                                    "integer pixels as 8-bit (0..255) or 16-bit (0..65535) data")
        return arr.astype(np.float32) / (255.0 if hi <= 255 else 65535.0)
    if np.issubdtype(arr.dtype, np.floating):
        if arr.size:
            lo, hi = float(arr.min()), float(arr.max())  # NaN propagates: a clean image needs no repair
            if 0.0 <= lo and hi <= 1.0:
                return arr.astype(np.float32)
        a = arr.astype(np.float32)  # a copy, changed in place below (fewer full-image passes)
        np.nan_to_num(a, copy=False)  # NaN -> 0, +-inf -> +-max (clipped below)
        # Float images are taken as [0, 1] and clipped (a resampling overshoot such as 1.02 stays
        # an overshoot); only data clearly on a 0..255 scale (maximum above 1.5) is divided by 255.
        if a.size and a.max() > 1.5:
            a /= 255.0
        return np.clip(a, 0, 1, out=a)
    raise ImageReadError(f"unsupported pixel type {arr.dtype}")


def _to_rgb(a, alpha, background):
    """(H, W[, C]) float -> (H, W, 3); alpha composited over ``background`` (None: dropped)."""
    if a.ndim == 2:
        a = a[..., None]
    c = a.shape[2]
    if c in (2, 4):
        colour, al = a[..., :c - 1], a[..., c - 1:]
        if background is not None:
            colour = colour * al + np.asarray(background, np.float32).reshape(1, 1, -1)[..., :colour.shape[2]] * (1 - al)
        alpha.append(al[..., 0])
        a = colour
    if a.shape[2] == 1:
        a = np.repeat(a, 3, axis=2)
    return np.ascontiguousarray(a[..., :3], dtype=np.float32)


def _png_bit_depth(path):
    """Bits per sample from a PNG file's IHDR chunk (None when the file is not a PNG)."""
    with open(path, "rb") as f:
        head = f.read(25)
    if len(head) < 25 or head[:8] != b"\x89PNG\r\n\x1a\n" or head[12:16] != b"IHDR":
        return None
    return head[24]


#: PNG chunks that change nothing in the decoded pixels (no palette, transparency, text, EXIF or XMP)
_PLAIN_PNG_CHUNKS = frozenset((b"IHDR", b"IDAT", b"IEND", b"pHYs", b"tIME", b"sRGB"))


def _read_plain_png(path):
    """The pixels of an 8-bit gray, RGB or RGBA PNG that holds nothing else, decoded by OpenCV.

    OpenCV decodes such a file to the same bytes as Pillow in a third of the time, and without
    Pillow's imports (a cold command that reads one PNG saves about 20 ms). Any other PNG --
    16-bit, palette, gray with alpha, a transparent colour, text, EXIF or XMP (which may carry an
    orientation) -- returns None and takes Pillow's path in :func:`read_image`.

    Returns
    -------
    (H, W) or (H, W, 3 or 4) uint8 array, RGB(A) order, or None.
    """
    import struct

    try:
        data = Path(path).read_bytes()
    except OSError:
        return None
    if len(data) < 33 or data[:8] != b"\x89PNG\r\n\x1a\n" or data[12:16] != b"IHDR":
        return None
    w, h, depth, colour = struct.unpack(">IIBB", data[16:26])
    if depth != 8 or colour not in (0, 2, 6) or w * h > MAX_PIXELS or w < 2 or h < 2:
        return None
    pos, n = 8, len(data)
    while pos + 8 <= n:
        length, kind = struct.unpack(">I4s", data[pos:pos + 8])
        if kind not in _PLAIN_PNG_CHUNKS:
            return None
        pos += 12 + length
        if kind == b"IEND":
            break
    else:
        return None  # no IEND: truncated, Pillow's path gives the error
    import cv2

    arr = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    expect = {0: 2, 2: 3, 6: 3}[colour]
    if arr is None or arr.dtype != np.uint8 or arr.shape[:2] != (h, w) or arr.ndim != expect \
            or (arr.ndim == 3 and arr.shape[2] != (3 if colour == 2 else 4)):
        return None
    if arr.ndim == 3:
        arr = arr[..., [2, 1, 0, 3][:arr.shape[2]]]
    return arr


def read_image(path, *, background=None, return_alpha=False):
    """Read a photo as RGB float32 in [0, 1] (sRGB-encoded).

    Parameters
    ----------
    path : str or Path
        Any format Pillow or OpenCV reads (PNG, JPEG, PPM, TIFF, BMP, WebP ...).
    background : None or sequence of 3 floats
        For images with an alpha channel: ``None`` (default) drops alpha; otherwise the colour
        (RGB in [0, 1]) the image is composited over.
    return_alpha : bool
        Also return the alpha channel (``None`` when the file has none).

    Returns
    -------
    image : ndarray, shape (H, W, 3), float32
        Grayscale is repeated into three channels; 16-bit data keeps its precision; EXIF
        orientation is applied.
    alpha : ndarray (H, W) float32 or None
        Only with ``return_alpha=True``.

    Raises
    ------
    ImageReadError
        The file is missing, not an image, truncated, empty or larger than :data:`MAX_PIXELS`.
    """
    path = Path(path)
    if not path.exists():
        raise ImageReadError(f"image file not found: {path}")
    if path.is_dir():
        raise ImageReadError(f"{path} is a folder, not an image file")
    arr = _read_plain_png(path) if path.suffix.lower() == ".png" else None
    if arr is not None:
        alpha = []
        rgb = _to_rgb(_srgb_float(arr), alpha, background)
        return (rgb, (alpha[0] if alpha else None)) if return_alpha else rgb
    from PIL import Image, ImageOps, UnidentifiedImageError

    Image.MAX_IMAGE_PIXELS = MAX_PIXELS
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error", Image.DecompressionBombWarning)
            with Image.open(path) as im:
                w, h = im.size
                if w * h > MAX_PIXELS:
                    raise ImageReadError(f"{path} has {w}x{h} pixels, more than fxlab reads "
                                         f"({MAX_PIXELS / 1e6:.0f} MP); downscale it first")
                im = ImageOps.exif_transpose(im)
                mode = im.mode
                if mode == "P":
                    im = im.convert("RGBA" if "transparency" in im.info else "RGB")
                elif mode in ("CMYK", "YCbCr", "LAB", "HSV"):
                    im = im.convert("RGB")
                elif mode == "1":
                    im = im.convert("L")
                elif mode == "PA":
                    im = im.convert("RGBA")
                if im.mode in ("I;16", "I;16B", "I;16L", "I;16N"):
                    arr = np.asarray(im).astype(np.uint16)
                elif im.mode == "I":
                    a = np.asarray(im)
                    arr = a.astype(np.uint16) if a.max() > 255 else a.astype(np.uint8)
                else:
                    arr = np.asarray(im)
    except ImageReadError:
        raise
    except (UnidentifiedImageError, Image.DecompressionBombError, Image.DecompressionBombWarning) as e:
        raise ImageReadError(f"cannot read {path} as an image ({e}); is it a PNG/JPEG file?") from None
    except (OSError, SyntaxError, ValueError) as e:
        raise ImageReadError(f"cannot read image {path}: {e} (truncated or corrupt file?)") from None
    # Pillow reduces 16-bit RGB(A) PNG/TIFF to 8 bits: take those from OpenCV at full depth (a PNG
    # says its depth in its header: 8-bit ones are not decoded twice).
    suffix = path.suffix.lower()
    if ((suffix == ".png" and _png_bit_depth(path) == 16) or suffix in (".tif", ".tiff")) \
            and arr.dtype == np.uint8 and arr.ndim == 3:
        import cv2
        raw = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if raw is not None and raw.dtype == np.uint16 and raw.ndim == 3 and raw.shape[:2] == arr.shape[:2]:
            arr = raw[..., [2, 1, 0, 3][:raw.shape[2]]] if raw.shape[2] == 4 else raw[..., ::-1]
    if arr.size == 0 or arr.shape[0] < 2 or arr.shape[1] < 2:
        raise ImageReadError(f"image {path} is empty ({arr.shape})")
    alpha = []
    rgb = _to_rgb(_srgb_float(arr), alpha, background)
    if return_alpha:
        return rgb, (alpha[0] if alpha else None)
    return rgb


def as_rgb_float(image, *, what="image"):
    """Normalise an in-memory image (any of the layouts :func:`read_image` accepts) to (H, W, 3) float32 [0, 1].

    Parameters
    ----------
    image : array (H, W), (H, W, 1), (H, W, 3) or (H, W, 4) (alpha dropped)
        Floats in [0, 1] (a maximum above 1.5 is read as 0..255), uint8, bool, or any other
        integer type read by its values: 0..255 as 8-bit, 0..65535 as 16-bit.
    what : str
        The argument's name, for error messages.

    Returns
    -------
    (H, W, 3) float32 sRGB in [0, 1]; an (H, W, 3) float32 C-contiguous image already in [0, 1]
    comes back as a read-only view of itself (no copy), anything else as a new array.

    Raises
    ------
    InvalidInputError
        Wrong shape, empty, smaller than 2 x 2 pixels, an unsupported pixel type, or integer
        values outside 0..65535.

    Examples
    --------
    >>> float(as_rgb_float(np.full((4, 4), 255, np.int32)).max())   # int32 holding 8-bit data
    1.0
    """
    try:
        a = np.asarray(image)
    except Exception as e:  # ragged lists and the like
        raise InvalidInputError(f"{what}: not an image array ({e})") from None
    if a.ndim not in (2, 3) or (a.ndim == 3 and a.shape[2] not in (1, 2, 3, 4)):
        raise InvalidInputError(f"{what}: expected an image of shape (H, W), (H, W, 3) or (H, W, 4), got {a.shape}")
    if a.shape[0] < 2 or a.shape[1] < 2:
        raise InvalidInputError(f"{what} is empty or too small ({a.shape[1]}x{a.shape[0]} pixels)")
    if not (a.dtype == bool or np.issubdtype(a.dtype, np.integer) or np.issubdtype(a.dtype, np.floating)):
        raise InvalidInputError(f"{what}: unsupported pixel type {a.dtype} (use uint8, uint16 or float in [0, 1])")
    if a.dtype == np.float32 and a.ndim == 3 and a.shape[2] == 3 and a.flags.c_contiguous and a.size:
        lo, hi = float(a.min()), float(a.max())  # NaN propagates
        if 0.0 <= lo and hi <= 1.0:
            # already what is asked for: no copy of a photo that may hold 100 MP (read-only, so
            # that no caller changes the caller's image by mistake)
            v = a.view()
            v.flags.writeable = False
            return v
    if np.issubdtype(a.dtype, np.floating) and not np.isfinite(a.min()) and not np.isfinite(a).any():
        raise InvalidInputError(f"{what} has no finite pixel value (all NaN or inf)")
    try:
        return _to_rgb(_srgb_float(a, by_values=True), [], None)
    except InvalidInputError as e:
        raise InvalidInputError(f"{what}: {e}") from None


def to_uint8(image):
    """(H, W[, C]) float in [0, 1] -> uint8 with rounding."""
    a = np.asarray(image)
    if a.dtype == np.uint8:
        return a
    b = np.multiply(a, 255.0, dtype=np.float32 if a.dtype == np.float32 else np.float64)
    b += 0.5
    np.clip(b, 0.0, 255.0, out=b)  # in place: one float buffer for a photo of many megapixels
    return b.astype(np.uint8)


def write_image(path, image):
    """Write an RGB (or gray) float [0, 1] or uint8 image atomically; the suffix picks the format.

    A 16-bit PNG is written when ``image`` is uint16. PNG encoding (lossless whatever the
    settings) is the slowest step of writing a photo, so PNGs use zlib level 1, the "up" row
    filter and the RLE strategy: about half the CPU time of level 1 with libpng's adaptive filter
    choice, for files no larger on photos (OpenCV's default level 3 is slower still).
    """
    import cv2

    path = Path(path)
    a = np.asarray(image)
    if a.dtype != np.uint16:
        a = to_uint8(a)
    if a.ndim == 3 and a.shape[2] >= 3:
        a = a[..., [2, 1, 0] + ([3] if a.shape[2] == 4 else [])]
    ext = path.suffix.lower() or ".png"
    params = []
    if ext == ".png":
        params = [cv2.IMWRITE_PNG_COMPRESSION, 1]
        if hasattr(cv2, "IMWRITE_PNG_FILTER"):  # OpenCV >= 4.11 (RLE alone, with adaptive filters, is slower)
            params += [cv2.IMWRITE_PNG_FILTER, cv2.IMWRITE_PNG_FILTER_UP,
                       cv2.IMWRITE_PNG_STRATEGY, cv2.IMWRITE_PNG_STRATEGY_RLE]
    ok, buf = cv2.imencode(ext, a, params)
    if not ok:
        raise ImageReadError(f"cannot encode an image as {ext} for {path}")
    with atomic_write(path, "wb") as f:
        f.write(buf.tobytes())


def _float(c):
    """float32 stays float32 (images: half the memory traffic), anything else becomes float64."""
    c = np.asarray(c)
    return c if c.dtype == np.float32 else c.astype(np.float64)


def srgb_to_linear(c, out=None):
    """sRGB-encoded values in [0, 1] -> linear RGB (IEC 61966-2-1); float32 stays float32 (images),
    anything else becomes float64. ``out``: an array of that dtype and shape to write into (may be
    ``c`` itself)."""
    c = _float(c)
    one = c.dtype.type
    low = c <= one(0.04045)
    low_vals = c[low] * one(1 / 12.92)  # few pixels of a photo: gathered, not a full pass
    # in place on one buffer: the transfer converts megapixels at a time
    out = np.asarray(np.multiply(c, one(1 / 1.055), out=out))
    out += one(0.055 / 1.055)
    np.power(out, one(2.4), out=out)
    out[low] = low_vals
    return out


def linear_to_srgb(c, out=None):
    """Linear RGB -> sRGB-encoded values (inputs clipped to [0, 1]); float32 stays float32 (images),
    anything else becomes float64. ``out``: an array of that dtype and shape to write into (may be
    ``c`` itself)."""
    c = _float(c)
    one = c.dtype.type
    out = np.asarray(np.clip(c, one(0), one(1), out=out))
    low = out <= one(0.0031308)
    low_vals = out[low] * one(12.92)
    np.power(out, one(1 / 2.4), out=out)
    out *= one(1.055)
    out -= one(0.055)
    out[low] = low_vals
    return out
