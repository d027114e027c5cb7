"""Model fitting: the sparse (landmark) fit, and the dense (colour, lighting, photometric) fit."""
from .solver import LMResult, box_qp, levenberg_marquardt
from .blas import blas_threads
from .camera_init import pnp_camera, reprojection_rmse, seed_camera
from ..model.morphable import LandmarkCorrespondence
from .result import SparseFit
from .sparse import (SparseSettings, check_landmarks, fit_camera, fit_joint, fit_landmarks, fit_shape,
                     initial_fit, map_shape_given_camera)
from .contour import choose_contour, silhouette_landmarks
from ..data.synthetic import SyntheticFace, expression_prior_moments, random_expression, synthetic_face
from .colour import ColourFit, ColourSettings, fit_vertex_colours, skin_vertex_ids, solve_colour
from .photometric import PhotometricSettings, refine
from .dense import DenseFit, fit_dense
from ..data.synthetic import SyntheticPhoto, synthetic_photo
