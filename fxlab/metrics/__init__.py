"""Errors shared by every stage: landmarks, pose, geometry, coefficients, expression, images."""
from .landmarks import (OUTER_EYE_CORNERS, camera_errors, landmark_errors, landmark_rmse, nme,
                        pose_error_deg)
from .geometry import (coefficient_errors, expression_displacement_error, geometry_error, rigid_align,
                       vertex_errors)
from .image import SPECKLE_THRESHOLD, mse, outlier_pixels, psnr, seam_score, speckle_count, ssim

__all__ = ["OUTER_EYE_CORNERS", "camera_errors", "landmark_errors", "landmark_rmse", "nme", "pose_error_deg",
           "coefficient_errors", "expression_displacement_error", "geometry_error", "rigid_align",
           "vertex_errors", "mse", "psnr", "ssim", "SPECKLE_THRESHOLD", "outlier_pixels", "speckle_count",
           "seam_score"]
