"""Compiled kernels on disk: numba's JIT cache folder, and the ahead-of-time compiled kernel library.

Every module with ``@njit(cache=True)`` kernels calls :func:`configure_numba_cache` before it
imports numba, so that ``cache=True`` never tries to write next to an installed package.

The kernels of the camera, the sparse fit, the box-constrained QP and the rasteriser
(:data:`AOT_SOURCES`) are also built ahead of time into one extension module (numba's ``pycc``):
loading it takes about a millisecond, while importing numba and starting its JIT for the first
call of a cached kernel took 0.6 s of CPU, most of a cold ``fxlab fit-landmarks`` and a third of a
cold ``fxlab transfer``. The kernel modules get their functions from
:func:`compile_kernels`, which takes them from that library when it was built from the current
source files, and compiles them with numba's JIT otherwise; both are compiled from the same
Python source, so there is one implementation of each formula. The library lives in fxlab's cache
folder (``aot/``), named ``fxlab_kernels_<source key>_<cpu key>``: the source key hashes the kernel
sources and the Python, NumPy and platform versions (:func:`aot_key`), so a changed kernel never
runs stale compiled code: it falls back to the JIT until :func:`build_aot` runs again
(``python -m fxlab.core.numba_cache build``, which ``scripts/install.sh`` calls; about a minute).

The library is compiled, as numba's JIT compiles, for the host CPU's LLVM name and feature string
(numba's ``get_host_cpu_features``, ``NUMBA_CPU_NAME`` / ``NUMBA_CPU_FEATURES`` honoured; generic
code where the feature string is empty). Computing those needs llvmlite, which the cold path does
not import, so the file name carries a cheap CPU identity instead (:func:`cpu_key`): the CPU's
vendor, family and model and its instruction-set flags from ``/proc/cpuinfo``, filtered to
:data:`ISA_FLAGS` (flags such as ``md_clear`` or ``arch_capabilities`` change with microcode and
virtual machines, not with the code the CPU runs), and the numba CPU variables. The LLVM name and
features a library was built with are written beside it (``.cpu``). A build removes only the
older libraries of its own CPU key, so a cache folder shared by several CPUs keeps one library
for each. ``FXLAB_AOT=0`` in the environment forces the JIT. The library's functions take only
their exported argument types (C-contiguous arrays of the listed dtypes), so the Python wrappers
around the kernels convert their inputs.
"""
from __future__ import annotations

import functools
import hashlib
import importlib.machinery
import importlib.util
import os
import sys
import sysconfig
import types
from pathlib import Path

from .cache import cache_dir

#: The kernel source files (relative to the ``fxlab`` package) compiled into the AOT library, in
#: the order their modules are imported by :func:`build_aot`.
AOT_SOURCES = ("camera/kernels.py", "fitting/solver.py", "fitting/sparse.py", "fitting/contour.py", "render/raster.py")
#: Environment variable: ``0`` disables the AOT library (numba's JIT compiles every kernel).
AOT_ENV = "FXLAB_AOT"

_PACKAGE = Path(__file__).resolve().parents[1]
#: module name -> {kernel name: (python function, signature or None, njit options)}
_REGISTRY: dict = {}


def configure_numba_cache() -> str:
    """Point numba's on-disk cache at a writable user folder unless the user chose one.

    Uses ``$NUMBA_CACHE_DIR`` when set; otherwise ``numba/`` in fxlab's cache folder
    (:func:`fxlab.core.cache.cache_dir`: ``$FXLAB_CACHE``, ``$XDG_CACHE_HOME/fxlab`` or
    ``~/.cache/fxlab``, else a per-user folder in the temporary directory, e.g. a read-only home in CI).

    Returns
    -------
    str
        The cache folder in use ("" when none is writable: numba then compiles in memory).
    """
    chosen = os.environ.get("NUMBA_CACHE_DIR")
    if not chosen:
        try:
            d = cache_dir("numba")
        except RuntimeError:  # no home directory
            d = None
        if d is not None:
            chosen = str(d)
            os.environ["NUMBA_CACHE_DIR"] = chosen
    if chosen and "numba" in sys.modules:  # numba already imported: its config read the env earlier
        sys.modules["numba"].config.CACHE_DIR = chosen
    return chosen or ""


