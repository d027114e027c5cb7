"""Cold command-line wall time: what a user waits for one ``fxlab`` call.

Each call runs in a fresh Python process, timed from just before the process starts until it has
exited (its output written), so the figure includes the interpreter, every import, loading the
model (from fxlab's cache) and the landmark detector, numba loading its cached kernels, and the
work. One untimed call of each command first fills the on-disk caches (decoded model, numba
kernels), as any installation's first use does; the timed calls then measure what every later
call costs. Photos are square copies of the default pair at 512 x 512 pixels.
"""
from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from ..core.errors import FxlabError
from .speed import default_pair

#: Command -> the issue's target (seconds, process start to output written, 512 x 512 photos).
TARGETS = {"transfer": 2.0, "fit-landmarks": 0.5, "landmarks": 0.5, "reconstruct": 3.0}
_RUN = "import sys; from fxlab.cli import main; sys.exit(main(sys.argv[1:]))"


def prepare_photos(workdir, source=None, target=None, size=512):
    """Square ``size`` x ``size`` copies of the pair in ``workdir``: paths ``(a.png, b.png)``."""
    import cv2

    from ..core.images import read_image, write_image

    if source is None or target is None:
        source, target = default_pair()
    out = []
    for src, name in ((source, "a.png"), (target, "b.png")):
        im = read_image(src)
        h, w = im.shape[:2]
        m = min(h, w)
        y, x = (h - m) // 2, (w - m) // 2
        write_image(Path(workdir) / name, cv2.resize(im[y:y + m, x:x + m], (size, size), interpolation=cv2.INTER_AREA))
        out.append(Path(workdir) / name)
    return tuple(out)


def commands(workdir, a, b, model=None):
    """Command name -> argument list (``fxlab`` sub-command and options) for the cold benchmark."""
    w = Path(workdir)
    m = ["--model", str(model)] if model else []
    return {
        "landmarks": ["landmarks", str(a), "-o", str(w / "a.json")],
        "fit-landmarks": ["fit-landmarks", "--landmarks", str(w / "a.json"), "--image-size", "512", "512",
                          "--out", str(w / "fit.json")] + m,
        "transfer": ["transfer", str(a), str(b), "-o", str(w / "out.png"), "--quiet"] + m,
        "reconstruct": ["reconstruct", str(a), "--landmarks", str(w / "a.json"), "-o", str(w / "rec"),
                        "--force", "--no-refine"] + m,
    }


def time_command(argv, *, cwd=None, timeout=600):
    """Wall seconds of one ``fxlab`` call in a fresh process (raises FxlabError if it fails)."""
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-c", _RUN] + list(argv), cwd=cwd, capture_output=True, text=True,
                       timeout=timeout)
    dt = time.perf_counter() - t0
    if r.returncode != 0:
        raise FxlabError(f"fxlab {' '.join(argv[:1])} failed (exit {r.returncode}): {r.stderr.strip()[-500:]}")
    return dt


def benchmark_cold(workdir, *, runs=5, source=None, target=None, model=None, names=None, progress=True):
    """Cold wall time of each command, ``runs`` fresh processes each, after one untimed call.

    Parameters
    ----------
    workdir : str or Path, a scratch folder (photos and outputs are written there).
    runs : int >= 1.
    source, target : photos (default: the benchmark's default pair).
    model : model file path, optional.
    names : commands to time (default all of :data:`TARGETS`, in the order landmarks,
        fit-landmarks, transfer, reconstruct; fit-landmarks and reconstruct use the landmarks'
        output).
    progress : tqdm progress bar.

    Returns
    -------
    dict command -> list of ``runs`` wall times in seconds.
    """
    from tqdm.auto import tqdm

    w = Path(workdir)
    w.mkdir(parents=True, exist_ok=True)
    a, b = prepare_photos(w, source, target)
    cmds = commands(w, a, b, model)
    names = list(names or cmds)
    if "landmarks" not in names and any(n in names for n in ("fit-landmarks", "reconstruct")):
        time_command(cmds["landmarks"], cwd=w)  # their input
    out = {}
    bar = tqdm(total=len(names) * (runs + 1), desc="cold CLI", unit="call", disable=not progress)
    try:
        for n in names:
            time_command(cmds[n], cwd=w)  # fills the caches
            bar.update(1)
            out[n] = []
            for _ in range(int(runs)):
                out[n].append(time_command(cmds[n], cwd=w))
                bar.update(1)
    finally:
        bar.close()
    return out


def cold_table(results):
    """Table (the report's format) of cold wall times: median, min - max, the target."""
    rows = []
    for n, vals in results.items():
        med = float(np.median(vals))
        tgt = TARGETS.get(n)
        rows.append([f"fxlab {n}", f"{med:.2f}", f"{min(vals):.2f} - {max(vals):.2f}",
                     "n.a." if tgt is None else f"{tgt:g}", "yes" if tgt and med <= tgt else "no"])
    n_runs = max((len(v) for v in results.values()), default=0)
    return {"columns": ["Command (cold, fresh process)", "median (s)", "min - max (s)", "target (s)", "met"],
            "rows": rows,
            "caption": f"Process start to output written, 512 x 512 photos, median of {n_runs} fresh processes "
                       "each (after one untimed call that fills the model and numba caches)."}
