"""A gallery of transfers: for every pair, source | target | output | the output's mouth at 2x."""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from ..core.errors import InvalidInputError, NoFaceError
from ..core.images import as_rgb_float, write_image
from ..core.io import atomic_write


def _fit_height(img, height):
    h, w = img.shape[:2]
    s = height / h
    return cv2.resize(img, (max(1, int(round(w * s))), height),
                      interpolation=cv2.INTER_AREA if s < 1 else cv2.INTER_LINEAR)


def mouth_crop(image, landmarks, *, zoom=2.0, size=None):
    """The mouth region of a face, enlarged ``zoom`` times (nearest-neighbour: pixels stay visible).

    Parameters
    ----------
    image : (H, W, 3) float sRGB; landmarks : (68, 2) px.
    zoom : enlargement; size : (h, w) of the crop before the zoom (default: 1.6x the mouth width
        wide, 0.8x high, centred on the lips 48-67).

    Returns
    -------
    (h * zoom, w * zoom, 3) float32.
    """
    L = np.asarray(landmarks, np.float64)
    img = as_rgb_float(image)
    c = L[48:68].mean(0)
    mw = float(np.linalg.norm(L[54] - L[48]))
    h, w = size if size is not None else (max(8, int(0.8 * mw)), max(8, int(1.6 * mw)))
    H, W = img.shape[:2]
    x0 = int(np.clip(round(c[0] - w / 2), 0, max(0, W - w)))
    y0 = int(np.clip(round(c[1] - h / 2), 0, max(0, H - h)))
    crop = img[y0:y0 + h, x0:x0 + w]
    return cv2.resize(crop, None, fx=zoom, fy=zoom, interpolation=cv2.INTER_NEAREST)


def gallery_row(source, target, output, landmarks_target, *, height=256):
    """One gallery row (height, W, 3) float32: source | target | output | 2x crop of the output's mouth."""
    panels = [_fit_height(as_rgb_float(x), height) for x in (source, target, output)]
    panels.append(_fit_height(mouth_crop(output, landmarks_target, zoom=2.0), height))
    gap = np.ones((height, 4, 3), np.float32)
    row = []
    for p in panels:
        row += [p, gap]
    return np.concatenate(row[:-1], axis=1)


def transfer_gallery(photos, out_dir, *, pairs=None, model=None, height=256, on_no_face=None, **options):
    """Transfer every ordered pair of photos and write a gallery figure per pair, plus an index.

    Every photo is read, then detected and fitted once (not once per pair); the pairs then only
    transfer and composite.

    Parameters
    ----------
    photos : list of paths (or (H, W, 3) images) of faces with expressions.
    out_dir : folder for ``pair_SRC__TGT.png`` files and ``index.md``; created when the first
        file is written (a run that writes nothing leaves no folder).
    pairs : list of (source index, target index) into ``photos``; default every ordered pair.
    model : MorphableModel or a model file's path (default :func:`fxlab.load_model`); loaded after
        every photo has been read, so that an unreadable photo fails first.
    height : px of each panel.
    on_no_face : callable ``on_no_face(name, error, n_pairs)``, optional
        Where no face is found in a photo: None raises the :class:`~fxlab.core.errors.NoFaceError`;
        a callable is told (the photo's name, the error, how many more pairs are skipped: the
        photo's pairs less those already skipped for an earlier photo, so that the counts add
        up to the pairs left out) and the photo's pairs are left out.
    **options : the fit options ``dense``, ``refine``, ``fit_max_side`` of
        :func:`fxlab.transfer.pipeline.prepare_photo`; the rest go to
        :func:`fxlab.transfer.pipeline.transfer_photos` (e.g. ``regions``).

    Returns
    -------
    list of Path, the PNG files written (one per pair done, in order), then the index (nothing
    when no pair was done).

    Examples
    --------
    >>> transfer_gallery(["a.jpg", "b.jpg"], "gallery")        # doctest: +SKIP
    [PosixPath('gallery/pair_a__b.png'), PosixPath('gallery/pair_b__a.png'), PosixPath('gallery/index.md')]
    """
    from ..transfer.pipeline import check_model, load_photo, prepare_photo, transfer_photos
    if len(photos) < 2:
        raise InvalidInputError("transfer_gallery needs at least two photos")
    n = len(photos)
    pairs = [(i, j) for i in range(n) for j in range(n) if i != j] if pairs is None else list(pairs)
    for i, j in pairs:
        if not (0 <= i < n and 0 <= j < n) or i == j:
            raise InvalidInputError(f"pair ({i}, {j}) must index two different photos of the {n} given")
    names = [Path(p).stem if isinstance(p, (str, Path)) else f"photo{k}" for k, p in enumerate(photos)]
    loaded = [load_photo(p, what=names[k]) for k, p in enumerate(photos)]
    out = Path(out_dir)
    model = check_model(model)
    fit_kw = {k: options.pop(k) for k in ("dense", "refine", "fit_max_side") if k in options}
    used = sorted({k for pair in pairs for k in pair})
    fits, failed = {}, set()
    for k in used:
        try:
            fits[k] = prepare_photo(model, *loaded[k], what=names[k], **fit_kw)
        except NoFaceError as e:
            if on_no_face is None:
                raise
            # pairs left out because of this photo, a pair of two faceless photos counted once
            on_no_face(names[k], e, sum(k in pair and not failed.intersection(pair) for pair in pairs))
            failed.add(k)
    written, lines = [], ["# Transfer gallery", "", "source | target | output | output's mouth (2x)", ""]
    for i, j in pairs:
        if i not in fits or j not in fits:
            continue
        res = transfer_photos(model, fits[i], fits[j], **options)
        row = gallery_row(fits[i].image, fits[j].image, res.image, res.landmarks_target, height=height)
        path = out / f"pair_{names[i]}__{names[j]}.png"
        out.mkdir(parents=True, exist_ok=True)
        write_image(path, row)
        written.append(path)
        lines += [f"## {names[i]} -> {names[j]}", "", f"![{names[i]} -> {names[j]}]({path.name})", ""]
    if not written:
        return []
    index = out / "index.md"
    with atomic_write(index, "w") as f:
        f.write("\n".join(lines))
    return written + [index]
