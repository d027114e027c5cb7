"""Put the facial expression of the SOURCE photo onto the face in the TARGET photo.

Examples::

    fxlab transfer smile.jpg neutral.jpg -o out.png --regions mouth --intensity 0.8 --figure fig.png
    fxlab transfer smile.jpg t1.jpg t2.jpg t3.jpg -o outdir/          (one source, many targets)
    fxlab transfer --pairs pairs.csv -o outdir/ --jobs 2              (many pairs from a list)

One pair: stages and their times are printed as they finish. Several pairs (batch mode): the model
is loaded once, each photo is fitted once, a progress bar runs, and a pair that fails is reported
and skipped; the exit status is the number of failed pairs (at most 100), 0 when all succeeded.
``pairs.csv`` has the columns ``source,target`` and optionally ``output`` (a header line naming
them is optional). Relative photo paths are relative to the CSV file's folder, relative output
names to OUTDIR (``-o``); outputs the CSV does not name are ``<target>_from_<source>.png`` in
OUTDIR. Two rows with the same output are refused before any work, and so is an output that is
one of the pair's photos. With ``--jobs N`` each worker
process limits OpenBLAS and OpenCV to ``cores // N`` threads (one on two cores:
:mod:`fxlab.core.threads`; ``$FXLAB_WORKER_THREADS`` overrides, ``0`` keeps the libraries'
defaults). The summary gives the overall rate, the warm rate (pairs per second from the moment
every process has done its first pair) and the workers' CPU time per warm pair.

Every output is checked before the work, and written atomically: a failed or interrupted run
never leaves a half-written file.
"""
from __future__ import annotations

import csv
import sys
import time
from pathlib import Path

from ..core.errors import InvalidInputError
from ..core.outputs import IMAGE_SUFFIXES, check_output_dir, check_output_file
from ..core.threads import keep_freed_memory, limit_threads, threads_per_worker
from . import MAKE_LANDMARKS, MAX_EXIT
#: what a "no face found" error advises: one pair (fxlab.cli), and a pair of a batch
NO_FACE_ADVICE = f"give that photo's landmarks with --landmarks-source / --landmarks-target L.json ({MAKE_LANDMARKS})"
BATCH_NO_FACE_ADVICE = (f"transfer that pair alone (SOURCE TARGET -o OUT.png) with --landmarks-source / "
                        f"--landmarks-target L.json ({MAKE_LANDMARKS})")


def add_arguments(p):
    p.add_argument("photos", nargs="*", metavar="PHOTO",
                   help="SOURCE TARGET [TARGET ...]: the photo whose expression is transferred, then the "
                        "photo(s) whose face receives it")
    p.add_argument("-o", "--output", required=True,
                   help="output image (one pair), or output folder (several targets, --pairs, or a name "
                        "without a suffix; the relative output names of --pairs go into it)")
    p.add_argument("--pairs", metavar="PAIRS.csv",
                   help="transfer every pair listed in this CSV file (source,target[,output]): photos relative "
                        "to the CSV's folder, outputs relative to -o OUTDIR")
    p.add_argument("--jobs", type=int, default=1, metavar="N",
                   help="batch mode: run N processes, each with cores/N threads (default 1)")
    p.add_argument("--intensity", type=float, default=1.0, help="amount of the source expression (default 1)")
    from ..transfer.options import COMPOSITE_METHODS, MODES, MOUTH_FILLS, REGION_CHOICES, REGION_HELP

    p.add_argument("--regions", nargs="+", choices=REGION_CHOICES, default=None, help=REGION_HELP)
    p.add_argument("--mode", choices=MODES, default="replace",
                   help="replace the target's expression (default) or add the source's change")
    p.add_argument("--refine", action="store_true", help="photometric refinement of both fits")
    p.add_argument("--sparse-only", action="store_true", help="skip the colour/lighting fit")
    p.add_argument("--composite", choices=COMPOSITE_METHODS, default="pyramid",
                   help="blending method (default: Laplacian pyramid)")
    p.add_argument("--mouth-fill", choices=MOUTH_FILLS, default="source",
                   help="fill a newly opened mouth from the source photo (default) or the model")
    p.add_argument("--no-outline", action="store_true",
                   help="do not bound the change by the target's landmark face outline")
    p.add_argument("--face-index", type=int, default=None, metavar="K",
                   help="which face of the target photo (0 = the largest, default)")
    p.add_argument("--source-face-index", type=int, default=None, metavar="K",
                   help="which face of the source photo (0 = the largest, default)")
    p.add_argument("--landmarks-source", metavar="L.json", help="landmarks of the source (JSON or .pts)")
    p.add_argument("--landmarks-target", metavar="L.json", help="landmarks of the target (JSON or .pts)")
    p.add_argument("--model", metavar="PATH", help="face model file (default: ICT-FaceKit light)")
    p.add_argument("--figure", metavar="FIG.png", help="also write a figure: source, target, output, meshes")
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")


