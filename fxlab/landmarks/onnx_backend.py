"""Run a user-supplied 68-point landmark model (ONNX) with onnxruntime.

The contract a model must follow (the defaults of :class:`OnnxLandmarkModel`; each knob can be
changed for a model trained otherwise):

**Input** (the model's first input): a float32 tensor ``(1, 3, H_in, W_in)``, NCHW, RGB, values
``(v - mean) / std`` with ``v`` the sRGB value in [0, 1] (defaults ``mean = 0``, ``std = 1``:
plain [0, 1]). ``H_in``, ``W_in`` come from the model's declared input shape (or ``input_size``
when the model declares them dynamic).

The pixels are a crop of the face box ``(x0, y0, x1, y1)`` (box edges in image pixels, see
:mod:`fxlab.landmarks.result`), enlarged ``crop_scale`` times about its centre, resampled
bilinearly (with an anti-alias blur when shrinking) so that the crop's *edges* fall on the
region's edges: crop pixel ``(i, j)`` has its centre at image point
``x = X0 + (j + 0.5) * Rw / W_in``, ``y = Y0 + (i + 0.5) * Rh / H_in``, where ``X0, Y0, Rw, Rh``
are the region's top-left edge and size. Parts of the region outside the image are black (0).

**Output** (the model's first output): 136 numbers, shaped ``(1, 68, 2)``, ``(1, 136)``,
``(68, 2)`` or ``(136,)``, the ``(u, v)`` of the 68 iBUG points in order, normalised to the crop:
``u = 0`` at its left edge and ``1`` at its right edge (``v``: top to bottom). Then
``x = X0 + u * Rw``, ``y = Y0 + v * Rh``. ``output_range="signed"`` reads ``[-1, 1]`` instead,
``"pixels"`` reads crop pixel coordinates (pixel centres at integers, as in fxlab).

The face box comes from dlib's detector or is given by the user.
"""
from __future__ import annotations

import contextlib
import functools
import hashlib
import math
import os
from pathlib import Path

import numpy as np

from ..core.errors import InvalidInputError
from .dlib_backend import LandmarkModelError

OUTPUT_RANGES = ("unit", "signed", "pixels")


#: fxlab's cache folder (:mod:`fxlab.core.cache`) keeps each model's optimised graph here
CACHE_NAMESPACE = "onnx"
#: set to ``0`` to open every model from its own file with onnxruntime's optimisations each time
CACHE_ENV_VAR = "FXLAB_ORT_CACHE"
#: bumped when what the cache holds changes, so that old entries are ignored
CACHE_FORMAT = 1


@functools.cache
def _machine_tag():
    """What an optimised graph depends on besides the model: the CPU's architecture and features
    (onnxruntime's full optimisation level may choose kernels and layouts for them)."""
    import platform

    flags = ""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith(("flags", "Features")):
                    flags = line.split(":", 1)[1].strip()
                    break
    except OSError:
        flags = platform.processor()
    return f"{platform.machine()}|{flags}"


def optimized_model_path(path, ort_version):
    """Where fxlab's cache keeps the optimised graph of the ONNX file ``path`` (None: no cache folder).

    The name is keyed by the SHA-256 of the file's bytes (:func:`fxlab.core.cache.file_digest`,
    remembered per unchanged file), the onnxruntime version and the CPU (:func:`_machine_tag`):
    a changed model, another onnxruntime or another machine sharing the cache folder gets its own
    entry, never a stale one.

    Parameters
    ----------
    path : str or Path of the ``.onnx`` file.
    ort_version : str, ``onnxruntime.__version__``.

    Returns
    -------
    Path ``<cache>/onnx/<stem>-<key>.onnx`` (it may not exist yet), or None.
    """
    from ..core import cache

    d = cache.cache_dir(CACHE_NAMESPACE)
    if d is None:
        return None
    parts = [cache.file_digest(path), str(ort_version), _machine_tag(), f"format {CACHE_FORMAT}"]
    key = hashlib.sha256("|".join(parts).encode()).hexdigest()[:32]
    return d / f"{Path(path).stem}-{key}.onnx"


def _options(ort, threads):
    opts = ort.SessionOptions()
    opts.log_severity_level = 3
    if threads is not None:
        opts.intra_op_num_threads = int(threads)
        opts.inter_op_num_threads = 1
        opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    # idle intra-op threads sleep instead of spinning: the machine is often shared (other workers)
    opts.add_session_config_entry("session.intra_op.allow_spinning", "0")
    return opts


