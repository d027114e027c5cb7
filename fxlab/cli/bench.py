"""Run the benchmark report: the seed's Table 1 beside fxlab's, and accuracy on synthetic faces.

Examples:
  fxlab bench                                   # default real pair + a small generated synthetic set
  fxlab bench --out report/ --runs 5            # Markdown, CSV and PNG report in report/
  fxlab bench --no-accuracy --cold-runs 5       # warm per-stage table and cold command-line times
  fxlab bench --no-accuracy --cold-runs 0 --eos # warm per-stage table and the sparse fit against eos
  fxlab bench --source smile.jpg --target me.jpg --no-accuracy
  fxlab bench --synthetic synth/ --limit 100 --jobs 8 --no-speed
  fxlab bench --synthetic /shared/synth --scheduler dask --dask-address tcp://HEAD:8786

A synthetic set is made with `python -m data_synth generate --n 200 --pairs --out synth/`; without
--synthetic a small one (--n-synthetic faces, --size pixels) is generated into OUT/synthetic (or a
temporary folder). On a cluster, every Dask worker needs fxlab installed and the data set at the
same path (see the docs' benchmark page).
"""
from __future__ import annotations

import argparse
import os
import tempfile
from pathlib import Path

from ..core.errors import InvalidInputError
from ..core.outputs import check_output_dir


def add_arguments(p):
    p.formatter_class = argparse.RawDescriptionHelpFormatter
    p.epilog = __doc__.split("\n", 2)[2].strip()
    g = p.add_argument_group("speed (Table 1, on a real photo pair)")
    g.add_argument("--source", metavar="PHOTO", help="photo whose expression is transferred "
                   "(default ../shared/photos/deca_exp_6.jpg)")
    g.add_argument("--target", metavar="PHOTO", help="photo that receives it (default ../shared/photos/d3d_000055.jpg)")
    g.add_argument("--runs", type=int, default=3, help="timed runs, the table shows their median (default 3)")
    g.add_argument("--no-speed", action="store_true", help="skip the speed benchmarks (warm and cold)")
    g.add_argument("--eos", action="store_true",
                   help="also fit the same synthetic faces with fxlab and eos (eos-py, optional), on 68 and on "
                        "478 landmarks, and compare speed and accuracy")
    g.add_argument("--eos-faces", type=int, default=20, metavar="N",
                   help="synthetic faces per landmark scheme for --eos (default 20)")
    g.add_argument("--cold-runs", type=int, default=5, metavar="N",
                   help="cold command-line wall time: N fresh processes per command, median (default 5; 0 skips)")
    a = p.add_argument_group("accuracy (synthetic faces with ground truth)")
    a.add_argument("--synthetic", metavar="DIR", help="a data_synth dataset (default: generate a small one)")
    a.add_argument("--n-synthetic", type=int, default=6, metavar="N",
                   help="faces to generate when --synthetic is not given (default 6: 3 transfer pairs)")
    a.add_argument("--size", type=int, default=256, help="image size of a generated set (default 256)")
    a.add_argument("--seed", type=int, default=0, help="seed of a generated set (default 0)")
    a.add_argument("--limit", type=int, metavar="N", help="evaluate at most N faces and N pairs")
    a.add_argument("--landmarks", choices=("truth", "detect"), default="truth",
                   help="fit the synthetic faces to the true landmarks (default) or to the detector's")
    a.add_argument("--no-accuracy", action="store_true", help="skip the accuracy benchmark")
    s = p.add_argument_group("parallel and distributed evaluation")
    s.add_argument("--jobs", type=int, default=None, metavar="N",
                   help=f"worker processes (default: all {os.cpu_count()} cores)")
    s.add_argument("--scheduler", choices=("process", "dask", "serial"), default="process",
                   help="process pool (default), a Dask cluster, or one process")
    s.add_argument("--dask-address", metavar="tcp://HOST:8786",
                   help="Dask scheduler to use (default with --scheduler dask: a local cluster)")
    p.add_argument("--refine", action="store_true", help="photometric refinement in every fit (slower)")
    p.add_argument("--model", metavar="PATH", help="face model file (default: ICT-FaceKit Light)")
    p.add_argument("--out", metavar="DIR", help="write report.md, *.csv, *.png and results.json here")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")