def options(args):
    """The transfer options (:class:`fxlab.transfer.pipeline.BatchWorker`'s ``options``) of parsed arguments."""
    return dict(intensity=args.intensity, regions=args.regions, mode=args.mode, refine=args.refine,
                dense=not args.sparse_only, composite_method=args.composite, mouth_fill=args.mouth_fill,
                use_outline=not args.no_outline)


def _check_common(args):
    from ..transfer.options import check_options

    check_options(intensity=args.intensity, regions=args.regions, mode=args.mode,
                  composite_method=args.composite, mouth_fill=args.mouth_fill)
    for name in ("face_index", "source_face_index"):
        k = getattr(args, name)
        if k is not None and k < 0:
            raise InvalidInputError(f"--{name.replace('_', '-')} must be >= 0, got {k}")
    if args.jobs < 1:
        raise InvalidInputError(f"--jobs must be at least 1, got {args.jobs}")
    if args.model is not None and not Path(args.model).is_file():
        from ..model import resolve_model_path
        resolve_model_path(args.model)  # raises ModelFileError with the how-to


def run(args):
    _check_common(args)
    if args.pairs is None and len(args.photos) < 2:
        raise InvalidInputError("give SOURCE TARGET [TARGET ...] photos, or --pairs PAIRS.csv")
    if args.pairs is not None and args.photos:
        raise InvalidInputError("give either photos or --pairs, not both")
    out = Path(args.output)
    single = args.pairs is None and len(args.photos) == 2 and out.suffix != "" and not out.is_dir()
    if single:
        return _run_single(args)
    for opt in ("figure", "landmarks_source", "landmarks_target"):
        if getattr(args, opt):
            raise InvalidInputError(f"--{opt.replace('_', '-')} works with one pair only (SOURCE TARGET -o OUT.png)")
    return _run_batch(args)


