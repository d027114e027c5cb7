"""Stage 4: expression transfer into the target photo, and its quality measures.

- :mod:`fxlab.transfer.params`: the target's identity, camera, albedo and lighting with the
  source's expression (intensity, per-region, replace / relative modes).
- :mod:`fxlab.transfer.formation`: the image formation of the output (docs/method.md), built from
  :mod:`~fxlab.transfer.warp` (where each pixel comes from), :mod:`~fxlab.transfer.shading` (the
  change of lighting), :mod:`~fxlab.transfer.interior` (what the photo never showed) and
  :mod:`~fxlab.transfer.mesh` (what is rendered).
- :mod:`fxlab.transfer.composite`: seamless blending (Laplacian pyramid, Poisson, feathered alpha)
  that leaves every pixel outside the dilated face mask untouched.
- :mod:`fxlab.transfer.pipeline`: :func:`transfer_expression`, photos in, photo out, with timings.
- :mod:`fxlab.transfer.quality`: identity and expression similarity of a transfer on real photos
  and a Markdown report (the image metrics are :mod:`fxlab.metrics`').
- :mod:`fxlab.transfer.synthetic`: synthetic pairs with ground truth rendered by fxlab itself.

Names are loaded lazily so that ``import fxlab.transfer`` stays cheap.
"""
from __future__ import annotations

from ..core.lazy import lazy_exports

_EXPORTS = {
    "FaceParams": "params",
    "transfer_parameters": "params",
    "transfer_beta": "params",
    "expression_mask": "params",
    "REGION_PREFIXES": "params",
    "render_transfer": "formation",
    "TransferRender": "formation",
    "face_blend_mask": "composite",
    "laplacian_blend": "composite",
    "transfer_expression": "pipeline",
    "transfer_fits": "pipeline",
    "TransferResult": "pipeline",
    "synthetic_pair": "synthetic",
    "render_face": "synthetic",
}

__getattr__, __dir__, __all__ = lazy_exports(__name__, _EXPORTS)
