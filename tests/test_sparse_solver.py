"""The Levenberg-Marquardt solver and the box-constrained QP step (fxlab.fitting.solver)."""
import numpy as np
import pytest
from scipy.optimize import least_squares, lsq_linear

from fxlab.fitting.solver import box_qp, levenberg_marquardt


@pytest.mark.parametrize("seed", range(5))
def test_box_qp_matches_bounded_least_squares(seed):
    rng = np.random.default_rng(seed)
    n_free, n_box, m = 6, 9, 40
    A = rng.standard_normal((m, n_free + n_box))
    b = 3.0 * rng.standard_normal(m)
    lo = np.r_[np.full(n_free, -np.inf), np.zeros(n_box)]
    hi = np.r_[np.full(n_free, np.inf), np.ones(n_box)]
    ref = lsq_linear(A, b, bounds=(lo, hi), tol=1e-12, method="bvls").x
    x = box_qp(A.T @ A, -A.T @ b, lo, hi)
    assert np.all(x >= lo - 1e-12) and np.all(x <= hi + 1e-12)
    # a strictly convex QP has one minimiser; both solvers reach it to round-off
    np.testing.assert_allclose(x, ref, atol=1e-7)
    # some bounds are active, or the test would not test the bounds
    assert np.any((x[n_free:] < 1e-9) | (x[n_free:] > 1 - 1e-9))


def test_box_qp_unbounded_is_the_newton_step():
    rng = np.random.default_rng(1)
    A = rng.standard_normal((20, 5))
    H, g = A.T @ A + np.eye(5), rng.standard_normal(5)
    np.testing.assert_allclose(box_qp(H, g), -np.linalg.solve(H, g), rtol=1e-10)


def _exp_fit_problem(seed=0):
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 3, 30)
    y = 2.0 * np.exp(-1.3 * t) + 0.5 + 0.01 * rng.standard_normal(t.size)

    def fun(x):
        e = np.exp(-x[1] * t)
        r = x[0] * e + x[2] - y
        J = np.stack([e, -x[0] * t * e, np.ones_like(t)], axis=1)
        return r, J
    return fun, t, y


def test_lm_nonlinear_matches_scipy_and_records_energy():
    fun, t, y = _exp_fit_problem()
    res = levenberg_marquardt(fun, np.array([1.0, 0.5, 0.0]), ftol=1e-14, xtol=1e-14)
    ref = least_squares(lambda x: fun(x)[0], [1.0, 0.5, 0.0], jac=lambda x: fun(x)[1], xtol=1e-14, ftol=1e-14)
    np.testing.assert_allclose(res.x, ref.x, rtol=1e-7)
    E = np.array(res.energy)
    assert np.all(np.diff(E) <= 1e-15)  # only accepted (decreasing) steps are recorded
    assert E[-1] == pytest.approx(2 * ref.cost, rel=1e-9)


def test_lm_prior_and_bounds():
    fun, t, y = _exp_fit_problem()
    # a prior pulls x towards m; with weight p the optimum solves the augmented problem
    p = np.array([0.0, 4.0, 0.0]); m = np.array([0.0, 2.0, 0.0])
    res = levenberg_marquardt(fun, np.array([1.0, 0.5, 0.0]), prior_weight=p, prior_mean=m, ftol=1e-14, xtol=1e-14)

    def aug(x):
        r, J = fun(x)
        return np.r_[r, np.sqrt(p) * (x - m)]
    ref = least_squares(aug, [1.0, 0.5, 0.0], xtol=1e-14, ftol=1e-14)
    np.testing.assert_allclose(res.x, ref.x, rtol=1e-6)
    # an upper bound below the free optimum (offset 0.5) is active at the solution
    res_b = levenberg_marquardt(fun, np.array([1.0, 0.5, 0.0]), upper=np.array([np.inf, np.inf, 0.3]))
    assert res_b.x[2] == pytest.approx(0.3, abs=1e-12)
    ref_b = least_squares(lambda x: fun(x)[0], [1.0, 0.5, 0.0], bounds=([-np.inf] * 3, [np.inf, np.inf, 0.3]),
                          xtol=1e-14, ftol=1e-14)
    np.testing.assert_allclose(res_b.x, ref_b.x, rtol=1e-5, atol=1e-8)