# -- one pair ---------------------------------------------------------------------------------
def _run_single(args):
    if args.jobs != 1:
        raise InvalidInputError("--jobs is for batches (several targets or --pairs)")
    out = check_output_file(args.output, "image", option="-o")
    inputs = (("source", args.photos[0]), ("target", args.photos[1]))
    check_not_an_input(out, inputs)
    if args.figure:
        fig_path = check_output_file(args.figure, "image", option="--figure")
        if fig_path.resolve() == out.resolve():
            raise InvalidInputError("--figure and -o name the same file")
        check_not_an_input(fig_path, inputs, option="--figure")
    from ..core.images import read_image, write_image
    from ..landmarks import read_landmarks

    log = (lambda *a: None) if args.quiet else (lambda *a: print(*a, flush=True))
    t_start = time.perf_counter()
    # photos and landmark files are checked before the fitting stack is imported and the model loaded
    given = {}
    for who, path, lm in (("source", args.photos[0], args.landmarks_source),
                          ("target", args.photos[1], args.landmarks_target)):
        img = read_image(path)
        res = None
        if lm is not None:
            res = read_landmarks(lm, image_size=(img.shape[1], img.shape[0]), image_name=f"the {who} photo {path}",
                                 scheme="ibug68")
        given[who] = (img, res)
    from ..transfer.pipeline import (STAGE_LABELS, check_model, in_target_mode, load_photo, prepare_photo,
                                      transfer_photos)

    src, lm_src = load_photo(*given["source"], what="source")
    tgt, lm_tgt = load_photo(*given["target"], what="target")
    t0 = time.perf_counter()
    model = check_model(args.model)
    log(f"model: {model.name} ({(time.perf_counter() - t0) * 1e3:.0f} ms)")
    opts = options(args)
    photos = {}
    for who, img, lm, face in (("source", src, lm_src, args.source_face_index),
                               ("target", tgt, lm_tgt, args.face_index)):
        ph = prepare_photo(model, img, lm, what=who, face_index=face, dense=opts["dense"],
                           refine=opts["refine"])
        if ph.n_faces > 1:
            opt = "--face-index" if who == "target" else "--source-face-index"
            log(f"{who} photo holds {ph.n_faces} faces; using face {ph.detection.face_index} "
                f"({'the largest' if ph.detection.face_index == 0 else 'as asked'}); choose another with {opt}")
        for k in ("landmarks", "camera", "shape_expression", "colour"):
            log(f"  {STAGE_LABELS[k]} ({who}): {ph.timings_ms.get(k, 0.0):.0f} ms")
        photos[who] = ph
    res = transfer_photos(model, photos["source"], photos["target"], t_start=t_start,
                          **{k: v for k, v in opts.items() if k not in ("refine", "dense")})
    log(f"  {STAGE_LABELS['render_composite']}: {res.timings_ms['render_composite']:.0f} ms")
    write_image(out, in_target_mode(res.image, tgt))
    log(f"wrote {out} ({res.image.shape[1]}x{res.image.shape[0]})")
    if args.figure:
        from ..viz.figures import transfer_figure
        write_image(fig_path, transfer_figure(model, src, tgt, res))
        log(f"wrote {fig_path}")
    log(res.timing_table())
    return 0


# -- batches ----------------------------------------------------------------------------------
def read_pairs(path, output_dir=None):
    """``[(source, target, output or None), ...]`` from a pairs CSV file (see the module docstring).

    Photos are relative to the CSV file's folder; a relative output name is relative to
    ``output_dir`` when given (``-o DIR``), else to the CSV file's folder. Two rows naming the
    same output are refused (the message gives their line numbers).
    """
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise InvalidInputError(f"--pairs: file not found: {path}") from None
    except (OSError, UnicodeDecodeError) as e:
        raise InvalidInputError(f"--pairs: cannot read {path}: {e}") from None
    rows = [(n, r) for n, line in enumerate(text.splitlines(), 1) for r in csv.reader([line])
            if r and any(c.strip() for c in r) and not r[0].lstrip().startswith("#")]
    if rows and [c.strip().lower() for c in rows[0][1][:2]] == ["source", "target"]:
        rows = rows[1:]
    if not rows:
        raise InvalidInputError(f"--pairs: {path} lists no pairs (expected lines 'source,target[,output]')")
    base = path.parent
    out_base = base if output_dir is None else Path(output_dir)
    pairs, first_line = [], {}
    for n, r in rows:
        r = [c.strip() for c in r]
        if len(r) < 2 or len(r) > 3 or not r[0] or not r[1]:
            raise InvalidInputError(f"--pairs: {path} line {n}: expected 'source,target[,output]', got {','.join(r)!r}")
        src, tgt = (base / r[0], base / r[1])
        outp = (out_base / r[2]) if len(r) == 3 and r[2] else None
        if outp is not None:
            key = outp.resolve()
            if key in first_line:
                raise InvalidInputError(f"--pairs: {path} lines {first_line[key]} and {n} both write {outp}; "
                                        "give each pair its own output")
            first_line[key] = n
        pairs.append((src, tgt, outp))
    return pairs