# -- the ahead-of-time compiled library ------------------------------------------------------------
#: x86 instruction-set flags of ``/proc/cpuinfo`` that select what LLVM may emit (the CPU key
#: ignores the other flags: mitigations, virtualisation and power-management bits). Other
#: architectures' ``Features`` lines list instruction-set extensions only and are used whole.
ISA_FLAGS = frozenset("""
    cx8 cmov mmx fxsr sse sse2 pni ssse3 sse4_1 sse4_2 sse4a cx16 popcnt movbe abm lahf_lm
    pclmulqdq aes sha_ni xsave xsaveopt xsavec xsaves avx avx2 fma fma4 xop f16c bmi1 bmi2 adx
    rdrand rdseed 3dnowprefetch clflushopt clwb fsgsbase lm rdpid gfni vaes vpclmulqdq
    avx512f avx512dq avx512cd avx512bw avx512vl avx512ifma avx512vbmi avx512_vbmi2 avx512_vnni
    avx512_bitalg avx512_vpopcntdq avx512_bf16 avx512_fp16 avx512er avx512pf avx_vnni
    avx_vnni_int8 avx_ifma avx_ne_convert amx_bf16 amx_tile amx_int8 amx_fp16 movdiri
    movdir64b cldemote serialize waitpkg ptwrite
""".split())
#: numba's variables that change the CPU it compiles for.
_NUMBA_CPU_ENV = ("NUMBA_CPU_NAME", "NUMBA_CPU_FEATURES", "NUMBA_ENABLE_AVX")


@functools.cache
def host_cpu_id():
    """The CPU's identity as the kernel reports it (Linux's ``/proc/cpuinfo``, first processor):
    vendor, family, model and instruction-set flags (x86 flags filtered to :data:`ISA_FLAGS`), or
    None where that is not readable.

    Returns
    -------
    str or None
    """
    try:
        text = Path("/proc/cpuinfo").read_text(errors="replace")
    except OSError:
        return None
    return _cpu_identity(text)


def _cpu_identity(cpuinfo):
    """:func:`host_cpu_id` of the text of a ``/proc/cpuinfo``."""
    fields = {}
    for line in cpuinfo.splitlines():
        if not line.strip():
            break  # the first processor's block
        k, _, v = line.partition(":")
        fields[k.strip()] = v.strip()
    if fields.get("flags"):
        flags = sorted(f for f in fields["flags"].split() if f in ISA_FLAGS)
        ident = ("vendor_id", "cpu family", "model")
    elif fields.get("Features"):
        flags = sorted(fields["Features"].split())
        ident = ("CPU implementer", "CPU architecture", "CPU variant", "CPU part")
    else:
        return None
    return "|".join([fields.get(k, "") for k in ident] + [" ".join(flags)])


def cpu_key():
    """Hex key (8 characters) of the CPU the AOT library is built for: :func:`host_cpu_id` and
    numba's CPU variables (``NUMBA_CPU_NAME``, ``NUMBA_CPU_FEATURES``, ``NUMBA_ENABLE_AVX``);
    ``"generic"`` where the CPU is not identified (the library then holds generic code)."""
    cpu = host_cpu_id()
    if cpu is None:
        return "generic"
    env = "|".join(os.environ.get(k, "") for k in _NUMBA_CPU_ENV)
    return hashlib.sha256(f"{cpu}|{env}".encode()).hexdigest()[:8]


def aot_key():
    """Hex key (16 characters) of the AOT library for the current kernel sources, Python, NumPy
    and platform (the CPU is the file name's other part, :func:`cpu_key`)."""
    import numpy

    h = hashlib.sha256()
    for rel in AOT_SOURCES + ("core/numba_cache.py",):
        h.update(rel.encode())
        h.update((_PACKAGE / rel).read_bytes())
    h.update(f"{sys.version}|{numpy.__version__}|{sysconfig.get_platform()}".encode())
    return h.hexdigest()[:16]


def _target_host_cpu(cc):
    """Compile ``cc`` (a numba.pycc CC) for the CPU numba's JIT compiles for: its LLVM name and
    feature string (numba's ``get_host_cpu_features``, or ``NUMBA_CPU_NAME`` /
    ``NUMBA_CPU_FEATURES`` when set). pycc's default is the generic model, and its ``"host"``
    model alone would assume every feature of the CPU model, some of which a virtual machine may
    hide. Left generic where the CPU is not identified, the feature string is empty or numba's
    code generator lacks the hook used.

    Returns
    -------
    str : "<cpu name> <features>" compiled for, or "generic".
    """
    if cpu_key() == "generic":
        return "generic"
    try:
        import llvmlite.binding as llb
        from numba.core import config
        from numba.core.codegen import AOTCPUCodegen, get_host_cpu_features
    except ImportError:
        return "generic"
    if not hasattr(AOTCPUCodegen, "_customize_tm_features"):
        return "generic"
    features = config.CPU_FEATURES if config.CPU_FEATURES is not None else get_host_cpu_features()
    if not features:
        return "generic"
    AOTCPUCodegen._customize_tm_features = lambda self: features
    cc.target_cpu = config.CPU_NAME or llb.get_host_cpu_name()
    return f"{cc.target_cpu} {features}"


