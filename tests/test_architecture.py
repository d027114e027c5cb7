"""The layer picture of ``docs/architecture.md``, enforced on the source.

Every module of ``fxlab`` is parsed (``ast``, nothing is imported) and each import of another
fxlab package, at module level or inside a function, must be one that the layer table allows;
the package graph must have no cycle; and no two modules may import each other at module level.
"""
import ast
import pathlib

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1] / "fxlab"

#: which fxlab packages each package may import (besides itself); docs/architecture.md explains it
ALLOWED = {
    "core": set(),
    "model": {"core"},
    "camera": {"core"},
    "render": {"core", "model", "camera"},
    "metrics": {"core", "model", "camera"},
    "landmarks": {"core", "model", "camera", "metrics"},
    "data": {"core", "model", "camera", "render"},
    "fitting": {"core", "model", "camera", "render", "metrics", "landmarks", "data"},
    "transfer": {"core", "model", "camera", "render", "metrics", "landmarks", "data", "fitting"},
    "viz": {"core", "model", "camera", "render", "metrics", "landmarks", "data", "fitting", "transfer"},
    "bench": {"core", "model", "camera", "render", "metrics", "landmarks", "data", "fitting", "transfer", "viz"},
    "course": {"core", "model", "camera", "render", "metrics", "landmarks", "data", "fitting", "transfer", "viz"},
    "cli": {"core", "model", "camera", "render", "metrics", "landmarks", "data", "fitting", "transfer", "viz",
            "bench", "course"},
    # the package's own __init__ (fxlab) and ``python -m fxlab``
    "": {"core", "model", "camera"},
    "__main__": {"cli"},
}

#: imports that break the table today, each with the reason it is tolerated; remove an entry
#: when its import goes (the test then keeps it out)
KNOWN_EXCEPTIONS = set()


def _modules():
    for f in sorted(ROOT.rglob("*.py")):
        rel = f.relative_to(ROOT.parent).with_suffix("").parts
        is_pkg = rel[-1] == "__init__"
        name = ".".join(rel[:-1] if is_pkg else rel)
        yield name, is_pkg, f


def _imports(name, is_pkg, path):
    """``[(imported module, at module level?)]`` of one source file (fxlab modules only)."""
    package = name if is_pkg else name.rpartition(".")[0]
    tree = ast.parse(path.read_text(), filename=str(path))
    top = {id(n) for n in tree.body}
    # statements at module level, also inside module-level if/try blocks
    for n in tree.body:
        if isinstance(n, (ast.If, ast.Try)):
            for sub in ast.walk(n):
                top.add(id(sub))
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            mods = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - node.level + 1]
                prefix = ".".join(base)
                mods = [f"{prefix}.{node.module}" if node.module else prefix]
                if not node.module:  # from . import a, b: each is a module of the package
                    mods = [f"{prefix}.{a.name}" for a in node.names]
            else:
                mods = [node.module or ""]
        else:
            continue
        out += [(m, id(node) in top) for m in mods if m == "fxlab" or m.startswith("fxlab.")]
    # lazy package exports (``_EXPORTS = {name: module}``, fxlab.core.lazy): absolute targets count
    for node in tree.body:
        if (isinstance(node, ast.Assign) and any(isinstance(t, ast.Name) and t.id == "_EXPORTS" for t in node.targets)
                and isinstance(node.value, ast.Dict)):
            for v in node.value.values:
                if isinstance(v, ast.Constant) and isinstance(v.value, str) and v.value.startswith("fxlab."):
                    out.append((v.value, False))
    return out


def _package(module):
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else ""


@pytest.fixture(scope="module")
def graph():
    return {name: _imports(name, is_pkg, f) for name, is_pkg, f in _modules()}


def test_every_package_is_in_the_layer_table(graph):
    missing = {_package(m) for m in graph} - set(ALLOWED)
    assert not missing, f"packages {sorted(missing)} are not in docs/architecture.md's table (tests/test_architecture.py)"


def test_no_forbidden_import(graph):
    bad = []
    for mod, imps in graph.items():
        src = _package(mod)
        for target, _ in imps:
            dst = _package(target)
            if dst != src and dst not in ALLOWED[src] and (mod, target) not in KNOWN_EXCEPTIONS:
                bad.append(f"{mod} imports {target} ({src} -> {dst})")
    assert not bad, "imports against the layer picture of docs/architecture.md:\n" + "\n".join(sorted(set(bad)))


