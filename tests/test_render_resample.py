"""fxlab.render.resample: fields upsampled on rectangles, the prefiltered remap, and the
transfer's full-resolution assembly pieces built on them (side-by-side source, banded noise)."""
import cv2
import numpy as np
import pytest

from fxlab.render.resample import (REACH_LIMITS, SMALL_VAR, TAP_TAIL, discrete_gaussian, line_reach, line_taps,
                                   prefilter_reach, prefilter_weights, remap_points, remap_prefiltered, upsample_rect)
from fxlab.transfer.warp import prefilter_covariance
from fxlab.render.sampling import sample_bilinear

LEVELS = (0.0, 0.5, 1.0, 2.0)


def _smooth(shape, seed=0, sigma=2.0):
    rng = np.random.default_rng(seed)
    return cv2.GaussianBlur(rng.random(shape, dtype=np.float32), (0, 0), sigma)


@pytest.mark.parametrize("s", [0.25, 0.4, 1.0])
def test_upsample_rect_is_a_window_of_the_whole_upsampled_field(s):
    """Any rectangle equals that window of cv2.resize of the whole field (the same pixel-centre
    convention), to OpenCV's 1/32 px interpolation; s >= 1 is the field itself."""
    f = _smooth((40, 60, 5), 1)
    H, W = (40, 60) if s >= 1 else (int(round(40 / s)), int(round(60 / s)))
    whole = cv2.resize(f, (W, H), interpolation=cv2.INTER_LINEAR) if s < 1 else f
    for rows, cols in (((0, H), (0, W)), ((7, H // 2), (3, W - 5)), ((H - 9, H), (W - 1, W))):
        part = upsample_rect(f, s, rows, cols)
        assert part.shape == (rows[1] - rows[0], cols[1] - cols[0], 5)
        ref = whole[rows[0]:rows[1], cols[0]:cols[1]]
        # a smooth field changes by at most ~0.05 per cell: 1/32 cell of interpolation error
        assert np.abs(part - ref).max() < 2e-3
        out = np.zeros_like(part)
        assert upsample_rect(f, s, rows, cols, out=out) is not None and np.array_equal(out, part)


def test_upsample_rect_nearest_matches_remap_rounding():
    m = (np.random.default_rng(2).random((30, 50)) > 0.5).astype(np.uint8)
    s = 0.432
    mx = np.broadcast_to(((np.arange(5, 90, dtype=np.float32) + 0.5) * s - 0.5)[None, :], (40, 85))
    my = np.broadcast_to(((np.arange(10, 50, dtype=np.float32) + 0.5) * s - 0.5)[:, None], (40, 85))
    ref = cv2.remap(m, np.ascontiguousarray(mx), np.ascontiguousarray(my), cv2.INTER_NEAREST,
                    borderMode=cv2.BORDER_REPLICATE)
    assert np.array_equal(upsample_rect(m, s, (10, 50), (5, 90), cv2.INTER_NEAREST), ref)


def test_remap_points_is_bilinear_sampling():
    """On points of OpenCV's 1/32 px grid the samples are exact bilinear interpolation."""
    img = _smooth((30, 40, 3), 3)
    rng = np.random.default_rng(4)
    n = 3000  # more than one row of 1024
    q = np.round(rng.uniform([0, 0], [39, 29], (n, 2)) * 32) / 32
    v = remap_points(img, q[:, 0].astype(np.float32), q[:, 1].astype(np.float32))
    ref, ok = sample_bilinear(img, q)
    assert v.shape == (n, 3) and ok.all()
    np.testing.assert_allclose(v, ref, atol=2e-6)


def test_prefilter_weights_match_the_variance():
    """The mixture (1 - t) G(levels[i]) + t G(levels[i + 1]) has the variance sigma^2: t =
    (sigma^2 - l_i^2) / (l_{i+1}^2 - l_i^2) (linear in sigma it would be 0.5 at 0.25, a variance
    0.125 for 0.0625); sigma beyond the last level is clipped to it."""
    sg = np.array([0.0, 0.25, 0.5, 0.75, 1.0, 1.5, 2.0, 3.0])
    i, t = prefilter_weights(sg, LEVELS)
    assert i.tolist() == [0, 0, 1, 1, 2, 2, 2, 2]
    np.testing.assert_allclose(t, [0, 0.25, 0, 5 / 12, 0, 5 / 12, 1, 1], rtol=1e-6)
    lv = np.square(LEVELS)
    np.testing.assert_allclose((1 - t) * lv[i] + t * lv[i + 1], np.minimum(sg, 2.0) ** 2, rtol=1e-6)


def _iso(sig):
    """The isotropic covariance (h, w, 3) of per-pixel sigmas."""
    v = np.square(np.maximum(sig, 0)).astype(np.float32)
    return np.stack([v, np.zeros_like(v), v], -1)


def test_remap_prefiltered_isotropic_levels_and_stencil():
    """An isotropic covariance sigma^2 I: where its trace 2 sigma^2 exceeds SMALL_VAR each wanted
    pixel is (1 - t) L_i + t L_{i+1} of the image blurred at the two levels around its sigma, read
    at its map point (the stronger levels blurred per tile: the same values as a blur of the whole
    image); below, the 3x3 stencil I + sigma^2 / 2 (D_xx + D_yy) read there; unwanted pixels hold
    the unblurred sample."""
    rng = np.random.default_rng(5)
    img = rng.random((300, 700, 3), dtype=np.float32)  # sharp: the blur levels differ a lot
    h, w = 60, 80
    mx = rng.uniform(0, 699, (h, w)).astype(np.float32)
    my = rng.uniform(0, 299, (h, w)).astype(np.float32)
    sig = rng.uniform(-0.3, 2.5, (h, w)).astype(np.float32)
    where = rng.random((h, w)) > 0.2
    out = remap_prefiltered(img, mx, my, _iso(sig), where, LEVELS)
    blurred = [img] + [cv2.GaussianBlur(img, (0, 0), s) for s in LEVELS[1:]]
    samples = np.stack([cv2.remap(b, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
                        for b in blurred])
    i, t = prefilter_weights(np.maximum(sig, 0), LEVELS)
    yy, xx = np.mgrid[0:h, 0:w]
    ref = (1 - t[..., None]) * samples[i, yy, xx] + t[..., None] * samples[i + 1, yy, xx]
    lap = cv2.filter2D(img, -1, np.array([[0, 1, 0], [1, -4, 1], [0, 1, 0]], np.float32))
    stencil = samples[0] + 0.5 * np.square(sig)[..., None] * cv2.remap(lap, mx, my, cv2.INTER_LINEAR,
                                                                       borderMode=cv2.BORDER_REPLICATE)
    v = 2 * np.square(np.maximum(sig, 0))
    ref = np.where((v <= SMALL_VAR)[..., None], stencil, ref)
    ref = np.where((where & (sig > 0))[..., None], ref, samples[0])
    assert (where & (v > SMALL_VAR)).sum() > 1000 and (where & (sig > 0) & (v <= SMALL_VAR)).sum() > 100
    assert np.abs(out - ref).max() < 1e-5


def test_discrete_gaussian_has_the_variance_and_response():
    """exp(-t) I_n(t): weights summing to 1, variance t, response exp(-t (1 - cos 2 pi f)); the
    taps of line_reach leave out at most TAP_TAIL."""
    t = np.array([0.01, 0.3, 1.0, 4.0])
    w = discrete_gaussian(t, 30)
    n = np.arange(31)[:, None]
    np.testing.assert_allclose(w[0] + 2 * w[1:].sum(0), 1.0, atol=1e-8)
    np.testing.assert_allclose(2 * (w * n * n).sum(0), t, rtol=1e-8)
    for f in (0.1, 0.3, 0.5):
        resp = w[0] + 2 * (w[1:] * np.cos(2 * np.pi * f * n[1:])).sum(0)
        np.testing.assert_allclose(resp, np.exp(-t * (1 - np.cos(2 * np.pi * f))), rtol=1e-8)
    for tv in t:
        k = line_reach(tv)
        wk = discrete_gaussian(np.array([tv]), k)[:, 0]
        assert wk[0] + 2 * wk[1:].sum() >= 1 - TAP_TAIL
        assert k == 1 or wk[0] + 2 * wk[1:-1].sum() < 1 - TAP_TAIL  # the fewest taps that do
    # the stencil's range: its error at the Nyquist frequency exp(-2 t) - (1 - 2 t) within TAP_TAIL
    err = lambda v: np.exp(-2 * v) - (1 - 2 * v)  # noqa: E731
    assert err(SMALL_VAR) <= TAP_TAIL < err(SMALL_VAR + 1e-4) and line_reach(SMALL_VAR) == 1


def test_reach_limits_are_the_bisected_line_reach():
    """REACH_LIMITS[k - 1] is the largest variance line_reach holds within k taps, solved again
    by bisection (rounded down by at most 1e-5); line_taps equals line_reach on a grid, and the
    prefilter's footprint is the one line_reach gives."""
    for k, lim in enumerate(REACH_LIMITS, 1):
        lo, hi = 0.0, 20.0
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if line_reach(mid) <= k else (lo, mid)
        assert lo - 1e-5 <= lim <= lo, (k, lim, lo)
    v = np.concatenate([np.linspace(0, 17, 400), np.array(REACH_LIMITS), np.array(REACH_LIMITS) + 2e-5])
    assert line_taps(v).tolist() == [line_reach(x) for x in v]
    lv = float(LEVELS[-1]) ** 2
    assert prefilter_reach(LEVELS) == max(line_reach(lv * (1 - f)) + int(np.ceil(4 * np.sqrt(lv * f)))
                                          for f in np.linspace(0, 1, 65)) + 2


def test_prefilter_covariance_is_the_minification_only():
    """(J J^T - I) / 4 with the negative part dropped: a compression by k along a direction u
    gives (k^2 - 1) / 4 u u^T, a magnification or a rotation nothing."""
    yy, xx = np.mgrid[0:20, 0:20].astype(np.float64)
    x = np.stack([xx, yy], -1)
    for k, ang, m in ((3.0, 0.0, 1.0), (3.0, 0.6, 1.0), (2.0, 1.1, 0.5), (0.5, 0.3, 0.8), (1.0, 0.0, 1.0)):
        R = np.array([[np.cos(ang), -np.sin(ang)], [np.sin(ang), np.cos(ang)]])
        A = R @ np.diag([k, m]) @ R.T
        cov = prefilter_covariance((x @ A.T).astype(np.float32))[10, 10]
        u = R[:, 0]
        ref = max(k * k - 1, 0) / 4 * np.outer(u, u) + max(m * m - 1, 0) / 4 * np.outer(R[:, 1], R[:, 1])
        np.testing.assert_allclose(cov, [ref[0, 0], ref[0, 1], ref[1, 1]], atol=1e-5)
        # a pure rotation: nothing
    Rz = np.array([[np.cos(0.7), -np.sin(0.7)], [np.sin(0.7), np.cos(0.7)]])
    assert np.abs(prefilter_covariance((x @ Rz.T).astype(np.float32))[10, 10]).max() < 1e-5


def test_small_covariance_stencil_on_a_diagonal():
    """A covariance t u u^T below SMALL_VAR along the diagonal u = (1, 1) / sqrt 2, read at the
    pixel centres (so no bilinear loss): the stencil is [t/4, 1 - t/2, t/4] along the diagonal
    (variance t), so a sinusoid along u comes out with 1 - t/2 (1 - cos 2 pi f sqrt 2), within
    TAP_TAIL of the discrete Gaussian's exp(-t/2 (1 - cos 2 pi f sqrt 2)), and one across u
    unchanged (the mixed difference's stencil would give 1 - 2 pi^2 f^2 t (1 - ...) there, 0.988).
    The same with the other diagonal."""
    t, f, N = 0.03, 0.25, 96
    yy, xx = np.mgrid[0:N, 0:N].astype(np.float32)
    a = 2 * np.pi * f * np.sqrt(2)
    for su in (1, -1):
        cov = np.broadcast_to(np.array([t / 2, su * t / 2, t / 2], np.float32), (N, N, 3)).copy()
        for sign, expect in ((su, 1 - t / 2 * (1 - np.cos(a))), (-su, 1.0)):
            fv = np.array([f / np.sqrt(2), sign * f / np.sqrt(2)])
            img = (0.5 + 0.4 * np.cos(2 * np.pi * (fv[0] * xx + fv[1] * yy)))[..., None].repeat(3, -1)
            out = remap_prefiltered(img.astype(np.float32), xx, yy, cov, np.ones((N, N), bool), LEVELS)
            amp = _amplitude(out[4:-4, 4:-4, 0], fv) / 0.4
            assert abs(amp - expect) < 1e-4, (su, sign, amp, expect)
    assert abs(np.exp(-t / 2 * (1 - np.cos(a))) - (1 - t / 2 * (1 - np.cos(a)))) < TAP_TAIL


def test_small_covariance_stencil_keeps_the_variance():
    """Any covariance below SMALL_VAR, axis-aligned, diagonal or oblique: the stencil's kernel
    (its response to a unit impulse) sums to 1, has zero mean and the covariance itself."""
    from fxlab.render.resample import _second_differences, _stencil_weights
    imp = np.zeros((7, 7, 1), np.float32)
    imp[3, 3] = 1
    d = [x.reshape(7, 7) for x in _second_differences(imp)]
    yy, xx = np.mgrid[-3:4, -3:4]
    rng = np.random.default_rng(8)
    for _ in range(20):
        ang, l1 = rng.uniform(0, np.pi), rng.uniform(0, SMALL_VAR)
        l2 = rng.uniform(0, SMALL_VAR - l1)
        u = np.array([np.cos(ang), np.sin(ang)])
        S = l1 * np.outer(u, u) + l2 * np.outer(u[::-1] * [-1, 1], u[::-1] * [-1, 1])
        c = _stencil_weights(*(np.float32([v]) for v in (S[0, 0], S[0, 1], S[1, 1])))
        k = imp.reshape(7, 7) + sum(ci[0] * di for ci, di in zip(c, d))
        assert abs(k.sum() - 1) < 1e-6 and abs((k * xx).sum()) < 1e-7 and abs((k * yy).sum()) < 1e-7
        np.testing.assert_allclose([(k * xx * xx).sum(), (k * xx * yy).sum(), (k * yy * yy).sum()],
                                   [S[0, 0], S[0, 1], S[1, 1]], atol=1e-7)
        if abs(S[0, 1]) <= min(S[0, 0], S[1, 1]):
            assert k.min() >= 0


@pytest.mark.parametrize("ang", [0.0, 0.6, 2.0])
def test_large_covariance_blurs_along_its_major_axis(ang):
    """A covariance 9 u u^T, beyond the largest level: clipped to 4 u u^T along the same axis u.
    Read at the pixel centres, a sinusoid of f cycles per px along u comes out with the discrete
    Gaussian's exp(-4 (1 - cos 2 pi f)) (0.47), one across u unchanged; tolerance: the taps'
    bilinear reads off the grid attenuate f = 0.1 by at most 1 - cos(pi f) = 4.9 %, their cut
    tails by TAP_TAIL. The axis taken from the clipped eigenvalue would swap the two (x kept,
    y blurred for u = x)."""
    f, N = 0.1, 120
    u = np.array([np.cos(ang), np.sin(ang)])
    n = np.array([-u[1], u[0]])
    S = 9 * np.outer(u, u)
    cov = np.broadcast_to(np.float32([S[0, 0], S[0, 1], S[1, 1]]), (N, N, 3)).copy()
    yy, xx = np.mgrid[0:N, 0:N].astype(np.float32)
    for d, expect in ((u, np.exp(-4 * (1 - np.cos(2 * np.pi * f)))), (n, 1.0)):
        img = (0.5 + 0.4 * np.cos(2 * np.pi * f * (d[0] * xx + d[1] * yy)))[..., None].repeat(3, -1)
        out = remap_prefiltered(img.astype(np.float32), xx, yy, cov, np.ones((N, N), bool), LEVELS)
        amp = _amplitude(out[16:-16, 16:-16, 0], f * d) / 0.4
        assert expect * (1 - 0.049 - 0.01) <= amp <= expect * 1.01, (ang, d, amp, expect)


def _amplitude(img, fvec):
    """Least-squares amplitude of the sinusoid of frequency ``fvec`` (cycles/px, (x, y)) in img."""
    h, w = img.shape
    yy, xx = np.mgrid[0:h, 0:w]
    ph = 2 * np.pi * (fvec[0] * xx + fvec[1] * yy)
    A = np.stack([np.cos(ph).ravel(), np.sin(ph).ravel(), np.ones(h * w)], 1)
    c = np.linalg.lstsq(A, img.ravel().astype(np.float64), rcond=None)[0]
    return float(np.hypot(c[0], c[1]))


@pytest.mark.parametrize("k, ang", [(3.0, 0.0), (3.0, 0.6), (2.0, 1.2), (0.5, 0.4)])
def test_prefiltered_warp_attenuates_only_the_minified_direction(k, ang):
    """A warp q = A x compressing by k along u (A = R diag(k, 1) R^T): a sinusoid of f cycles per
    source px along u comes out with the prefilter's response exp(-t (1 - cos 2 pi f)) (the
    discrete Gaussian of variance t = (k^2 - 1) / 4 along u); one across u (a direction the warp
    keeps) and any sinusoid under a magnifying warp (k < 1) keep their amplitude. Tolerance: the
    bilinear reads at fractional offsets attenuate f = 0.1 by at most 1 - cos(pi f) = 4.9 %, the
    taps' cut tails are below 0.2 %. An isotropic prefilter of the largest compression (sigma
    along both axes) would attenuate the across sinusoid as much as the along one, and fail."""
    f = 0.1
    R = np.array([[np.cos(ang), -np.sin(ang)], [np.sin(ang), np.cos(ang)]])
    A = R @ np.diag([k, 1.0]) @ R.T
    h = w = 80
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float64)
    q = (np.stack([xx, yy], -1) @ A.T + 60).astype(np.float32)
    cov = prefilter_covariance(q)
    N = 500
    Y, X = np.mgrid[0:N, 0:N].astype(np.float32)
    sig2 = max(k * k - 1, 0) / 4
    for d, expect in ((R[:, 0], np.exp(-sig2 * (1 - np.cos(2 * np.pi * f)))), (R[:, 1], 1.0)):
        img = (0.5 + 0.4 * np.cos(2 * np.pi * f * (d[0] * X + d[1] * Y)))[..., None].repeat(3, -1)
        out = remap_prefiltered(img.astype(np.float32), q[..., 0], q[..., 1], cov, np.ones((h, w), bool),
                                LEVELS)
        amp = _amplitude(out[..., 1], A.T @ (f * d)) / 0.4
        assert expect * (1 - 0.049 - 0.01) <= amp <= expect * 1.01, (d, amp, expect)
    if k > 1:
        assert np.exp(-sig2 * (1 - np.cos(2 * np.pi * f))) < 0.9  # the effect: more than twice the tolerance


def test_side_by_side_source_equals_separate_reads():
    """The slab buffer [S | mirror | mirror | T]: one blur of it equals the separate blurs of S
    and T on their own columns (the mirror is what BORDER_REFLECT_101 would show each)."""
    from fxlab.transfer.formation import _SourceBuffer
    rng = np.random.default_rng(6)
    for m in (40, 7):  # wider and narrower than the gap
        S, T = rng.random((25, m, 3), dtype=np.float32), rng.random((25, m, 3), dtype=np.float32)
        sb = _SourceBuffer(10)
        src = sb.get(25, m, True)
        src[:, :m], src[:, m + 20:] = S, T
        sb.mirror(src, m)
        for sigma in (0.5, 1.0, 2.0):
            b = cv2.GaussianBlur(src, (0, 0), sigma)
            np.testing.assert_allclose(b[:, :m], cv2.GaussianBlur(S, (0, 0), sigma), atol=1e-6)
            np.testing.assert_allclose(b[:, m + 20:], cv2.GaussianBlur(T, (0, 0), sigma), atol=1e-6)


def test_target_noise_on_bands_matches_the_whole_box():
    """The banded noise estimate (at most NOISE_PIXELS) is within 3 % of Immerkaer's estimate on
    the whole box, for white noise of a known sigma on a smooth image (sampling error ~1e-3)."""
    import fxlab.transfer.formation as fm
    from fxlab.transfer import interior as itr
    from fxlab.transfer.shading import LUMA
    rng = np.random.default_rng(7)
    H, W = 2400, 1500  # 3.6 MP: more than NOISE_PIXELS
    base = cv2.resize(rng.random((24, 15, 3), dtype=np.float32), (W, H), interpolation=cv2.INTER_CUBIC)
    Tb = np.clip(base + rng.normal(0, 0.02, (H, W, 3)).astype(np.float32), 0, 1)
    C = np.zeros((240, 150), bool)
    C[30:200, 20:130] = True
    a = np.zeros((240, 150), np.float32)
    a[100:120, 60:80] = 1.0
    s = 0.1
    banded = fm._target_noise(Tb, C, a, s)
    m = (upsample_rect(C.astype(np.uint8), s, (0, H), (0, W), cv2.INTER_NEAREST) > 0) & \
        ~(upsample_rect(a, s, (0, H), (0, W)) > 0)
    whole = itr.noise_sigma(Tb @ LUMA.astype(np.float32), m)
    assert whole > 0.005
    assert abs(banded - whole) < 0.03 * whole
