"""Errors shared by every stage: landmarks, pose, geometry, coefficients, expression, images.

The image metrics (:mod:`fxlab.metrics.image`) load on first use, so that stages which only
measure points (``fxlab landmarks``) start without them; their SSIM imports scikit-image and SciPy
(about 0.1-0.5 s) when it is first called, so that PSNR alone (the dense fit) does not.
"""
from ..core.lazy import lazy_exports
from .landmarks import (OUTER_EYE_CORNERS, camera_errors, interocular_distance, landmark_errors,
                        landmark_rmse, nme, point_errors, pose_error_deg)
from .geometry import (coefficient_errors, expression_displacement_error, geometry_error, rigid_align,
                       vertex_errors)

_IMAGE = ("SPECKLE_THRESHOLD", "mse", "outlier_pixels", "psnr", "seam_score", "speckle_count", "ssim")

__all__ = ["OUTER_EYE_CORNERS", "camera_errors", "interocular_distance", "landmark_errors", "landmark_rmse",
           "nme", "point_errors", "pose_error_deg", "coefficient_errors", "expression_displacement_error",
           "geometry_error", "rigid_align", "vertex_errors", *_IMAGE]


__getattr__, __dir__, _ = lazy_exports(__name__, {name: "image" for name in _IMAGE})
