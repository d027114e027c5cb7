"""fxlab.course: every check accepts its worked solution and names each typical mistake it knows;
generic slips (a stub, a transposed result, one wrong column, an exception) get a precise message;
recorded numbers are compared with the claims in the text."""
import numpy as np
import pytest

import fxlab.course as course
from fxlab.course import EXERCISES, solutions

NOTEBOOKS = ("01_face_model", "02_synthetic_faces", "03_landmarks", "04_sparse_fit", "05_dense_fit",
             "06_transfer", "07_evaluation")


def test_every_notebook_has_two_exercises_with_public_checks():
    for nb in NOTEBOOKS:
        assert len(course.exercises_of(nb + ".ipynb")) >= 2, nb
    for name in EXERCISES:
        assert callable(getattr(solutions, name)), name
        assert callable(getattr(course, f"check_{name}")), name
        assert EXERCISES[name].mistakes, f"{name}: no typical mistake to catch"


@pytest.mark.parametrize("name", list(EXERCISES))
def test_solution_passes_on_several_seeds(name, capsys):
    for seed in (0, 1, 2):
        r = getattr(course, f"check_{name}")(getattr(solutions, name), seed=seed)
        assert r.ok and bool(r), r.message
        assert r.cases >= 4
    assert capsys.readouterr().out.startswith(f"[check] {name}: PASSED")


@pytest.mark.parametrize("name,mistake", [(n, m) for n, ex in EXERCISES.items() for m in ex.mistakes],
                         ids=lambda x: x if isinstance(x, str) else x.name.replace(" ", "_"))
def test_typical_mistake_is_caught_and_named(name, mistake):
    r = course.check(name, mistake.fn, quiet=True)
    assert not r.ok
    assert mistake.message in r.message, r.message


def test_raise_on_fail_and_notebook_display():
    with pytest.raises(course.ExerciseFailed, match="focal_from_fov: FAILED"):
        course.check_focal_from_fov(lambda fov, w: 0.0, quiet=True, raise_on_fail=True)
    ok = course.check_focal_from_fov(solutions.focal_from_fov, quiet=True)
    assert "correct" in ok._repr_html_() and "not yet" in course.check_nme(lambda p, t: 0, quiet=True)._repr_html_()


def test_stub_exception_and_shape_messages():
    r = course.check_sh_basis(lambda n: None, quiet=True)
    assert "returned None" in r.message and "(1, 9)" in r.message
    def raises(n):
        raise NotImplementedError
    assert "not written yet" in course.check_sh_basis(raises, quiet=True).message
    r = course.check_sh_basis(lambda n: n[:, 5], quiet=True)   # IndexError inside the student's code
    assert "IndexError" in r.message and "line" in r.message
    r = course.check_sh_basis(lambda n: solutions.sh_basis(n).T, quiet=True)
    assert not r.ok and ("transposed" in r.message or "arranged wrongly" in r.message)
    r = course.check_sh_lighting(lambda a, n, c, w: solutions.sh_lighting(a, n, c, w).T, quiet=True)
    assert "(3, 9)" in r.message and "transpose" in r.message
    r = course.check_projection_jacobian(lambda cam, X: solutions.projection_jacobian(cam, X).transpose(0, 2, 1),
                                         quiet=True)
    assert "other way round" in r.message
    assert "pass your function itself" in course.check_nme(3.0, quiet=True).message


def test_unknown_mistake_still_says_which_part_is_wrong():
    def one_column(n):
        Y = solutions.sh_basis(n)
        Y[:, 3] = -Y[:, 3]
        return Y
    r = course.check_sh_basis(one_column, quiet=True)
    assert "sign-flipped in Y11 (x)" in r.message and "Y1-1" not in r.message

    def one_entry(cam, X):
        J = solutions.projection_jacobian(cam, X)
        J[:, 1, 2] *= 2
        return J
    r = course.check_projection_jacobian(one_entry, quiet=True)
    assert "wrong: dv/dZ" in r.message and "du/dZ" not in r.message
    r = course.check_named_expression(lambda names, w: np.array([w.get(n, 0.0) for n in names]), quiet=True)
    assert "unknown name" in r.message  # right values, but a typo would be silently dropped
    r = course.check_model_geometry(lambda *a: 2 * solutions.model_geometry(*a), quiet=True)
    assert "constant factor" in r.message and "2 x" in r.message


def test_compare_arrays_tolerances():
    a = np.arange(6.0).reshape(2, 3)
    assert course.compare_arrays(a, a + 1e-12) is None
    assert "opposite sign" in course.compare_arrays(-a, a)
    assert "shape (3, 2)" in course.compare_arrays(a.T, a)