def aot_path(key=None):
    """Path of the AOT library file for source key ``key`` (default :func:`aot_key`) and this CPU
    (:func:`cpu_key`), or None without a cache folder."""
    d = cache_dir("aot")
    if d is None:
        return None
    suffix = importlib.machinery.EXTENSION_SUFFIXES[0]
    return d / f"fxlab_kernels_{key or aot_key()}_{cpu_key()}{suffix}"


@functools.cache
def aot_library():
    """The AOT-compiled kernel module built from the current sources, or None (not built, or disabled).

    Returns
    -------
    module or None
    """
    if os.environ.get(AOT_ENV, "1").strip() == "0":
        return None
    try:
        path = aot_path()
    except OSError:
        return None
    if path is None or not path.is_file():
        return None
    name = path.name.split(".")[0]
    try:
        loader = importlib.machinery.ExtensionFileLoader(name, str(path))
        spec = importlib.util.spec_from_file_location(name, str(path), loader=loader)
        mod = importlib.util.module_from_spec(spec)
        loader.exec_module(mod)
    except (ImportError, OSError):  # damaged or built for another platform: the JIT takes over
        return None
    return mod


def _export_name(module, name):
    return f"{module.rsplit('.', 1)[-1]}__{name.lstrip('_')}"


def compile_kernels(module, specs):
    """The compiled kernels of a module: from the AOT library when it is current, else numba's JIT.

    Parameters
    ----------
    module : str
        The calling module's ``__name__`` (it must be listed in :data:`AOT_SOURCES`).
    specs : dict
        Kernel name -> ``(python function, signature, njit options)``. ``signature`` is a numba
        signature string (its arrays C-contiguous, ``f8[::1]``) for a kernel called from Python,
        which the AOT library exports; None for a helper only called from other kernels, which
        needs no export. One function may be listed under several names, one per signature (the
        library's functions accept only their own argument types; the JIT gives them one dispatcher). Kernels refer to each other by these names (module globals), so the
        caller binds every returned name at module level.

    Returns
    -------
    types.SimpleNamespace of the kernels. With the AOT library loaded, exported kernels are its
    functions and helpers their plain Python functions (still correct, called from Python, slow);
    without it every kernel is a numba dispatcher (``cache=True, nogil=True`` plus its options).
    """
    _REGISTRY[module] = dict(specs)
    lib = aot_library()
    out = {}
    if lib is not None:
        for name, (func, sig, _opts) in specs.items():
            out[name] = getattr(lib, _export_name(module, name), None) if sig is not None else func
        if all(v is not None for v in out.values()):
            return types.SimpleNamespace(**out)
        out = {}
    first = next(iter(specs.values()))[0]
    notice_compiling(module, configure_numba_cache(), getattr(getattr(first, "__code__", None), "co_filename", None))
    from numba import njit

    jitted = {}  # one dispatcher per function: names that export one function for several signatures share it
    for name, (func, _sig, opts) in specs.items():
        key = (func, repr(sorted((k, sorted(v) if isinstance(v, set) else v) for k, v in opts.items())))
        if key not in jitted:
            jitted[key] = njit(cache=True, nogil=True, **opts)(func)
        out[name] = jitted[key]
    return types.SimpleNamespace(**out)


#: Set in the environment once :func:`notice_compiling` has spoken (worker processes inherit it).
NOTICE_ENV = "FXLAB_KERNEL_NOTICE_SHOWN"
NOTICE = ("fxlab: compiling fxlab's kernels for this CPU (first run, about 20-40 s); later runs load them "
          "(build them ahead with: python3 -m fxlab.core.numba_cache build)")


@functools.lru_cache(maxsize=4)
def _jit_index_files(jit_cache):
    """Numba's index files (``.nbi``) in its cache folder ``jit_cache``: file-name stem (the
    kernel module's file name) -> their paths. One listing per process: with ``$NUMBA_CACHE_DIR``
    set, numba keeps them one folder deep (a folder per source folder)."""
    files = {}
    try:
        with os.scandir(jit_cache) as top:
            folders = [e.path for e in top if e.is_dir()]
    except OSError:
        return files
    for folder in folders:
        try:
            with os.scandir(folder) as it:
                for e in it:
                    if e.name.endswith(".nbi"):
                        files.setdefault(e.name.split(".", 1)[0], []).append(e.path)
        except OSError:
            continue
    return files


def _written_since(paths, t):
    """Whether one of the files ``paths`` was modified at or after time ``t`` (s)."""
    for p in paths:
        try:
            if os.stat(p).st_mtime >= t:
                return True
        except OSError:
            continue
    return False


