"""The benchmark: speed per stage (the seed's Table 1) and accuracy on synthetic faces.

- :mod:`fxlab.bench.speed`: time every stage of one transfer on a real photo pair, several runs
  (warm: after a warm-up run in the same process).
- :mod:`fxlab.bench.cold`: wall time of each ``fxlab`` command in a fresh process (cold start).
- :mod:`fxlab.bench.peer_eos`: the sparse fit against eos (optional ``eos-py``) on 68 and 478
  landmarks, same synthetic faces and model.
- :mod:`fxlab.bench.accuracy`: :func:`~fxlab.bench.accuracy.evaluate_sample`, a pure function
  ``(sample path, settings) -> dict of metrics`` for one synthetic face with ground truth.
- :mod:`fxlab.bench.parallel`: :func:`~fxlab.bench.parallel.map_samples` maps such a function over
  a data set with a process pool or a Dask cluster, without changing it.
- :mod:`fxlab.bench.report`: the tables (Markdown, CSV, text) and plots (PNG).

The ``fxlab bench`` command (:mod:`fxlab.cli.bench`) puts them together. Names are loaded lazily
so that ``import fxlab.bench`` stays cheap.
"""
from __future__ import annotations

from ..core.lazy import lazy_exports

_EXPORTS = {
    "map_samples": "parallel",
    "default_jobs": "parallel",
    "call_safely": "parallel",
    "SCHEDULERS": "parallel",
    "STAGES": "report",
    "METRICS": "report",
    "SEED_TABLE1": "report",
    "speed_table": "report",
    "accuracy_table": "report",
    "to_markdown": "report",
    "to_text": "report",
    "write_report": "report",
    "run_peer_benchmark": "peer_eos",
    "peer_table": "peer_eos",
    "benchmark_cold": "cold",
    "cold_table": "cold",
    "time_pipeline": "speed",
    "benchmark_speed": "speed",
    "evaluate_sample": "accuracy",
    "evaluate_set": "accuracy",
    "list_samples": "accuracy",
}

__getattr__, __dir__, __all__ = lazy_exports(__name__, _EXPORTS)