def _batch_outputs(pairs, outdir):
    """Output path of each pair (unique; ``<target>_from_<source>.png`` unless given)."""
    used = {Path(o).resolve() for _, _, o in pairs if o is not None}
    outs = []
    for src, tgt, o in pairs:
        if o is None:
            stem = f"{Path(tgt).stem}_from_{Path(src).stem}"
            o = outdir / f"{stem}.png"
            k = 2
            while o.resolve() in used:
                o = outdir / f"{stem}_{k}.png"
                k += 1
            used.add(o.resolve())
        outs.append(o)
    return outs


def check_not_an_input(out, inputs, option="-o"):
    """Refuse an output path that is one of the input photos (it would be overwritten)."""
    r = Path(out).resolve()
    for who, p in inputs:
        if Path(p).resolve() == r:
            raise InvalidInputError(f"{option} {out} is the {who} photo; the output would overwrite it, "
                                    "choose another file name")


class _Worker:
    """The batch state of this process (a :class:`fxlab.transfer.pipeline.BatchWorker`)."""

    state = None
    threads = None


def _init_worker(model_path, opts, faces, threads):
    import signal
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C
    # one worker per core: its own second thread would only compete with the other worker
    # (fxlab.core.threads); the limit holds for the worker's life
    _Worker.threads = limit_threads(threads)
    _Worker.threads.__enter__()
    keep_freed_memory()  # a worker's pairs reuse the same working memory (fxlab.core.threads)
    from ..transfer.pipeline import BatchWorker
    _Worker.state = BatchWorker(model_path, opts, faces, no_face_advice=BATCH_NO_FACE_ADVICE)


def _do(job):
    return _Worker.state.run(*job)


def _do_chunk(chunk):
    return [_Worker.state.run(*job) for job in chunk]


