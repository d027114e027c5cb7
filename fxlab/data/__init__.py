"""Datasets: reading synthetic ground-truth faces written by ``python -m data_synth generate``."""
from .synthetic import Pair, SyntheticDataset, SyntheticSample, load_dataset

__all__ = ["Pair", "SyntheticDataset", "SyntheticSample", "load_dataset"]
