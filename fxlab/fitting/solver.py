"""The least-squares solver of every fit: Levenberg-Marquardt with box bounds, diagonal priors,
robust (re-weighted) data terms and an energy history.

The objective it minimises is

    E(x) = e(x) + sum_i p_i (x_i - m_i)^2 + sum_i l_i x_i ,      e(x) = ||r(x)||^2 by default,

with the residual vector ``r(x)`` and its Jacobian given by the caller (analytic, never by finite
differences here), ``p`` a diagonal quadratic prior (Tikhonov weights), ``m`` its centre and ``l``
an optional linear term (an L1 penalty for variables that are kept non-negative). A robust loss
enters through the caller: ``fun`` returns iteratively re-weighted residuals and the robust energy
``e`` itself, whose gradient ``2 J^T r`` the re-weighted residuals give exactly.

Two step rules, chosen by the caller:

* ``bounds="exact"`` (default): every step solves the damped Gauss-Newton model as a
  box-constrained quadratic program (:func:`box_qp`), so a bounded variable never leaves its box,
  and the damping follows the gain ratio (Nielsen's update). The sparse fit
  (:mod:`fxlab.fitting.sparse`) uses it: many cheap evaluations, tens of bounded variables.
* ``bounds="clip"``: variables at a bound whose gradient pushes outwards are held, the others take
  the damped Newton step (Cholesky), and the result is clipped to the box; damping ``/3`` after an
  accepted step, ``x4`` after a rejected one, at most ``max_tries`` trials per iteration. The
  photometric refinement (:mod:`fxlab.fitting.photometric`) uses it: few, costly evaluations
  with hundreds of variables.

The colour fit's Gauss-Newton steps (:mod:`fxlab.fitting.colour`) exploit the per-channel block
structure of their normal equations and are solved there.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ..core.numba_cache import compile_kernels


def _cholesky(H):
    """Lower Cholesky factor ``L`` (``H = L L^T``) of a symmetric positive definite matrix (NumPy's
    LAPACK; SciPy's import alone took 0.25 s of a cold command-line fit). Raises LinAlgError otherwise."""
    return np.linalg.cholesky(H)


#: Up to this size the unbounded solve runs in the compiled Cholesky, beyond it in LAPACK's.
SMALL_SYSTEM = 24


def _chol_solve(H, b):
    """``H^-1 b`` (b of shape (n,)) for a symmetric positive definite ``H``; LinAlgError otherwise."""
    b = np.ascontiguousarray(b, dtype=np.float64)
    if b.shape[0] <= SMALL_SYSTEM:
        x = chol_solve_small(np.ascontiguousarray(H, dtype=np.float64), b)
        if not np.all(np.isfinite(x)):
            raise np.linalg.LinAlgError("matrix not positive definite")
        return x
    L = _cholesky(H)
    return back_substitute(L, forward_substitute(L, b[:, None].copy())[:, 0])


def box_qp(H, g, lower=None, upper=None, x0=None, *, max_iter=50, tol=1e-10):
    """Minimise ``0.5 x^T H x + g^T x`` subject to ``lower <= x <= upper`` (projected Newton).

    Variables without finite bounds are eliminated first (Schur complement), so the iterative
    part only sees the bounded ones. For those, Bertsekas' projected Newton method: variables at
    a bound whose gradient pushes outwards are held, a Newton step is taken in the others, and a
    projected Armijo line search keeps the bounds.

    Parameters
    ----------
    H : (n, n) symmetric positive definite array.
    g : (n,) array.
    lower, upper : (n,) arrays or None; entries may be -inf / +inf.
    x0 : (n,) start for the bounded variables (clipped to the box), default 0 clipped.
    max_iter : int, maximum number of Newton steps.
    tol : float, stop when the projected gradient's max-norm is below ``tol * (1 + |g|_inf)``.

    Returns
    -------
    x : (n,) array, the constrained minimiser.

    Examples
    --------
    >>> import numpy as np
    >>> box_qp(np.eye(2), np.array([-2.0, 1.0]), lower=np.zeros(2), upper=np.ones(2))
    array([1., 0.])
    """
    H = np.asarray(H, dtype=np.float64)
    g = np.asarray(g, dtype=np.float64)
    n = g.shape[0]
    lo = np.full(n, -np.inf) if lower is None else np.asarray(lower, dtype=np.float64)
    hi = np.full(n, np.inf) if upper is None else np.asarray(upper, dtype=np.float64)
    bnd = np.isfinite(lo) | np.isfinite(hi)
    if not np.any(bnd):
        return -_chol_solve(H, g)
    if np.all(bnd):
        return _box_qp_bounded(H, g, lo, hi, x0, max_iter, tol)
    nb = int(np.count_nonzero(bnd))
    k = n - nb
    ordered = bool(np.all(bnd[k:]))  # unbounded variables first (as in the sparse fit): no gathers
    if ordered:
        Hp, gu, gb, lob, hib = H, g[:k], g[k:], lo[k:], hi[k:]
        x0b = None if x0 is None else np.asarray(x0)[k:]
    else:
        perm = np.r_[np.nonzero(~bnd)[0], np.nonzero(bnd)[0]]
        Hp = H[np.ix_(perm, perm)]
        gu, gb, lob, hib = g[~bnd], g[bnd], lo[bnd], hi[bnd]
        x0b = None if x0 is None else np.asarray(x0)[bnd]
    # One Cholesky factorisation of the whole matrix, unbounded block first, holds the elimination:
    # [[Huu, Hub], [Hbu, Hbb]] = [[L1, 0], [L21, L2]] [[L1, 0], [L21, L2]]^T, so with w = L1^-1 gu
    # the reduced problem is Hr = L2 L2^T (= Hbb - Hbu Huu^-1 Hub), gr = gb - L21 w, and
    # xu = -L1^-T (w + L21^T xb).
    Lf = _cholesky(Hp)
    L1, L21, L2 = Lf[:k, :k], Lf[k:, :k], Lf[k:, k:]
    w = forward_substitute(L1, np.ascontiguousarray(gu)[:, None].copy())[:, 0]
    Hr = L2 @ L2.T
    gr = gb - L21 @ w
    xb = _box_qp_bounded(Hr, gr, lob, hib, x0b, max_iter, tol)
    xu = -back_substitute(L1, w + L21.T @ xb)
    x = np.empty(n)
    if ordered:
        x[:k], x[k:] = xu, xb
    else:
        x[bnd], x[~bnd] = xb, xu
    return x


def _box_qp_bounded(H, g, lo, hi, x0, max_iter, tol):
    n = g.shape[0]
    x = np.zeros(n) if x0 is None else np.asarray(x0, dtype=np.float64)
    return _pn_kernel(np.ascontiguousarray(H, dtype=np.float64), np.ascontiguousarray(g, dtype=np.float64),
                      np.ascontiguousarray(lo, dtype=np.float64), np.ascontiguousarray(hi, dtype=np.float64),
                      np.ascontiguousarray(x, dtype=np.float64), int(max_iter), float(tol))


def _pn_python(H, g, lo, hi, x0, max_iter, tol):
    """Bertsekas' projected Newton method on ``0.5 x^T H x + g^T x`` in a box (all bounds present).

    Written as plain loops so that numba compiles it (:data:`_pn_kernel`); the systems are small
    (tens of unknowns) and the per-call overhead of NumPy's small operations dominated before. The
    Cholesky factorisation of the free block is written out too: LAPACK's through numba
    (``np.linalg.cholesky`` and ``solve`` on the gathered block) took 8.1 / 40.2 us per call against
    4.3 / 17.3 us for these loops, on 20 / 57 bounded variables (one BLAS thread, 2-core machine).
    """
    n = g.shape[0]
    x = np.empty(n)
    for i in range(n):
        x[i] = min(max(x0[i], lo[i]), hi[i])
    gmax = 0.0
    for i in range(n):
        gmax = max(gmax, abs(g[i]))
    scale = tol * (1.0 + gmax)
    eps = np.empty(n)
    for i in range(n):
        s = hi[i] - lo[i]
        eps[i] = 1e-9 * (s if np.isfinite(s) else 1.0)
    Hx = matvec(H, x)
    fx = 0.0
    for i in range(n):
        fx += 0.5 * x[i] * Hx[i] + g[i] * x[i]
    grad = np.empty(n)
    free = np.empty(n, dtype=np.bool_)
    d = np.empty(n)
    xn = np.empty(n)
    L = np.empty((n, n))
    fidx = np.empty(n, dtype=np.int64)
    for _it in range(max_iter):
        pgmax = 0.0
        nf = 0
        for i in range(n):
            gi = Hx[i] + g[i]
            grad[i] = gi
            fr = not (((x[i] <= lo[i] + eps[i]) and gi > 0.0) or ((x[i] >= hi[i] - eps[i]) and gi < 0.0))
            free[i] = fr
            if fr:
                fidx[nf] = i
                nf += 1
                pgmax = max(pgmax, abs(gi))
        if pgmax <= scale:
            break
        # Newton step in the free variables: Cholesky of H[free, free] (lower, in L[:nf, :nf])
        pd = cholesky_lower(H, fidx, nf, L)
        for i in range(n):
            d[i] = 0.0
        if pd:
            rhs = np.empty((nf, 1))
            for a in range(nf):
                rhs[a, 0] = -grad[fidx[a]]
            y = back_substitute(L, forward_substitute(L, rhs)[:, 0])
            for a in range(nf):
                d[fidx[a]] = y[a]
        else:
            for a in range(nf):
                i = fidx[a]
                d[i] = -grad[i] / max(H[i, i], 1e-12)
        # projected Armijo line search
        step = 1.0
        ok = False
        fn = fx
        Hxn = Hx
        for _ls in range(40):
            for i in range(n):
                xn[i] = min(max(x[i] + step * d[i], lo[i]), hi[i])
            Hxn = matvec(H, xn)
            fn = 0.0
            dec = 0.0
            for i in range(n):
                fn += 0.5 * xn[i] * Hxn[i] + g[i] * xn[i]
                dec += grad[i] * (xn[i] - x[i])
            if fn <= fx + 1e-4 * dec:
                ok = True
                break
            step *= 0.5
        if not ok:
            break
        dmax = 0.0
        xmax = 0.0
        for i in range(n):
            dmax = max(dmax, abs(xn[i] - x[i]))
            xmax = max(xmax, abs(x[i]))
        done = dmax <= 1e-14 * (1.0 + xmax)
        x[:] = xn
        fx = fn
        Hx = Hxn
        if done:
            break
    return x


def _matvec(H, x):
    """``H @ x`` written out (numba's ``@`` would call SciPy's BLAS)."""
    n = x.shape[0]
    y = np.empty(H.shape[0])
    for i in range(H.shape[0]):
        s = 0.0
        for j in range(n):
            s += H[i, j] * x[j]
        y[i] = s
    return y


def _cholesky_lower(H, idx, n, L):
    """Lower Cholesky factor of ``H[idx[:n]][:, idx[:n]]`` into ``L[:n, :n]``; False (and ``L``
    incomplete) if that block is not positive definite."""
    for a in range(n):
        ia = idx[a]
        for b in range(a + 1):
            s = H[ia, idx[b]]
            for k in range(b):
                s -= L[a, k] * L[b, k]
            if a == b:
                if not s > 0.0:
                    return False
                L[a, a] = np.sqrt(s)
            else:
                L[a, b] = s / L[b, b]
    return True


def _chol_solve_small(H, b):
    """``H^-1 b`` for a small symmetric positive definite ``H`` (n, n) by the compiled Cholesky (NaN
    where ``H`` is not positive definite); LAPACK through NumPy costs 10 us a call at n = 7."""
    n = b.shape[0]
    L = np.empty((n, n))
    if not cholesky_lower(H, np.arange(n), n, L):
        return np.full(n, np.nan)
    B = np.empty((n, 1))
    for a in range(n):
        B[a, 0] = b[a]
    return back_substitute(L, forward_substitute(L, B)[:, 0])


def _forward_substitute(L, B):
    """``L^-1 B`` for a lower-triangular ``L`` (k, k) (any strides) and ``B`` (k, m), row by row, so
    that the inner loop runs along a contiguous row (NumPy has no triangular solve)."""
    k, m = B.shape
    Y = np.empty((k, m))
    for a in range(k):
        for c in range(m):
            Y[a, c] = B[a, c]
        for j in range(a):
            f = L[a, j]
            for c in range(m):
                Y[a, c] -= f * Y[j, c]
        d = L[a, a]
        for c in range(m):
            Y[a, c] /= d
    return Y


def _back_substitute(L, y):
    """``L^-T y`` for a lower-triangular ``L`` (k, k) (any strides) and ``y`` (k,)."""
    k = y.shape[0]
    x = np.empty(k)
    for a in range(k - 1, -1, -1):
        s = y[a]
        for j in range(a + 1, k):
            s -= L[j, a] * x[j]
        x[a] = s / L[a, a]
    return x


_k = compile_kernels(__name__, {
    "cholesky_lower": (_cholesky_lower, None, {}),
    "chol_solve_small": (_chol_solve_small, "f8[::1](f8[:, ::1], f8[::1])", {}),
    "forward_substitute": (_forward_substitute, "f8[:, ::1](f8[:, :], f8[:, ::1])", {}),
    "back_substitute": (_back_substitute, "f8[::1](f8[:, :], f8[::1])", {}),
    "matvec": (_matvec, None, {}),
    "_pn_kernel": (_pn_python, "f8[::1](f8[:, ::1], f8[::1], f8[::1], f8[::1], f8[::1], i8, f8)", {}),
})
cholesky_lower = _k.cholesky_lower
chol_solve_small = _k.chol_solve_small
forward_substitute = _k.forward_substitute
back_substitute = _k.back_substitute
matvec = _k.matvec
_pn_kernel = _k._pn_kernel


def warmup():
    """Compile (or load from numba's disk cache) the solver's kernel, so timings leave the JIT out."""
    _box_qp_bounded(np.eye(2), np.array([-2.0, 1.0]), np.zeros(2), np.ones(2), None, 50, 1e-10)


@dataclass
class LMResult:
    """Outcome of :func:`levenberg_marquardt`.

    Attributes
    ----------
    x : (n,) the solution.
    energy : list of float, ``E`` at the start and after every accepted step.
    n_iter : int, number of iterations (accepted or rejected steps).
    n_eval : int, number of residual / Jacobian evaluations.
    converged : bool; message : str, why it stopped.
    time_ms : float, wall time.
    """

    x: np.ndarray
    energy: list = field(default_factory=list)
    n_iter: int = 0
    n_eval: int = 0
    converged: bool = False
    message: str = ""
    time_ms: float = 0.0


def levenberg_marquardt(fun, x0, *, prior_weight=None, prior_mean=None, linear=None, lower=None,
                        upper=None, max_iter=50, ftol=1e-9, xtol=1e-10, gtol=1e-10, damping=1e-4,
                        callback=None, extrapolate=False, bounds="exact", max_tries=8, update=None,
                        normal=None, predict=False):
    """Minimise ``||r(x)||^2 + sum p (x - m)^2 + l . x`` within box bounds (Levenberg-Marquardt).

    Parameters
    ----------
    fun : callable ``fun(x) -> (r (m,), J (m, n))``, the residuals and their analytic Jacobian.
        It may also return ``(r, J, e)`` where ``e`` replaces ``||r||^2`` as the data energy
        (used by robust losses evaluated by iteratively re-weighted residuals). ``J`` may be a
        callable without arguments that returns the Jacobian: it is then called only for points
        the solver accepts and goes on from (a rejected trial step or the final point needs no
        Jacobian).
    x0 : (n,) start.
    prior_weight : (n,) non-negative Tikhonov weights ``p`` (default 0).
    prior_mean : (n,) prior centre ``m`` (default 0).
    linear : (n,) linear term ``l`` (default 0), e.g. an L1 weight on variables kept >= 0.
    lower, upper : (n,) bounds or None (entries may be infinite).
    max_iter : int, maximum number of iterations.
    ftol : float, stop when an accepted step lowers E by less than ``ftol * E``.
    xtol : float, stop when the step is below ``xtol * (|x| + xtol)``.
    gtol : float, stop when the projected gradient's max-norm is below ``gtol``.
    damping : float, initial Marquardt damping ``mu`` (the step solves ``(H + mu diag(H)) dx = -g``).
    callback : callable ``callback(iteration, x, E)`` called after every accepted step.
    extrapolate : bool (default False), also stop when the decrease still to come, extrapolated
        geometrically from the last two decreases ``d_k`` and ``d_{k-1}`` (``d_k r / (1 - r)`` with
        ``r = d_k / d_{k-1} < 1``), is below ``ftol * E / 10``: this saves the last iteration of a
        run that converges fast, whose own decrease would have been far below ``ftol * E``. (With
        the threshold at ``ftol * E`` itself the sparse fit's pose error grew by 3 % on the benchmark
        faces; at a tenth of it, not measurably.)
    bounds : ``"exact"`` (default) or ``"clip"``, the step rule (see the module docstring).
    max_tries : int (default 8), trial steps per iteration with ``bounds="clip"``.
    update : callable ``update(x, E) -> bool`` or None, called at every accepted point ``x`` with its
        energy ``E`` (``bounds="exact"``). True says the objective changed there (e.g. re-chosen
        correspondences): the solver evaluates ``fun`` at ``x`` again, appends that energy to the
        history (where it may rise) and goes on, so one Gauss-Newton step follows each change
        instead of a whole solve per objective.
    predict : bool (default False; needs ``extrapolate``), where the extrapolated decrease still to
        come is below ``ftol * E`` but not below ``ftol * E / 10``, read it instead from the last
        Gauss-Newton model: stop when the decrease that model (this iteration's ``J^T J``, the
        Jacobian and gradient at the new point, the bounds) still predicts is below ``ftol * E / 10``.
        Where there is no earlier decrease to extrapolate from (the first step, or the first one
        after ``update`` changed the objective), the step's model error ``|predicted - achieved
        decrease|`` stands for the decrease still to come in that first test.
        This costs the new point's Jacobian, which the next iteration needs anyway, and one step
        solve, and saves that iteration's normal matrix where the run has converged
        (``bounds="exact"``).
    normal : callable ``normal(J) -> (n, n)`` or None, forms the Gauss-Newton matrix ``J^T J``
        (``bounds="exact"``; e.g. in mixed precision); default ``J.T @ J``. The gradient ``J^T r``
        is always formed in float64, so the solution does not depend on it.

    Returns
    -------
    LMResult with the energy history (one value per accepted step, starting at ``E(x0)``).

    Raises
    ------
    ValueError for an unknown ``bounds``, ``update``, ``normal`` or ``predict`` with
    ``bounds="clip"``, or ``predict`` without ``extrapolate``.

    Examples
    --------
    >>> import numpy as np
    >>> A = np.array([[1.0, 0.0], [0.0, 2.0], [1.0, 1.0]]); b = np.array([1.0, 2.0, 3.0])
    >>> res = levenberg_marquardt(lambda x: (A @ x - b, A), np.zeros(2))
    >>> np.allclose(res.x, np.linalg.lstsq(A, b, rcond=None)[0])
    True
    """
    if bounds not in ("exact", "clip"):
        raise ValueError(f"bounds must be 'exact' or 'clip', got {bounds!r}")
    if bounds == "clip":
        given = [k for k, v in (("update", update), ("normal", normal), ("predict", predict)) if v]
        if given:
            raise ValueError(f"{', '.join(given)} need bounds='exact' (the 'clip' step rule does not use them)")
    if predict and not extrapolate:
        raise ValueError("predict=True needs extrapolate=True (it refines the extrapolated stopping test)")
    t0 = time.perf_counter()
    x = np.asarray(x0, dtype=np.float64).copy()
    n = x.shape[0]
    p = np.zeros(n) if prior_weight is None else np.asarray(prior_weight, dtype=np.float64)
    m = np.zeros(n) if prior_mean is None else np.asarray(prior_mean, dtype=np.float64)
    lin = np.zeros(n) if linear is None else np.asarray(linear, dtype=np.float64)
    lo = np.full(n, -np.inf) if lower is None else np.asarray(lower, dtype=np.float64)
    hi = np.full(n, np.inf) if upper is None else np.asarray(upper, dtype=np.float64)
    x = np.clip(x, lo, hi)

    def evaluate(v):
        out = fun(v)
        r, J = out[0], out[1]
        e_data = out[2] if len(out) > 2 else float(r @ r)
        dv = v - m
        return r, J, e_data + float(p @ (dv * dv)) + float(lin @ v)

    r, J, E = evaluate(x)
    res = LMResult(x=x, energy=[E], n_eval=1)
    if bounds == "clip":
        return _clip_steps(evaluate, x, r, J, E, p, m, lin, lo, hi, res, max_iter, ftol, damping, max_tries,
                           callback, t0)
    mu = None
    nu = 2.0
    dec_prev = None
    for it in range(max_iter):
        res.n_iter = it + 1
        if callable(J):
            J = J()
        H = J.T @ J if normal is None else normal(J)
        H.flat[::n + 1] += p
        g = J.T @ r + p * (x - m) + 0.5 * lin  # half the gradient of E
        # projected gradient (zero where a bound blocks the descent)
        pg = np.where(((x <= lo) & (g > 0)) | ((x >= hi) & (g < 0)), 0.0, g)
        if np.max(np.abs(pg)) <= gtol:
            res.converged, res.message = True, "gradient below gtol"
            break
        dH = H.diagonal()
        D = np.maximum(dH, 1e-12 * max(dH.max(), 1e-300))
        if mu is None:
            mu = damping
        accepted = False
        while not accepted:
            Hmu = H.copy()
            Hmu.flat[::n + 1] += mu * D
            dx = box_qp(Hmu, g, lo - x, hi - x)
            pred = -(2.0 * g @ dx + dx @ (H @ dx))
            xn = x + dx
            rn, Jn, En = evaluate(xn)
            res.n_eval += 1
            rho = (E - En) / pred if pred > 0 else -1.0
            if rho > 0:
                accepted = True
                mu *= max(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3)
                nu = 2.0
            else:
                mu *= nu
                nu *= 2.0
                if mu > 1e16 or not np.isfinite(mu):
                    break
        if not accepted:
            res.converged, res.message = True, "no further decrease (damping exhausted)"
            break
        small_step = np.linalg.norm(dx) <= xtol * (np.linalg.norm(x) + xtol)
        dec = E - En
        small_decrease = dec <= ftol * max(E, 1e-300)
        near = False
        if extrapolate and not small_decrease and dec_prev is not None and dec < dec_prev:
            ratio = dec / dec_prev
            rest = dec * ratio / (1.0 - ratio)
            small_decrease = rest <= 0.1 * ftol * max(En, 1e-300)
            near = rest <= ftol * max(En, 1e-300)
        elif extrapolate and dec_prev is None:
            # no decrease before this one to extrapolate from (the first step, or the first after
            # ``update`` changed the objective): the step's model error |pred - dec| estimates the
            # decrease still to come (the Gauss-Newton model's error is what the step left over)
            near = abs(pred - dec) <= ftol * max(En, 1e-300)
        dec_prev = dec
        E_old = E
        x, r, J, E = xn, rn, Jn, En
        res.energy.append(E)
        if callback is not None:
            callback(it, x, E)
        if update is not None and update(x, E):
            r, J, E = evaluate(x)
            res.n_eval += 1
            res.energy.append(E)
            dec_prev = None
            continue
        predicted = False
        if near and predict and not (small_step or small_decrease):
            # the decrease the last Gauss-Newton model still sees from the new point (its decrement)
            if callable(J):
                J = J()
            gk = J.T @ r + p * (x - m) + 0.5 * lin
            try:
                d0 = box_qp(H, gk, lo - x, hi - x)
                predicted = -(2.0 * gk @ d0 + d0 @ (H @ d0)) <= 0.1 * ftol * max(E, 1e-300)
            except np.linalg.LinAlgError:
                pass
        if small_step or small_decrease or predicted:
            res.converged = True
            res.message = ("step below xtol" if small_step else "relative decrease below ftol"
                           if dec <= ftol * max(E_old, 1e-300) else "extrapolated decrease below ftol"
                           if small_decrease else "predicted decrease below ftol")
            break
    else:
        res.message = "max_iter reached"
    res.x = x
    res.time_ms = 1e3 * (time.perf_counter() - t0)
    return res


def _clip_steps(evaluate, x, r, J, E, p, m, lin, lo, hi, res, max_iter, ftol, damping, max_tries, callback, t0):
    """The ``bounds="clip"`` iterations of :func:`levenberg_marquardt` (see the module docstring)."""
    import scipy.linalg  # here, not at the top: the sparse fit's cold command line does without SciPy
    mu = damping
    pinned = hi <= lo
    res.message = "max_iter reached"
    for it in range(1, max_iter + 1):
        res.n_iter = it
        if callable(J):
            J = J()
        H = J.T @ J
        H[np.diag_indices_from(H)] += p
        g = J.T @ r + p * (x - m) + 0.5 * lin
        free = ~(pinned | ((x <= lo) & (g > 0)) | ((x >= hi) & (g < 0)))
        Hf = H[np.ix_(free, free)]
        gf = g[free]
        D = np.maximum(np.diag(Hf), 1e-12 * max(np.max(np.diag(Hf)), 1e-300))
        accepted = False
        for _ in range(max_tries):
            A = Hf + mu * np.diag(D)
            try:
                dxf = -scipy.linalg.cho_solve(scipy.linalg.cho_factor(A), gf)
            except np.linalg.LinAlgError:
                mu *= 10.0
                continue
            xn = x.copy()
            xn[free] += dxf
            xn = np.clip(xn, lo, hi)
            rn, Jn, En = evaluate(xn)
            res.n_eval += 1
            if En < E:
                accepted = True
                mu = max(mu / 3.0, 1e-9)
                break
            mu *= 4.0
        if not accepted:
            res.message = "no further decrease"
            break
        dec = E - En
        x, r, J, E = xn, rn, Jn, En
        res.energy.append(E)
        if callback is not None:
            callback(it, x, E)
        if dec <= ftol * max(E, 1e-300):
            res.converged, res.message = True, "relative decrease below ftol"
            break
    res.x = x
    res.time_ms = 1e3 * (time.perf_counter() - t0)
    return res