def test_known_exceptions_still_exist(graph):
    present = {(mod, t) for mod, imps in graph.items() for t, _ in imps}
    gone = KNOWN_EXCEPTIONS - present
    assert not gone, f"remove {sorted(gone)} from KNOWN_EXCEPTIONS: the imports are gone"


def _cycle(edges):
    """One cycle of a directed graph ``{node: {nodes}}`` as a list, or None."""
    state, stack = {}, []

    def visit(n):
        state[n] = 1
        stack.append(n)
        for m in sorted(edges.get(n, ())):
            if state.get(m) == 1:
                return stack[stack.index(m):] + [m]
            if m not in state:
                c = visit(m)
                if c:
                    return c
        stack.pop()
        state[n] = 2
        return None

    for n in sorted(edges):
        if n not in state:
            c = visit(n)
            if c:
                return c
    return None


def test_no_cycle_between_packages(graph):
    edges = {}
    for mod, imps in graph.items():
        for target, _ in imps:
            if (mod, target) in KNOWN_EXCEPTIONS:
                continue
            a, b = _package(mod), _package(target)
            if a != b:
                edges.setdefault(a, set()).add(b)
    assert _cycle(edges) is None, f"import cycle between packages: {' -> '.join(_cycle(edges))}"


def test_no_module_level_import_cycle(graph):
    names = set(graph)
    edges = {}
    for mod, imps in graph.items():
        for target, top in imps:
            if top:
                # ``from pkg import name`` may name a module or an attribute of the package
                t = target if target in names else target.rpartition(".")[0]
                if t in names and t != mod and not mod.startswith(t + "."):
                    edges.setdefault(mod, set()).add(t)
    # a package's __init__ importing its own modules is the normal direction; the reverse makes
    # a cycle only if the module also imports the package __init__ at module level
    assert _cycle(edges) is None, f"module-level import cycle: {' -> '.join(_cycle(edges))}"


def test_the_checker_sees_a_forbidden_import(tmp_path):
    # the parser itself: a relative import from camera into fitting is caught, at any depth
    f = tmp_path / "x.py"
    f.write_text("def f():\n    from ..fitting import sparse\n")
    imps = _imports("fxlab.camera.x", False, f)
    assert imps == [("fxlab.fitting", False)]
    assert "fitting" not in ALLOWED["camera"]
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]


def _fresh_import(code):
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    return r.stdout.split()


def test_light_imports_stay_light():
    # ``import fxlab`` does not load numba (the camera kernels load on first use), and the sparse
    # fit does not load the rasteriser
    out = _fresh_import("import sys, fxlab; print('numba' in sys.modules); "
                        "from fxlab.fitting import fit_landmarks; print('fxlab.render.raster' in sys.modules)")
    assert out == ["False", "False"]


def test_transfer_pipeline_imports_no_scipy():
    # the default transfer's modules leave SciPy (the photometric refinement's sparse matrices) and
    # the synthetic-face generator to the code paths that use them: 0.3 s of a cold ``fxlab transfer``
    out = _fresh_import("import sys, fxlab.transfer.pipeline, fxlab.cli.transfer; "
                        "print(sorted(m for m in sys.modules if m.split('.')[0] == 'scipy' "
                        "or m == 'fxlab.data.synthetic') or 'none')")
    assert out == ["none"]


def test_aot_sources_are_the_modules_with_compiled_kernels():
    """The modules whose kernels go through ``compile_kernels`` are exactly those compiled into the
    ahead-of-time library (a module missing from the list would quietly fall back to the JIT, and
    a cold ``fxlab fit-landmarks`` would import numba again), and none of them imports numba itself
    or SciPy at module level."""
    from fxlab.core.numba_cache import AOT_SOURCES

    def imported(nodes):
        return ({n.module for n in nodes if isinstance(n, ast.ImportFrom)}
                | {a.name for n in nodes if isinstance(n, ast.Import) for a in n.names})

    users = {p.relative_to(ROOT).as_posix() for p in ROOT.rglob("*.py") if "compile_kernels(__name__" in p.read_text()}
    assert users == set(AOT_SOURCES)
    for rel in AOT_SOURCES:
        tree = ast.parse((ROOT / rel).read_text())
        assert not any(m and m.split(".")[0] == "numba" for m in imported(list(ast.walk(tree)))), rel
        assert not any(m and m.split(".")[0] == "scipy" for m in imported(tree.body)), rel