def _check(args):
    if args.runs < 1:
        raise InvalidInputError(f"--runs must be at least 1, got {args.runs}")
    if args.cold_runs < 0:
        raise InvalidInputError(f"--cold-runs must be >= 0, got {args.cold_runs}")
    if args.jobs is not None and args.jobs < 1:
        raise InvalidInputError(f"--jobs must be at least 1, got {args.jobs}")
    if args.n_synthetic < 2:
        raise InvalidInputError(f"--n-synthetic must be at least 2 (one pair), got {args.n_synthetic}")
    if args.size < 64:
        raise InvalidInputError(f"--size must be at least 64 pixels, got {args.size}")
    if args.limit is not None and args.limit < 1:
        raise InvalidInputError(f"--limit must be at least 1, got {args.limit}")
    if (args.source is None) != (args.target is None):
        raise InvalidInputError("give both --source and --target, or neither (default pair)")
    for name in ("source", "target"):
        v = getattr(args, name)
        if v is not None and not Path(v).is_file():
            raise InvalidInputError(f"--{name} {v}: no such file")
    if args.synthetic is not None and not Path(args.synthetic).is_dir():
        raise InvalidInputError(f"--synthetic {args.synthetic}: no such folder; make one with "
                                f"python -m data_synth generate --pairs --out {args.synthetic}")
    if args.dask_address and args.scheduler != "dask":
        args.scheduler = "dask"
    if args.no_speed and args.no_accuracy:
        raise InvalidInputError("--no-speed and --no-accuracy together leave nothing to do")
    if args.eos:
        if args.no_speed:
            raise InvalidInputError("--eos is part of the speed benchmarks: drop --no-speed")
        if args.eos_faces < 1:
            raise InvalidInputError(f"--eos-faces must be at least 1, got {args.eos_faces}")
        from ..bench.peer_eos import require_eos
        require_eos()  # before the long runs, not after them
    if args.out is not None:
        check_output_dir(args.out, option="--out")


def make_synthetic(out, n, size, seed, *, model=None, progress=True):
    """Generate a small synthetic set with transfer pairs (``data_synth``) into ``out``; returns ``out``."""
    from data_synth.dataset import generate
    generate(out, n, seed, size, pairs=True, model_path=model, progress=progress)
    return Path(out)


def run(args):
    from ..bench import accuracy, report, speed

    _check(args)
    progress = not args.no_progress
    out = Path(args.out) if args.out else None
    timings = metrics = cold = None
    extra = {"cores": os.cpu_count(), "refine": bool(args.refine), "scheduler": args.scheduler,
             "jobs": args.jobs or os.cpu_count()}
    from ..model import load_model

    model = None
    if args.model or args.eos:  # --eos fits with the speed run's model: load it once for both
        model = load_model(args.model)
    if not args.no_speed:
        sp = speed.benchmark_speed(args.source, args.target, runs=args.runs, model=model, refine=args.refine,
                                   progress=progress)
        timings = sp["runs"]
        extra.update(source=sp["source"], target=sp["target"], warmup=sp["warmup"])
        print(report.to_text(report.speed_table(timings)))
        print()
        if args.eos:
            from ..bench import peer_eos
            cmp = peer_eos.run_peer_benchmark(model, n_faces=args.eos_faces)
            extra["eos"] = cmp
            print(report.to_text(peer_eos.peer_table(cmp)))
            print()
        if args.cold_runs:
            from ..bench import cold as cold_bench
            with tempfile.TemporaryDirectory(prefix="fxlab-cold-") as tmpd:
                cold = cold_bench.benchmark_cold(tmpd, runs=args.cold_runs, source=args.source, target=args.target,
                                                 model=args.model, progress=progress)
            extra["cold_cli_s"] = cold
            print(report.to_text(cold_bench.cold_table(cold)))
            print()
        if out is not None:
            from ..core.images import read_image, write_image
            write_image(out / "transfer_result.png", sp["result"].image)
            report.plot_transfer(read_image(sp["source"]), read_image(sp["target"]), sp["result"].image,
                                 out / "transfer_figure.png")
    if not args.no_accuracy:
        tmp = None
        root = args.synthetic
        if root is None:
            if out is not None:
                root = out / "synthetic"
            else:
                tmp = tempfile.TemporaryDirectory(prefix="fxlab-bench-")
                root = tmp.name
            if (Path(root) / "manifest.json").is_file():
                print(f"using the synthetic set already in {root} (delete it to generate a new one)")
            else:
                make_synthetic(root, args.n_synthetic, args.size, args.seed, model=args.model, progress=progress)
        try:
            settings = {"model": args.model, "refine": bool(args.refine), "landmarks": args.landmarks}
            metrics = accuracy.evaluate_set(root, settings, limit=args.limit, scheduler=args.scheduler,
                                            jobs=args.jobs, address=args.dask_address, progress=progress)
        finally:
            if tmp is not None:
                tmp.cleanup()
        extra.update(synthetic=str(root) if tmp is None else "(temporary)", accuracy_settings=settings)
        print(report.to_text(report.accuracy_table(metrics)))
        failed = [m for m in metrics if "error" in m]
        for m in failed[:5]:
            print(f"  failed: {m['item']}: {m['error']}")
    if out is not None:
        paths = report.write_report(out, timings=timings, metrics=metrics, extra=extra, cold=cold)
        print(f"\nreport written to {paths['report_md']}")
    return 0