def test_blas_threads_sets_and_restores():
    from threadpoolctl import threadpool_info, threadpool_limits

    from fxlab.fitting.blas import blas_threads

    if not [i for i in threadpool_info() if i["user_api"] == "blas"]:
        pytest.skip("no BLAS library found among the loaded libraries")
    def counts():
        return {i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"}

    with threadpool_limits(limits=2, user_api="blas"):
        with blas_threads(1):
            assert counts() == {1}
            with blas_threads(1):  # nested, same count (a fit's stages): still 1, and 1 after it
                assert counts() == {1}
            assert counts() == {1}
            with blas_threads(2):  # nested, another count: set, then the outer one restored
                assert counts() == {2}
            assert counts() == {1}
        assert all(i["num_threads"] == 2 for i in threadpool_info() if i["user_api"] == "blas")
        with blas_threads(None):
            assert all(i["num_threads"] == 2 for i in threadpool_info() if i["user_api"] == "blas")


@pytest.mark.parametrize("seed", range(3))
def test_box_qp_bounded_variables_first_or_mixed(seed):
    """The Schur step gathers the unbounded variables when they are not all in front."""
    rng = np.random.default_rng(10 + seed)
    n_free, n_box, m = 5, 8, 30
    A = rng.standard_normal((m, n_free + n_box))
    b = 3.0 * rng.standard_normal(m)
    lo = np.r_[np.full(n_free, -np.inf), np.zeros(n_box)]
    hi = np.r_[np.full(n_free, np.inf), np.ones(n_box)]
    perm = rng.permutation(n_free + n_box)
    ref = lsq_linear(A[:, perm], b, bounds=(lo[perm], hi[perm]), tol=1e-12, method="bvls").x
    x = box_qp(A[:, perm].T @ A[:, perm], -A[:, perm].T @ b, lo[perm], hi[perm])
    np.testing.assert_allclose(x, ref, atol=1e-7)


def test_lm_extrapolated_stop_saves_iterations_not_accuracy():
    fun, t, y = _exp_fit_problem()
    x0 = np.array([1.0, 0.5, 0.0])
    plain = levenberg_marquardt(fun, x0, ftol=1e-10, xtol=1e-14)
    fast = levenberg_marquardt(fun, x0, ftol=1e-10, xtol=1e-14, extrapolate=True)
    assert fast.n_iter < plain.n_iter
    assert fast.message == "extrapolated decrease below ftol"
    # stopped where the decrease still expected is below ftol * E / 10: the energies agree to that
    assert fast.energy[-1] == pytest.approx(plain.energy[-1], rel=1e-10)
    np.testing.assert_allclose(fast.x, plain.x, rtol=1e-4)


def test_lm_update_changes_the_objective_at_an_accepted_point():
    """``update`` switches the target at the first accepted point: the solver re-evaluates there,
    records the jump in its energy history and converges to the new objective's minimum."""
    A = np.array([[1.0, 0.0], [0.0, 2.0], [1.0, 1.0]])
    targets = [np.array([1.0, 2.0, 3.0]), np.array([-1.0, 0.5, 4.0])]
    state = {"k": 0, "calls": 0}

    def fun(x):
        return A @ x - targets[state["k"]], A

    def update(x, E):
        state["calls"] += 1
        assert E == pytest.approx(float(np.sum((A @ x - targets[state["k"]]) ** 2)))
        if state["k"] == 0:
            state["k"] = 1
            return True
        return False

    res = levenberg_marquardt(fun, np.zeros(2), ftol=1e-12, update=update)
    np.testing.assert_allclose(res.x, np.linalg.lstsq(A, targets[1], rcond=None)[0], atol=1e-8)
    # E(x0), E(x1) under the first target, E(x1) under the second (higher here), then its decreasing run
    assert res.energy[2] > res.energy[1]
    assert np.all(np.diff(res.energy[2:]) <= 1e-12)
    assert state["calls"] >= 2


def test_lm_predicted_stop_saves_an_iteration_not_accuracy():
    """``predict`` reads the decrease still to come from the last Gauss-Newton model where the
    geometric extrapolation is undecided (within ftol * E, not within ftol * E / 10)."""
    fun, t, y = _exp_fit_problem()
    x0 = np.array([1.0, 0.5, 0.0])
    kw = dict(ftol=1e-6, xtol=1e-14, extrapolate=True)
    ref = levenberg_marquardt(fun, x0, **{**kw, "ftol": 1e-12})
    plain = levenberg_marquardt(fun, x0, **kw)
    fast = levenberg_marquardt(fun, x0, predict=True, **kw)
    assert fast.message == "predicted decrease below ftol"
    assert fast.n_iter < plain.n_iter
    # it stopped where the model's remaining decrease is below ftol * E / 10
    assert fast.energy[-1] - ref.energy[-1] <= 0.1 * 1e-6 * fast.energy[-1]


def test_lm_predicted_stop_without_history():
    """With no earlier decrease to extrapolate from (here the first step), the step's model error
    gates the predicted test: on a linear problem the first Gauss-Newton step is exact (model error
    0), the test sees no decrease left and the solver stops after one iteration instead of taking a
    second step to see it; on a nonlinear one the energy stays within ftol * E / 10 of a tight solve."""
    A = np.array([[1.0, 0.0], [0.0, 2.0], [1.0, 1.0]])
    b = np.array([1.0, 2.0, 3.0])
    kw = dict(ftol=1e-6, extrapolate=True, damping=1e-12)
    plain = levenberg_marquardt(lambda x: (A @ x - b, A), np.zeros(2), **kw)
    fast = levenberg_marquardt(lambda x: (A @ x - b, A), np.zeros(2), predict=True, **kw)
    assert plain.n_iter == 2 and fast.n_iter == 1
    assert fast.message == "predicted decrease below ftol"
    np.testing.assert_allclose(fast.x, np.linalg.lstsq(A, b, rcond=None)[0], rtol=1e-9)
    fun, _, _ = _exp_fit_problem()
    x0 = np.array([1.0, 0.5, 0.0])
    ref = levenberg_marquardt(fun, x0, ftol=1e-14, xtol=1e-14)
    got = levenberg_marquardt(fun, x0, ftol=1e-6, xtol=1e-14, extrapolate=True, predict=True)
    assert got.energy[-1] - ref.energy[-1] <= 0.1 * 1e-6 * got.energy[-1]


@pytest.mark.parametrize("kw", [dict(bounds="clip", update=lambda x, e: False), dict(bounds="clip", normal=lambda J: J.T @ J),
                                dict(bounds="clip", predict=True, extrapolate=True), dict(predict=True)])
def test_lm_rejects_options_it_would_ignore(kw):
    """Options the chosen step rule does not use raise instead of being silently ignored."""
    fun, _, _ = _exp_fit_problem()
    with pytest.raises(ValueError):
        levenberg_marquardt(fun, np.array([1.0, 0.5, 0.0]), **kw)