def test_record_and_claims(capsys):
    assert course.record("t_ms", 12.5, "ms") == 12.5
    assert capsys.readouterr().out == "[record] t_ms = 12.5 ms\n"
    recs = course.parse_records("x\n[record] a = 3\n[record] b.c = -1.5e-3 dB\n[record] d = inf\n")
    assert recs == {"a": 3.0, "b.c": -1.5e-3, "d": float("inf")}
    md = ("takes under a second <!-- claim: a < 4 --> and about 2 dB <!-- claim: b.c ~ 0 +- 0.01 -->, "
          "roughly 10 % <!-- claim: a ~ 2.8 +- 10% --> <!-- claim: missing > 0 -->")
    assert len(course.parse_claims(md)) == 4
    bad = course.check_claims(md, recs)
    assert bad == ["<!-- claim: missing > 0 -->: nothing recorded under 'missing'"]
    assert course.check_claims("<!-- claim: a >= 3.5 -->", recs) == ["<!-- claim: a >= 3.5 -->: recorded 3"]
    assert course.check_claims("<!-- claim: a > b.c --> <!-- claim: b.c > a -->", recs) == [
        "<!-- claim: b.c > a -->: recorded -0.0015"]                      # one record against another
    # against another record, a tolerance is absolute: |3 - (-0.0015)| = 3.0015
    assert course.check_claims("<!-- claim: a ~ b.c +- 3.01 -->", recs) == []
    assert course.check_claims("<!-- claim: a ~ b.c +- 2.99 -->", recs) == ["<!-- claim: a ~ b.c +- 2.99 -->: recorded 3"]
    with pytest.raises(course.ExerciseFailed.__mro__[1]):
        course.parse_claims("<!-- claim: a ~ b.c +- 5% -->")
    assert "nothing recorded under 'zz'" in course.check_claims("<!-- claim: a < zz -->", recs)[0]
    with pytest.raises(course.ExerciseFailed.__mro__[1]):  # FxlabError
        course.record("not a name", 1.0)


def test_scene_html_is_self_contained_and_checks_its_input():
    import base64
    import re
    V = np.array([[0.0, 0, 0], [10, 0, 0], [0, 10, 0], [0, 0, 10]])
    F = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    a, b = course.scene_html(V, F, scalars=V[:, 0], clim=(0, 10), unit="mm"), course.scene_html(V, F)
    assert "<canvas" in a and "http" not in a and "10 mm</div>" in a and "mm</div>" not in b  # colour bar with unit
    assert re.search(r'id="(fxlab-scene-[^"]+)"', a).group(1) != re.search(r'id="(fxlab-scene-[^"]+)"', b).group(1)
    tri = re.search(r'dec\("([A-Za-z0-9+/=]*)",Uint32Array\)', a).group(1)
    assert np.array_equal(np.frombuffer(base64.b64decode(tri), np.uint32).reshape(-1, 3), F)   # the mesh itself
    big = np.tile(F, (30, 1))
    thin = course.scene_html(V, big, max_triangles=20)
    tri = re.search(r'dec\("([A-Za-z0-9+/=]*)",Uint32Array\)', thin).group(1)
    assert len(np.frombuffer(base64.b64decode(tri), np.uint32)) // 3 <= 20
    from fxlab.core.errors import InvalidInputError
    with pytest.raises(InvalidInputError, match="out of range"):
        course.scene_html(V, F + 4)
    with pytest.raises(InvalidInputError, match="one value per vertex"):
        course.scene_html(V, F, scalars=[1.0, 2.0])


def test_notebook_stubs_match_the_solutions_and_fail_politely(capsys):
    """Each notebook's stub cell and the check cell under it, run as a student finds them: the check
    says 'not written yet' instead of raising; the stub's signature is the worked solution's."""
    import inspect
    from pathlib import Path
    nbformat = pytest.importorskip("nbformat")
    root = Path(__file__).resolve().parents[1] / "notebooks"
    seen = set()
    for path in sorted(root.glob("[0-9][0-9]_*.ipynb")):
        nb = nbformat.read(path, as_version=4)
        for i, cell in enumerate(nb.cells):
            if "exercise" not in cell.get("metadata", {}).get("tags", []):
                continue
            name = cell.source.split("EXERCISE", 1)[1].split()[0]
            assert EXERCISES[name].notebook == path.stem, (name, path.name)
            ns = {}
            exec(cell.source, ns)
            stub = ns[f"my_{name}"]
            assert inspect.signature(stub).parameters.keys() == inspect.signature(getattr(solutions, name)).parameters.keys()
            check_cell = nb.cells[i + 1].source
            assert f"check_{name}(my_{name})" in check_cell, (path.name, i)
            exec(check_cell, ns)
            out = capsys.readouterr().out
            assert f"[check] {name}: FAILED" in out and "not written yet" in out, out
            seen.add(name)
    assert seen == set(EXERCISES)


def test_package_docstring_examples_run_on_their_own():
    """The examples of ``fxlab.course``'s docstring run in a fresh namespace (they import NumPy)."""
    import doctest

    r = doctest.testmod(course, globs={}, optionflags=doctest.ELLIPSIS)
    assert r.attempted >= 4 and r.failed == 0