def notice_compiling(module, jit_cache, source=None):
    """Say on stderr (one line, once) that the kernels are about to be compiled: no AOT library,
    and numba's cache folder ``jit_cache`` holds no index file (``.nbi``) of ``module`` written
    since its ``source`` file (path; None: any) last changed, so the first calls wait for the JIT."""
    if os.environ.get(NOTICE_ENV):
        return
    stem = module.rsplit(".", 1)[-1]
    if jit_cache:
        try:
            changed = os.stat(source).st_mtime if source else 0.0
        except OSError:
            changed = 0.0
        # numba rewrites a module's index when it recompiles a changed source
        if _written_since(_jit_index_files(jit_cache).get(stem, ()), changed):
            return
    os.environ[NOTICE_ENV] = "1"
    print(NOTICE, file=sys.stderr, flush=True)


def build_aot(*, quiet=False):
    """Build the AOT kernel library for the current sources into fxlab's cache folder.

    Runs in a child process with the JIT forced (``FXLAB_AOT=0``), so that the kernel modules
    are compiled from their Python source whatever this process has loaded. Needs a C compiler
    and numba's ``pycc``. Libraries of older sources are removed.

    Parameters
    ----------
    quiet : bool, suppress the compiler's output.

    Returns
    -------
    Path of the library.

    Raises
    ------
    RuntimeError if the build fails (the kernels keep using the JIT).
    """
    import subprocess

    env = dict(os.environ, **{AOT_ENV: "0"})
    r = subprocess.run([sys.executable, "-m", "fxlab.core.numba_cache", "_build"], env=env, capture_output=True, text=True)
    if r.returncode != 0:
        raise RuntimeError(f"building fxlab's AOT kernel library failed:\n{r.stderr[-3000:]}")
    if not quiet:
        print(r.stdout.strip())
    aot_library.cache_clear()
    return Path(r.stdout.strip().splitlines()[-1].split(" ", 1)[-1])


def ensure_aot(*, quiet=True):
    """The AOT library's path, built first when it is missing for the current sources (None when
    it cannot be built or no cache folder is writable)."""
    path = aot_path()
    if path is None:
        return None
    if not path.is_file():
        try:
            build_aot(quiet=quiet)
        except RuntimeError:
            return None
    aot_library.cache_clear()
    return path if path.is_file() else None


def _remove_stale(final):
    """Remove the older AOT libraries (and their ``.cpu`` notes) of this CPU beside ``final``;
    other CPUs sharing the folder keep theirs."""
    name = final.name.split(".")[0]
    for old in final.parent.glob(f"fxlab_kernels_*_{cpu_key()}.*"):
        if old.name.split(".")[0] != name:
            try:
                old.unlink()
            except OSError:
                pass


def _build_here():
    import importlib
    import tempfile
    import warnings

    from .io import atomic_write

    key = aot_key()
    final = aot_path(key)
    if final is None:
        raise SystemExit("no writable cache folder for the AOT kernel library")
    for rel in AOT_SOURCES:
        importlib.import_module("fxlab." + rel[:-3].replace("/", "."))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # pycc's deprecation notice
        from numba.pycc import CC
    name = final.name.split(".")[0]
    with tempfile.TemporaryDirectory(dir=final.parent) as tmp:
        cc = CC(name)
        target = _target_host_cpu(cc)
        cc.output_dir = tmp
        cc.verbose = False
        for module in (("fxlab." + rel[:-3].replace("/", ".")) for rel in AOT_SOURCES):
            mod = sys.modules[module]
            for kname, (func, sig, _opts) in _REGISTRY[module].items():
                if sig is None:
                    continue
                disp = getattr(mod, kname)  # the module's JIT dispatcher: callees resolve to theirs
                cc.export(_export_name(module, kname), sig)(disp.py_func)
        cc.compile()
        built = [p for p in Path(tmp).iterdir() if p.name.startswith(name + ".")]
        if not built:
            raise SystemExit("numba.pycc produced no library")
        os.replace(built[0], final)
    with atomic_write(final.with_name(name + ".cpu"), "w") as f:
        f.write(target + "\n")
    _remove_stale(final)
    print(f"built {final}")


if __name__ == "__main__":
    # run the imported module's functions: the kernel modules register in its _REGISTRY, not __main__'s
    from fxlab.core import numba_cache as _self

    if sys.argv[1:] == ["_build"]:
        _self._build_here()
    elif sys.argv[1:] == ["build"]:
        _self.build_aot()
    else:
        raise SystemExit("usage: python -m fxlab.core.numba_cache build")