def ort_session(path, *, threads=None, backend="onnx", cache=None):
    """An onnxruntime CPU session for ``path``; the one place fxlab opens an ONNX model.

    onnxruntime optimises a model's graph each time it opens it (fusing and re-laying out
    operators: about 30 ms of CPU for MediaPipe's three networks, a good part of a cold
    ``fxlab landmarks``). The first session of a file therefore writes its optimised graph to
    fxlab's cache folder (:func:`optimized_model_path`), and later sessions, in any process,
    open that graph with the optimisations switched off: the same operators, the same outputs.
    An entry that is missing or does not load is rebuilt from the model file.

    Parameters
    ----------
    path : str or Path of the ``.onnx`` file.
    threads : int, optional
        Intra-op threads, run sequentially (small networks: 1-2 is fastest); None: onnxruntime's
        default.
    backend : str, the landmark backend's name for the message when onnxruntime is missing.
    cache : bool, optional
        Use the optimised-graph cache (default: yes, unless ``$FXLAB_ORT_CACHE`` is ``0``).

    Raises
    ------
    LandmarkModelError
        onnxruntime is not installed, or the file is not an ONNX model it can load.
    """
    try:
        import onnxruntime as ort
    except ImportError:
        raise LandmarkModelError(f"the {backend} backend needs onnxruntime: pip install onnxruntime") from None
    if cache is None:
        cache = os.environ.get(CACHE_ENV_VAR, "1").strip() != "0"
    providers = ["CPUExecutionProvider"]
    cached = None
    if cache:
        try:
            cached = optimized_model_path(path, ort.__version__)
        except OSError:  # the model file cannot be read: onnxruntime's own message below
            cached = None
    if cached is not None and cached.is_file():
        opts = _options(ort, threads)
        opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_DISABLE_ALL
        try:
            return ort.InferenceSession(str(cached), sess_options=opts, providers=providers)
        except Exception:  # noqa: BLE001 -- a damaged entry: rebuilt from the model below
            with contextlib.suppress(OSError):
                cached.unlink()
    opts = _options(ort, threads)
    tmp = None
    if cached is not None:
        tmp = cached.with_name(f".{cached.stem}.{os.getpid()}.tmp")  # renamed into place once complete
        opts.optimized_model_filepath = str(tmp)
    try:
        session = ort.InferenceSession(str(path), sess_options=opts, providers=providers)
    except Exception as e:  # onnxruntime raises its own (unexported) exception types
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise LandmarkModelError(f"cannot load {path} as an ONNX model ({first})") from None
    finally:
        if tmp is not None:
            with contextlib.suppress(OSError):
                if tmp.is_file() and tmp.stat().st_size > 0:
                    os.replace(tmp, cached)
            with contextlib.suppress(OSError):
                tmp.unlink()
    return session


def _session(path, mtime):
    """:func:`ort_session` keyed by the file's modification time too (a rewritten model reloads)."""
    return ort_session(path)


_session_cached = functools.lru_cache(maxsize=4)(_session)


