"""Reading a synthetic dataset (``data_synth``) back: images, masks, maps, ground truth, pairs.

Examples
--------
>>> from fxlab.data import load_dataset
>>> ds = load_dataset("synthetic/")            # doctest: +SKIP
>>> s = ds[0]; s.image.shape, s.camera.fov_deg, s.landmarks.shape      # doctest: +SKIP
((512, 512, 3), 27.3, (68, 2))
>>> p = ds.pairs[0]; p.source.beta, p.target.alpha, p.transfer.image    # doctest: +SKIP
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np

from ..camera import Camera
from ..core.errors import FxlabError
from ..core.images import read_image
from ..core.io import read_json

SUPPORTED_VERSIONS = (1,)


class DatasetError(FxlabError):
    """A synthetic dataset folder is missing, incomplete or of an unknown version."""


class SyntheticSample:
    """One rendered face; files are read lazily on first access and then kept.

    Attributes (properties)
    -----------------------
    id : str; entry : its manifest entry; root : dataset folder.
    image : (H, W, 3) float32 sRGB [0, 1].
    face_mask, skin_mask : (H, W) bool; alpha : (H, W) float32 coverage.
    depth : (H, W) float32 mm (camera Z, 0 = background); triangle_id : (H, W) int32 (-1 = background).
    gt : the ground-truth dict (``gt/ID.json``).
    camera : :class:`fxlab.camera.Camera`.
    alpha_id, beta, gamma : coefficient vectors (float64); lighting : (9, 3).
    landmarks : (68, 2) px, the detector-like target (jaw contour 0-16 + fixed 17-67).
    landmarks_fixed : (68, 2) px fixed-vertex projections; visible : (68,) bool (fixed points);
    landmarks_contour : (17, 2) px.
    """

    def __init__(self, root, entry):
        self.root = Path(root)
        self.entry = entry
        self.id = entry["id"]

    def __repr__(self):
        return f"SyntheticSample({self.id!r}, expression={self.entry.get('expression')!r})"

    def _path(self, key):
        p = self.root / self.entry[key]
        if not p.is_file():
            raise DatasetError(f"{self.id}: file {p} listed in the manifest is missing; regenerate the dataset")
        return p

    @cached_property
    def image(self):
        return read_image(self._path("image"))

    def _mask(self, key):
        return read_image(self._path(key))[..., 0] > 0.5

    @cached_property
    def face_mask(self):
        return self._mask("face_mask")

    @cached_property
    def skin_mask(self):
        return self._mask("skin_mask")

    @cached_property
    def alpha(self):
        return read_image(self._path("alpha"))[..., 0]

    @cached_property
    def _maps(self):
        with np.load(self._path("maps")) as z:
            return {k: z[k] for k in z.files}

    @property
    def depth(self):
        return self._maps["depth"]

    @property
    def triangle_id(self):
        return self._maps["triangle_id"]

    @cached_property
    def gt(self):
        return read_json(self._path("gt"), what="ground-truth file")

    @cached_property
    def camera(self):
        return Camera.from_dict(self.gt["params"]["camera"])

    @property
    def params(self):
        return self.gt["params"]

    @property
    def alpha_id(self):
        return np.asarray(self.params["alpha"], np.float64)

    @property
    def beta(self):
        return np.asarray(self.params["beta"], np.float64)

    @property
    def beta_names(self):
        return list(self.params.get("beta_names", []))

    @property
    def gamma(self):
        return np.asarray(self.params["gamma"], np.float64)

    @property
    def lighting(self):
        return np.asarray(self.params["lighting"], np.float64).reshape(9, 3)

    @property
    def expression(self):
        return self.params.get("expression", "")

    @property
    def landmarks(self):
        return np.asarray(self.gt["landmarks"]["detector_like"], np.float64)

    @property
    def landmarks_fixed(self):
        return np.asarray(self.gt["landmarks"]["fixed"], np.float64)

    @property
    def landmarks_contour(self):
        return np.asarray(self.gt["landmarks"]["contour"], np.float64)

    @property
    def visible(self):
        return np.asarray(self.gt["landmarks"]["visible"], bool)

    @property
    def mode(self):
        return self.gt["render"]["mode"]

    @property
    def model_path(self):
        return self.gt["model"]["path"]

    def geometry(self, model):
        """Posed vertices (N, 3) mm in the model frame of ``model`` (the file in :attr:`model_path`)."""
        return model.geometry(self.alpha_id, self.beta)


@dataclass
class Pair:
    """An expression-transfer pair: put ``source``'s expression on ``target``; ``transfer`` is the truth."""

    index: int
    source: SyntheticSample
    target: SyntheticSample
    transfer: SyntheticSample


class SyntheticDataset(Sequence):
    """The faces of a dataset (``ds[i]``, ``len(ds)``, iteration), plus :attr:`pairs` and :attr:`manifest`.

    Indexing goes over all renders in manifest order (faces first, then the pairs' transfer
    renders); :meth:`faces` gives only the sampled faces and ``ds["face_0003"]`` looks up by id.
    """

    def __init__(self, root, manifest):
        self.root = Path(root)
        self.manifest = manifest
        self.samples = [SyntheticSample(self.root, e) for e in manifest["samples"]]
        self._by_id = {s.id: s for s in self.samples}
        self.pairs = []
        for p in manifest.get("pairs", []):
            try:
                self.pairs.append(Pair(int(p["pair"]), self._by_id[p["source"]], self._by_id[p["target"]],
                                       self._by_id[p["transfer"]]))
            except KeyError as e:
                raise DatasetError(f"{root}: pair {p} names a sample that is not in the manifest ({e})") from None

    def __len__(self):
        return len(self.samples)

    def __getitem__(self, i):
        if isinstance(i, str):
            if i not in self._by_id:
                raise KeyError(f"no sample {i!r} in {self.root}")
            return self._by_id[i]
        if isinstance(i, slice):
            return [self.samples[k] for k in range(*i.indices(len(self)))]
        return self.samples[i]

    def faces(self):
        """The sampled faces (not the transfer renders), list of :class:`SyntheticSample`."""
        return [s for s in self.samples if "pair" not in s.entry]

    @property
    def variant(self):
        return self.manifest.get("variant")

    @property
    def mode(self):
        return self.manifest.get("render", {}).get("mode")

    def __repr__(self):
        return (f"SyntheticDataset({str(self.root)!r}: {len(self)} renders, {len(self.pairs)} pairs, "
                f"mode={self.mode}, variant={self.variant})")


def load_dataset(root):
    """Open a dataset written by ``python -m data_synth generate --out ROOT``.

    Parameters
    ----------
    root : folder holding ``manifest.json``.

    Returns
    -------
    SyntheticDataset (list-like of :class:`SyntheticSample`, with ``.pairs``).

    Raises
    ------
    DatasetError
        The folder or its manifest is missing or of an unknown format.
    """
    root = Path(root)
    if not root.is_dir():
        raise DatasetError(f"dataset folder not found: {root}; create one with "
                           f"python -m data_synth generate --out {root}")
    mpath = root / "manifest.json"
    if not mpath.is_file():
        raise DatasetError(f"{root} has no manifest.json: not a data_synth dataset (or generation was "
                           "interrupted; run it again)")
    manifest = read_json(mpath, what="dataset manifest")
    if manifest.get("format_version") not in SUPPORTED_VERSIONS or "samples" not in manifest:
        raise DatasetError(f"{mpath}: unknown dataset format version {manifest.get('format_version')!r} "
                           f"(this fxlab reads {SUPPORTED_VERSIONS})")
    return SyntheticDataset(root, manifest)
