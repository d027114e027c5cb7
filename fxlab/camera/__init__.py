"""The pinhole camera and rotations (``docs/conventions.md`` gives every convention)."""
from .pinhole import FLIP, Camera, focal_from_fov, fov_from_focal
from .rotation import (euler_to_matrix, euler_to_rvec, matrix_to_euler, rodrigues, rodrigues_jacobian,
                       rodrigues_with_jacobian, rotation_angle_between, rotation_to_rvec, skew)

__all__ = ["FLIP", "Camera", "focal_from_fov", "fov_from_focal", "euler_to_matrix", "euler_to_rvec",
           "matrix_to_euler", "rodrigues", "rodrigues_jacobian", "rodrigues_with_jacobian", "rotation_angle_between",
           "rotation_to_rvec", "skew"]
