"""Figures, views and widgets."""
from .landmarks import draw_landmarks

__all__ = ["draw_landmarks"]
