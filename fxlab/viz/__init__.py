"""Figures, views and widgets."""
from .landmarks import draw_landmarks

__all__ = ["draw_landmarks"]
from .mesh3d import landmark_spheres, model_polydata, plot_model, polydata, region_colors, setup_pyvista, show_mesh  # noqa: E402
from .model_explorer import ModelExplorer  # noqa: E402

__all__ += ["landmark_spheres", "model_polydata", "plot_model", "polydata", "region_colors", "setup_pyvista",
            "show_mesh", "ModelExplorer"]