def chunks(jobs, workers, largest=4):
    """The jobs in consecutive chunks for ``workers`` processes, smaller towards the end.

    Consecutive pairs often share photos, and a worker fits each photo once: chunks of up to
    ``largest`` pairs keep them together. Each chunk is about a quarter of the remaining jobs'
    share per worker, so the last chunks hold one pair and no worker idles through the others'
    last long chunk (guided scheduling).

    Returns
    -------
    list of lists, the jobs in order.
    """
    out, i, n = [], 0, len(jobs)
    while i < n:
        size = max(1, min(int(largest), (n - i) // (4 * max(1, int(workers)))))
        out.append(list(jobs[i:i + size]))
        i += size
    return out


def _run_batch(args):
    if Path(args.output).suffix.lower() in IMAGE_SUFFIXES and not Path(args.output).is_dir():
        raise InvalidInputError(f"-o {args.output}: several pairs need an output folder, not an image file")
    outdir = check_output_dir(args.output, option="-o")
    if args.pairs is not None:
        pairs = read_pairs(args.pairs, output_dir=outdir)
    else:
        src = Path(args.photos[0])
        pairs = [(src, Path(t), None) for t in args.photos[1:]]
    outs = _batch_outputs(pairs, outdir)
    for k, ((s, t, _), o) in enumerate(zip(pairs, outs), 1):
        check_output_file(o, "image", option=f"pair {k}'s output")
        check_not_an_input(o, (("source", s), ("target", t)), option=f"pair {k}'s output")
    jobs = [(k, s, t, o) for k, ((s, t, _), o) in enumerate(zip(pairs, outs))]
    opts = options(args)
    faces = {"source": args.source_face_index, "target": args.face_index}
    quiet = args.quiet
    # the fitting stack: only once the arguments are good
    from ..transfer.pipeline import BatchWorker, check_model

    model = check_model(args.model)  # a bad model fails the whole batch at once
    n_jobs = min(args.jobs, len(jobs))
    created = not outdir.exists()  # removed again when this run writes nothing into it
    outdir.mkdir(parents=True, exist_ok=True)
    from tqdm import tqdm

    failed, t0 = [], time.perf_counter()
    seen, t_ready, n_after = set(), None, 0  # steady rate: the pairs after every worker's first one
    cpu_after = 0.0  # the workers' CPU seconds (all their threads) for those pairs
    bar = tqdm(total=len(jobs), unit="pair", file=sys.stderr, disable=quiet, dynamic_ncols=True)
    report = (lambda msg: bar.write(msg, file=sys.stderr))

    def done(r):
        nonlocal t_ready, n_after, cpu_after
        k, err, note, _, pid, cpu = r
        if t_ready is not None:
            n_after += 1
            cpu_after += cpu
        seen.add(pid)
        if t_ready is None and len(seen) == n_jobs:
            t_ready = time.perf_counter()
        s, t = jobs[k][1], jobs[k][2]
        if err is not None:
            failed.append(k)
            report(f"fxlab transfer: pair {k + 1} ({s} -> {t}): error: {err}")
        elif note and not quiet:
            report(f"pair {k + 1} ({s} -> {t}): {note}")
        bar.update(1)

    try:
        if n_jobs == 1:
            keep_freed_memory()
            _Worker.state = BatchWorker(model, opts, faces, no_face_advice=BATCH_NO_FACE_ADVICE)
            for j in jobs:
                done(_do(j))
        else:
            import multiprocessing as mp
            # fresh worker processes (not forks): a fork of a process whose ONNX or BLAS thread
            # pools are running can hang; each worker imports fxlab and maps the cached model once
            ctx = mp.get_context("spawn")
            model_arg = args.model
            init = (model_arg, opts, faces, threads_per_worker(n_jobs))
            with ctx.Pool(n_jobs, initializer=_init_worker, initargs=init) as pool:
                # consecutive pairs share photos: small chunks keep fits reused (see chunks)
                for rs in pool.imap_unordered(_do_chunk, chunks(jobs, n_jobs)):
                    for r in rs:
                        done(r)
    finally:
        bar.close()
        if created and outdir.is_dir() and not any(outdir.iterdir()):
            outdir.rmdir()
    t_end = time.perf_counter()
    dt = t_end - t0
    n_ok = len(jobs) - len(failed)
    if not quiet:
        steady = ""
        if t_ready is not None and n_after > 0 and t_end > t_ready:
            steady = (f"; {n_after / (t_end - t_ready):.2f} pairs/s warm, once every process had done "
                      f"its first pair (after {t_ready - t0:.1f} s), {cpu_after / n_after * 1e3:.0f} ms CPU per pair")
        bad = set(failed)
        dirs = sorted({str(Path(j[3]).parent) for j in jobs if j[0] not in bad})
        where = dirs[0] if len(dirs) == 1 else f"{len(dirs)} folders ({', '.join(dirs[:3])}{', ...' if len(dirs) > 3 else ''})"
        print(f"{n_ok} of {len(jobs)} pairs written{f' to {where}' if dirs else ''}, {len(failed)} failed "
              f"({dt:.1f} s, {len(jobs) / max(dt, 1e-9):.2f} pairs/s, {n_jobs} process{'es' if n_jobs > 1 else ''}"
              f"{steady})")
    return min(len(failed), MAX_EXIT)


if __name__ == "__main__":  # pragma: no cover
    from . import main
    sys.exit(main(["transfer"] + sys.argv[1:]))


def __getattr__(name):
    # the figure moved to fxlab.viz.figures; old imports keep working
    if name == "transfer_figure":
        from ..viz.figures import transfer_figure
        return transfer_figure
    raise AttributeError(name)
