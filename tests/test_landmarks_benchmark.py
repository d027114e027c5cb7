"""Speed of the dlib backend (run with ``python3 -m pytest -m slow -s tests/test_landmarks_benchmark.py``).

Prints the median milliseconds per image (decoded image in memory, models loaded) of the whole
``detect_landmarks`` call, and of its two parts (face detection, 68-point prediction).
"""
import time
from pathlib import Path

import numpy as np
import pytest

from fxlab.core.images import read_image, to_uint8
from fxlab.landmarks import detect_faces, detect_landmarks
from fxlab.landmarks.dlib_backend import predict_points

PHOTOS = Path(__file__).resolve().parents[1].parent / "shared" / "photos"
REPEATS = 5


def _median_ms(fn):
    fn()  # warm-up (model loading, caches)
    times = []
    for _ in range(REPEATS):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return 1000 * float(np.median(times))


@pytest.mark.slow
@pytest.mark.skipif(not PHOTOS.is_dir(), reason=f"development photos not found at {PHOTOS}")
def test_benchmark_dlib_ms_per_image():
    files = sorted(p for p in list(PHOTOS.glob("*")) + list((PHOTOS / "annotated").glob("*"))
                   if p.suffix.lower() in (".jpg", ".png", ".ppm"))
    rows = []
    for f in files:
        img = to_uint8(read_image(f))
        boxes, _ = detect_faces(img)
        if len(boxes) == 0:
            rows.append((f.name, img.shape[1], img.shape[0], 0, float("nan"), float("nan"), float("nan")))
            continue
        total = _median_ms(lambda: detect_landmarks(img, backend="dlib"))
        det = _median_ms(lambda: detect_faces(img))
        pred = _median_ms(lambda: predict_points(img, boxes[0]))
        rows.append((f.name, img.shape[1], img.shape[0], len(boxes), total, det, pred))
    print(f"\ndlib backend, median of {REPEATS} runs (ms per image; upsample=1, max_side=1600)")
    print(f"{'image':36s} {'W x H':>11s} {'faces':>5s} {'total':>8s} {'detect':>8s} {'68 pts':>7s}")
    for name, w, h, n, t, d, p in rows:
        print(f"{name:36s} {f'{w}x{h}':>11s} {n:5d} {t:8.1f} {d:8.1f} {p:7.2f}")
    totals = [r[4] for r in rows if r[3] > 0]
    print(f"median over {len(totals)} images: {np.median(totals):.1f} ms per image "
          f"(min {min(totals):.1f}, max {max(totals):.1f})")
    assert len(totals) == len(rows)  # every development photo has a face