class OnnxLandmarkModel:
    """A 68-point landmark model in ONNX format, run with onnxruntime (CPU).

    Parameters
    ----------
    path : str or Path
        The ``.onnx`` file.
    input_size : (W_in, H_in) of int, optional
        Needed only when the model's input shape does not declare them.
    crop_scale : float
        The crop is the face box enlarged this many times about its centre (1: the box itself).
    mean, std : float or 3 floats
        Input normalisation ``(v - mean) / std`` per RGB channel, ``v`` in [0, 1].
    channel_order : ``"RGB"`` or ``"BGR"``
    output_range : ``"unit"`` (default, [0, 1] of the crop), ``"signed"`` ([-1, 1]) or
        ``"pixels"`` (crop pixels).

    See the module docstring for the exact contract.
    """

    def __init__(self, path, *, input_size=None, crop_scale=1.0, mean=0.0, std=1.0,
                 channel_order="RGB", output_range="unit"):
        path = Path(path)
        if not path.is_file():
            raise LandmarkModelError(f"ONNX landmark model not found: {path}")
        self.path = path
        self.session = _session_cached(str(path), path.stat().st_mtime_ns)
        inputs, outputs = self.session.get_inputs(), self.session.get_outputs()
        if not inputs or not outputs:
            raise LandmarkModelError(f"{path}: the model has no inputs or no outputs")
        self.input_name, self.output_name = inputs[0].name, outputs[0].name
        shape = list(inputs[0].shape)
        if len(shape) != 4 or (isinstance(shape[1], int) and shape[1] != 3):
            raise LandmarkModelError(f"{path}: the first input must be NCHW (1, 3, H, W), the model declares {shape}")
        if "float" not in str(inputs[0].type) or "16" in str(inputs[0].type):
            raise LandmarkModelError(f"{path}: the input must be float32, the model declares {inputs[0].type}")
        h, w = shape[2], shape[3]
        if input_size is not None:
            w, h = (int(v) for v in input_size)
        if not (isinstance(w, int) and isinstance(h, int) and w > 0 and h > 0):
            raise LandmarkModelError(f"{path}: the model's input size is dynamic ({shape}); give input_size=(W, H)")
        self.input_size = (w, h)
        self.crop_scale = float(crop_scale)
        if not (math.isfinite(self.crop_scale) and self.crop_scale > 0):
            raise InvalidInputError(f"crop_scale must be > 0, got {crop_scale}")
        self.mean = np.broadcast_to(np.asarray(mean, np.float32), (3,)).copy()
        self.std = np.broadcast_to(np.asarray(std, np.float32), (3,)).copy()
        if np.any(self.std == 0):
            raise InvalidInputError("std must not be 0")
        if channel_order not in ("RGB", "BGR"):
            raise InvalidInputError(f"channel_order must be 'RGB' or 'BGR', got {channel_order!r}")
        self.channel_order = channel_order
        if output_range not in OUTPUT_RANGES:
            raise InvalidInputError(f"output_range must be one of {OUTPUT_RANGES}, got {output_range!r}")
        self.output_range = output_range

    def region(self, box):
        """The crop region ``(X0, Y0, Rw, Rh)`` (edges and size in image pixels) for a face box."""
        x0, y0, x1, y1 = (float(v) for v in np.asarray(box, dtype=np.float64).reshape(4))
        if not all(math.isfinite(v) for v in (x0, y0, x1, y1)) or x1 <= x0 or y1 <= y0:
            raise InvalidInputError(f"a face box must be (x0, y0, x1, y1) with x1 > x0 and y1 > y0, got {box}")
        cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
        rw, rh = (x1 - x0) * self.crop_scale, (y1 - y0) * self.crop_scale
        return cx - rw / 2, cy - rh / 2, rw, rh

    def crop(self, image, box):
        """The model's view of the face: (H_in, W_in, 3) float32 RGB in [0, 1] (before mean/std).

        ``image`` is (H, W, 3) float in [0, 1].
        """
        import cv2

        img = np.ascontiguousarray(image, dtype=np.float32)
        X0, Y0, rw, rh = self.region(box)
        win, hin = self.input_size
        a, b = rw / win, rh / hin  # image pixels per crop pixel
        off_x = off_y = 0
        if a > 1.25 or b > 1.25:
            # Anti-alias: blur a window around the region (not the whole photo) before sampling.
            sx, sy = 0.5 * math.sqrt(max(a * a - 1, 0)), 0.5 * math.sqrt(max(b * b - 1, 0))
            mx, my = int(4 * sx + 3), int(4 * sy + 3)  # OpenCV float kernels reach 4 sigma
            H, W = img.shape[:2]
            c0, r0 = max(0, int(math.floor(X0)) - mx), max(0, int(math.floor(Y0)) - my)
            c1, r1 = min(W, int(math.ceil(X0 + rw)) + mx + 1), min(H, int(math.ceil(Y0 + rh)) + my + 1)
            if c1 - c0 >= 2 and r1 - r0 >= 2:
                img = cv2.GaussianBlur(img[r0:r1, c0:c1], (0, 0), sigmaX=max(sx, 1e-3), sigmaY=max(sy, 1e-3))
                off_x, off_y = c0, r0
        M = np.array([[a, 0.0, X0 + 0.5 * a - off_x], [0.0, b, Y0 + 0.5 * b - off_y]])
        return cv2.warpAffine(img, M, (win, hin), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                              borderMode=cv2.BORDER_CONSTANT, borderValue=(0, 0, 0))

    def predict(self, image, box):
        """68 points (68, 2) in image pixels for the face in ``box`` of ``image`` ((H, W, 3) float [0, 1])."""
        c = self.crop(image, box)
        if self.channel_order == "BGR":
            c = c[..., ::-1]
        x = ((c - self.mean) / self.std).transpose(2, 0, 1)[None].astype(np.float32)
        try:
            out = self.session.run([self.output_name], {self.input_name: np.ascontiguousarray(x)})[0]
        except Exception as e:  # onnxruntime's own exception types
            first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
            raise LandmarkModelError(f"{self.path}: running the model on a (1, 3, {self.input_size[1]}, "
                                     f"{self.input_size[0]}) input failed ({first})") from None
        out = np.asarray(out, dtype=np.float64)
        if out.size != 136:
            raise LandmarkModelError(f"{self.path}: the first output must hold 68 (x, y) pairs "
                                     f"((1, 68, 2) or (1, 136)), it has shape {out.shape}")
        uv = out.reshape(68, 2)
        if not np.all(np.isfinite(uv)):
            raise LandmarkModelError(f"{self.path}: the model returned non-finite landmark coordinates")
        X0, Y0, rw, rh = self.region(box)
        win, hin = self.input_size
        if self.output_range == "signed":
            uv = (uv + 1.0) / 2.0
        elif self.output_range == "pixels":
            uv = (uv + 0.5) / np.array([win, hin])
        return np.column_stack([X0 + uv[:, 0] * rw, Y0 + uv[:, 1] * rh])
