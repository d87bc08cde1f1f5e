"""Tests of ``flexsat.mussv`` against exact cases and SLICOT AB13MD."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import minimize_scalar

import flexsat
from flexsat.robust._structure import parse_blocks


def crandn(rng, *shape):
    return rng.standard_normal(shape) + 1j * rng.standard_normal(shape)


def sizes(blocks):
    st = parse_blocks(blocks)
    return st.n_q, st.n_p


def check_delta(m, res, blocks, tol=1e-9):
    """The perturbation is structured, singularising and of norm 1/lower."""
    assert res.delta is not None
    st = parse_blocks(blocks)
    assert st.off_structure(res.delta) < 1e-12 * max(1.0, np.abs(res.delta).max())
    n = m.shape[0]
    assert abs(np.linalg.det(np.eye(n) - m @ res.delta)) < tol
    assert np.linalg.norm(res.delta, 2) == pytest.approx(1.0 / res.lower, rel=1e-9)


def check_certificate(m, res):
    """FTD LMI negative semidefinite at upper, YND singular value form <= 1."""
    lmi = res.lmi(m)
    scale = res.upper ** 2 * np.linalg.norm(res.D, 2)
    assert np.allclose(lmi, lmi.conj().T)
    assert np.linalg.eigvalsh(lmi).max() <= 1e-9 * scale
    assert np.all(np.linalg.eigvalsh(res.D) > 0)
    ynd = res.ynd(m)
    if ynd is not None:
        assert np.linalg.norm(ynd, 2) <= 1 + 1e-9


@pytest.mark.parametrize("seed", [0, 1])
def test_full_block_is_max_singular_value(seed):
    rng = np.random.default_rng(seed)
    m = crandn(rng, 5, 7)  # Delta is 7 x 5
    blocks = [[7, 5]]
    res = flexsat.mussv(m, blocks)
    smax = np.linalg.norm(m, 2)
    assert res.upper == pytest.approx(smax, rel=1e-8)
    assert res.lower == pytest.approx(smax, rel=1e-6)
    check_delta(m, res, blocks)
    check_certificate(m, res)


@pytest.mark.parametrize("seed", [0, 1])
def test_repeated_complex_scalar_is_spectral_radius(seed):
    rng = np.random.default_rng(seed)
    m = crandn(rng, 6, 6)
    res = flexsat.mussv(m, [[6, 0]])
    rho = max(abs(np.linalg.eigvals(m)))
    assert res.upper == pytest.approx(rho, rel=1e-5)
    assert res.lower == pytest.approx(rho, rel=1e-9)
    assert res.upper >= rho * (1 - 1e-9)
    check_delta(m, res, [[6, 0]])
    check_certificate(m, res)


def test_repeated_real_scalar_is_largest_real_eigenvalue():
    rng = np.random.default_rng(5)
    lam = np.array([2.5, -1.0, 0.3 + 2j, 0.3 - 1j, -3 + 0.5j, 1j, 0.5, 2 + 2j])
    v = crandn(rng, 8, 8)
    m = v @ np.diag(lam) @ np.linalg.inv(v)
    res = flexsat.mussv(m, [[-8, 0]])
    assert res.lower == pytest.approx(2.5, rel=1e-9)
    assert res.upper == pytest.approx(2.5, rel=1e-5)
    check_delta(m, res, [[-8, 0]])
    check_certificate(m, res)


def test_repeated_real_scalar_without_real_eigenvalue_is_zero():
    rng = np.random.default_rng(6)
    lam = np.array([0.3 + 2j, 0.3 - 1j, -3 + 0.5j, 1j, 2 + 2j, 1 - 1j])
    v = crandn(rng, 6, 6)
    m = v @ np.diag(lam) @ np.linalg.inv(v)
    res = flexsat.mussv(m, [[-6, 0]])
    assert res.lower == 0.0
    assert res.delta is None
    assert res.upper <= 1e-6 * np.linalg.norm(m, 2)


def young_rank_one(a, b, blocks):
    """Young (1994) / Chen, Fan, Nett (1994) exact mu of ``M = a b^H``.

    ``mu = inf_x sum_real |Re z_i + x Im z_i| + sqrt(1 + x^2) sum_complex |z_i|`` with
    ``z_i = b_i^H a_i`` for repeated scalars and ``|z_i| = |a_i| |b_i|`` for full blocks.
    Evaluated by brute force over ``x = tan(theta)`` then Brent refinement.
    """
    st = parse_blocks(blocks)
    zr, zc = [], 0.0
    for i in range(st.nblocks):
        ai, bi = a[st.rows(i)], b[st.cols(i)]
        if st.kind[i] == "r":
            zr.append(np.vdot(bi, ai))
        elif st.kind[i] == "c":
            zc += abs(np.vdot(bi, ai))
        else:
            zc += np.linalg.norm(ai) * np.linalg.norm(bi)
    zr = np.array(zr)

    def f(x):
        return np.sum(np.abs(zr.real + x * zr.imag)) + np.sqrt(1 + x * x) * zc

    th = np.linspace(-np.pi / 2 + 1e-9, np.pi / 2 - 1e-9, 200001)
    xs = np.tan(th)
    vals = np.array([f(x) for x in xs[::50]])
    k = int(np.argmin(vals)) * 50
    lo, hi = xs[max(k - 60, 0)], xs[min(k + 60, len(xs) - 1)]
    best = minimize_scalar(f, bounds=(lo, hi), method="bounded",
                           options={"xatol": 1e-13}).fun
    # the infimum may be at a breakpoint -Re z / Im z (kink): check them
    brk = [-z.real / z.imag for z in zr if z.imag != 0]
    return min([best, *[f(x) for x in brk]])


@pytest.mark.parametrize("blocks", [
    [[-1, 0], [-1, 0], [-1, 0]],
    [[-1, 0], [1, 0], [-2, 0], [2, 1]],
    [[-2, 0], [-1, 0], [3, 0]],
    [[1, 0], [2, 2], [-1, 0]],
])
def test_rank_one_mixed_matches_young_formula(blocks):
    rng = np.random.default_rng(11)
    n_q, n_p = sizes(blocks)
    a, b = crandn(rng, n_q), crandn(rng, n_p)
    m = np.outer(a, b.conj())
    exact = young_rank_one(a, b, blocks)
    res = flexsat.mussv(m, blocks)
    assert res.upper == pytest.approx(exact, rel=1e-4)
    assert res.lower == pytest.approx(exact, rel=1e-4)
    assert res.lower <= res.upper * (1 + 1e-9)
    check_delta(m, res, blocks)
    check_certificate(m, res)


@pytest.mark.parametrize("n, seed", [(6, 0), (10, 1), (16, 2)])
def test_upper_never_above_ab13md(n, seed):
    slycot = pytest.importorskip("slycot")
    rng = np.random.default_rng(seed)
    kinds = rng.integers(0, 2, n)  # 0 real, 1 complex, all 1 x 1
    blocks = [[-1, 0] if k == 0 else [1, 0] for k in kinds]
    m = crandn(rng, n, n)
    ref, *_ = slycot.ab13md(m, np.ones(n, dtype=int), np.where(kinds == 0, 1, 2))
    res = flexsat.mussv(m, blocks)
    assert res.upper <= ref * (1 + 1e-7)
    assert res.lower <= res.upper * (1 + 1e-12)
    check_certificate(m, res)


def test_repeated_real_blocks_beat_ab13md_scalar_expansion():
    """AB13MD only takes 1x1 real blocks; splitting a repeated real block into independent
    scalars gives a valid but larger bound, which full D,G blocks must not exceed."""
    slycot = pytest.importorskip("slycot")
    rng = np.random.default_rng(4)
    blocks = [[-3, 0], [-2, 0], [2, 0], [-1, 0]]
    n = 8
    m = crandn(rng, n, n)
    # the complex repeated 2-block cannot be split: give AB13MD a full 2x2 block instead
    # (a larger uncertainty set), so its bound is larger still.
    nblock = np.array([1, 1, 1, 1, 1, 2, 1])
    itype = np.array([1, 1, 1, 1, 1, 2, 1])
    ref, *_ = slycot.ab13md(m, nblock, itype)
    res = flexsat.mussv(m, blocks)
    assert res.upper <= ref * (1 + 1e-7)
    check_certificate(m, res)


@pytest.mark.parametrize("seed", range(4))
def test_lower_below_upper_random_structures(seed):
    rng = np.random.default_rng(100 + seed)
    pool = [[-1, 0], [-2, 0], [1, 0], [2, 0], [2, 2], [1, 2], [-3, 0]]
    blocks = [pool[k] for k in rng.integers(0, len(pool), 4)]
    n_q, n_p = sizes(blocks)
    m = crandn(rng, n_q, n_p)
    res = flexsat.mussv(m, blocks, seed=seed)
    assert 0 <= res.lower <= res.upper * (1 + 1e-9)
    if res.delta is not None:
        check_delta(m, res, blocks)
    check_certificate(m, res)


def test_real_matrix_real_blocks_lower_bound_tight():
    """A real M with scalar real blocks: at the boundary of the box, det(I - M Delta) is a
    multilinear polynomial in the deltas, so the exact mu follows from a fine search over
    the box's edges (independent of the bound algorithms)."""
    rng = np.random.default_rng(8)
    m = rng.standard_normal((3, 3))
    blocks = [[-1, 0]] * 3
    res = flexsat.mussv(m, blocks, restarts=8)
    # exact: smallest t with det(I - M diag(d)) = 0, ||d||_inf = t; for a fixed direction
    # on the cube surface the determinant along the ray is a cubic in t.
    g = np.linspace(-1, 1, 201)
    uu, vv = np.meshgrid(g, g)
    best = np.inf
    for face in range(3):
        others = [i for i in range(3) if i != face]
        for s in (-1.0, 1.0):
            d = np.empty((uu.size, 3))
            d[:, face] = s
            d[:, others[0]], d[:, others[1]] = uu.ravel(), vv.ravel()
            # det(I - t M D) = 0  <=>  1/t is a real positive eigenvalue of M D
            ev = np.linalg.eigvals(m[None, :, :] * d[:, None, :])
            ok = (np.abs(ev.imag) < 1e-12) & (ev.real > 0)
            if ok.any():
                best = min(best, 1.0 / ev.real[ok].max())
    exact = 1.0 / best
    assert res.lower == pytest.approx(exact, rel=2e-2)
    assert res.upper >= exact * (1 - 1e-9)
    check_delta(m, res, blocks)


def test_batch_matches_single_calls():
    rng = np.random.default_rng(9)
    blocks = [[-2, 0], [1, 0], [2, 2]]
    ms = crandn(rng, 3, 5, 5)
    batch = flexsat.mussv(ms, blocks)
    assert batch.upper.shape == (3,) and batch.lower.shape == (3,)
    for k in range(3):
        single = flexsat.mussv(ms[k], blocks)
        assert batch.upper[k] == pytest.approx(single.upper, rel=1e-5)
        assert batch.lower[k] <= batch.upper[k] * (1 + 1e-9)


def test_bad_inputs_raise():
    m = np.eye(3)
    with pytest.raises(ValueError, match="blocks"):
        flexsat.mussv(m, [[0, 0], [3, 0]])
    with pytest.raises(ValueError, match="M"):
        flexsat.mussv(m, [[2, 0]])
    with pytest.raises(ValueError, match="blocks"):
        flexsat.mussv(m, [[-1, 2], [1, 0]])
    with pytest.raises(TypeError, match="M"):
        flexsat.mussv("abc", [[1, 0]])
    with pytest.raises(ValueError, match="M"):
        flexsat.mussv(np.full((2, 2), np.nan), [[2, 0]])
    with pytest.raises(ValueError, match="tol"):
        flexsat.mussv(m, [[3, 0]], tol=2.0)


def test_repeated_real_blocks_badly_scaled_within_blocks():
    """Matrix D scalings far from identity inside repeated real blocks still converge.

    ``T M T^-1`` with ``T`` commuting with the structure has the same mu; the optimal D of
    the scaled problem is ill-conditioned inside each block (condition number 1e3), which
    the matrix balancing start and the log parametrisation (``Dh = expm(S)``) handle.
    """
    rng = np.random.default_rng(11)
    ks = [4, 4, 3, 2, 4, 3, 2, 4]
    n = sum(ks)
    m0 = crandn(rng, n, n) / np.sqrt(n)
    ts = []
    for k in ks:
        q = np.linalg.qr(crandn(rng, k, k))[0]
        ts.append(q @ np.diag(np.logspace(-1.5, 1.5, k)) @ q.conj().T)
    t = np.zeros((n, n), dtype=complex)
    off = np.cumsum([0] + ks)
    for i, ti in enumerate(ts):
        t[off[i]:off[i + 1], off[i]:off[i + 1]] = ti
    m = t @ m0 @ np.linalg.inv(t)
    blocks = [[-k, 0] for k in ks]
    ref = flexsat.mussv(m0, blocks, maxiter=400, lower=False, tol=1e-4)
    res = flexsat.mussv(m, blocks, maxiter=400, lower=False, tol=1e-4)
    assert res.upper < 1.1 * ref.upper  # was ~22x (45 vs 2.04) with scalar Osborne, linear Dh
    check_certificate(m, res)


def test_rank_reduction_keeps_the_determinant_and_mu():
    """Sylvester's identity det(I - U W Delta) = det(I - W U Delta') (robust._rank)."""
    from flexsat.robust._rank import reduce_repeated

    rng = np.random.default_rng(7)
    sizes = np.array([3, 2, 4, 1])
    n = sizes.sum()
    m = rng.standard_normal((n, n))
    off = np.concatenate([[0], np.cumsum(sizes)])
    m[:, off[2]:off[3]] = rng.standard_normal((n, 2)) @ rng.standard_normal((2, 4))  # rank 2
    m[off[0]:off[1]] = np.outer(rng.standard_normal(3), m[0])  # rank 1, keeps the above
    m[off[3]:off[4]] = 0.0  # the last block cannot act
    mr, sr = reduce_repeated(m, sizes)
    assert list(sr) == [1, 2, 2, 0]
    for _ in range(5):
        d = rng.uniform(-2, 2, sizes.size)
        full = np.linalg.det(np.eye(n) - m * np.repeat(d, sizes)[None, :])
        red = np.linalg.det(np.eye(sr.sum()) - mr * np.repeat(d, sr)[None, :])
        assert red == pytest.approx(full, rel=1e-10)
    # same mu (real repeated scalars): the reduced bounds bracket the full problem's
    keep = sr > 0
    r_full = flexsat.mussv(m, [[-int(k), 0] for k in sizes])
    r_red = flexsat.mussv(mr, [[-int(k), 0] for k in sr[keep]])
    assert r_red.lower <= r_full.upper * (1 + 1e-9)
    assert r_full.lower <= r_red.upper * (1 + 1e-9)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_real_matrix_with_repeated_real_blocks_has_a_valid_certificate(seed):
    """A real M (as at w = 0) with repeated real scalars: the full Hermitian D blocks are
    complex in general, so the certificate is checked on the complex FTD LMI built from
    the returned D, G and the original M (independent of the solver's scaled matrix)."""
    rng = np.random.default_rng(seed)
    blocks = [[-3, 0], [-2, 0], [-4, 0]]
    m = rng.standard_normal((9, 9))
    res = flexsat.mussv(m, blocks, maxiter=300)
    check_certificate(m, res)
    assert 0 <= res.lower <= res.upper * (1 + 1e-9)
    if res.lower > 0:
        check_delta(m, res, blocks)


def test_eigen_triple_continued_by_inverse_iteration_matches_full_eig():
    """The Newton steps' eigen-triple near 1 (two-sided inverse iteration from the previous
    triple) is the triple of LAPACK's full eigendecomposition: same eigenvalue, and left
    and right vectors with round-off residuals."""
    import scipy.linalg as sla

    from flexsat.robust._lower import _eig_near_one

    rng = np.random.default_rng(7)
    n = 30
    e0 = rng.standard_normal((n, n)) + 1j * rng.standard_normal((n, n))
    lam, vl, vr = sla.eig(e0, left=True, right=True)
    k = int(np.argmin(np.abs(lam - 2.0)))
    e0 = e0 / lam[k]  # an eigenvalue exactly at 1
    prev = _eig_near_one(e0)
    assert abs(prev[0] - 1.0) < 1e-10
    e1 = e0 + 1e-3 * (rng.standard_normal((n, n)) + 1j * rng.standard_normal((n, n)))
    lam1, y1, x1 = _eig_near_one(e1, prev)
    ref = sla.eigvals(e1)
    assert np.min(np.abs(ref - lam1)) < 1e-10 * max(1.0, abs(lam1))
    assert abs(lam1 - ref[np.argmin(np.abs(ref - 1.0))]) < 1e-10
    assert np.linalg.norm(e1 @ x1 - lam1 * x1) < 1e-10 * np.linalg.norm(e1, 1)
    assert np.linalg.norm(e1.conj().T @ y1 - np.conj(lam1) * y1) < 1e-10 * np.linalg.norm(e1, 1)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_matrix_balanced_start_never_worse_than_scalar_osborne(seed):
    """The matrix sweeps of the start must not lose to the plain Osborne start, also on
    rank-deficient block rows, where an unguarded sweep made a D block singular."""
    from flexsat.robust import _upper

    rng = np.random.default_rng(seed)
    blocks = [[-3, 0], [-4, 0], [-2, 0], [-1, 0], [-3, 0]]
    n = 13
    m = rng.standard_normal((n, 4)) @ rng.standard_normal((4, n))  # rank 4
    m = m + 1j * (rng.standard_normal((n, 3)) @ rng.standard_normal((3, n)))
    m[3:7] *= 1e-4  # nearly vanishing rows of one repeated block
    st = parse_blocks(blocks, m.shape)
    lay = _upper._layout(st)
    prob = _upper._Problem(m / np.abs(m).max(), st, lay)
    saved = _upper._MSWEEPS
    try:
        _upper._MSWEEPS = 0
        scalar = prob.lam_max(prob.osborne())
        _upper._MSWEEPS = saved
        full = prob.lam_max(prob.osborne())
    finally:
        _upper._MSWEEPS = saved
    assert np.isfinite(full) and full <= scalar * (1 + 1e-12)


def test_robust_mussv_is_the_function():
    import flexsat.robust

    assert flexsat.robust.mussv is flexsat.mussv
    assert callable(flexsat.robust.mussv)


@pytest.mark.parametrize("seed, n", [(0, 100), (1, 120)])
def test_large_repeated_real_rank_one_cold_start_within_tol_of_young_formula(seed, n):
    """Cold start on a 100-120 channel repeated-real structure (blocks of 1..6, the default
    tol 1e-3 above 64 channels: coarse stages in single precision, the measured G metric)
    against the exact rank-one value (the D,G bound is exact for rank one: Young 1994)."""
    rng = np.random.default_rng(seed)
    ks: list[int] = []
    while sum(ks) < n:
        ks.append(int(rng.integers(1, 7)))
    ks[-1] -= sum(ks) - n
    blocks = [[-k, 0] for k in ks]
    a, b = crandn(rng, n), crandn(rng, n)
    m = np.outer(a, b.conj())
    exact = young_rank_one(a, b, blocks)
    res = flexsat.mussv(m, blocks, lower=False)
    # measured 6e-4 and 1.5e-3 above; 3.6e-3 for both before the G metric (~830 evaluations)
    assert exact * (1 - 1e-9) <= res.upper <= exact * (1 + 2e-3)
    check_certificate(m, res)


def test_curvature_probe_metric_scales_g_against_d():
    """The D/G curvature ratio of _metric against a finite-difference Hessian diagonal."""
    from flexsat.robust import _upper

    rng = np.random.default_rng(3)
    blocks = [[-2, 0], [-3, 0], [-1, 0], [-2, 0]]
    m = crandn(rng, 8, 8) * 5.0
    st = parse_blocks(blocks, m.shape)
    lay = _upper._layout(st)
    prob = _upper._Problem(m / np.abs(m).max(), st, lay)
    x = prob.osborne()
    x[lay.slices[("g", 0)]] += 0.01 * rng.standard_normal(lay.slices[("g", 0)].stop
                                                           - lay.slices[("g", 0)].start)
    t = 1e-2 * prob.lam_max(x)
    metric = _upper._metric(prob, x, t)
    isg = np.zeros(lay.nparam, dtype=bool)
    for gi in range(len(lay.ggroups)):
        isg[lay.slices[("g", gi)]] = True
    assert np.all(metric[~isg] == 1.0) and np.ptp(metric[isg]) == 0.0
    diag = np.empty(lay.nparam)
    h = 1e-5
    for k in range(lay.nparam):
        e = np.zeros(lay.nparam)
        e[k] = h
        diag[k] = (prob.fun(x + e, t)[1][k] - prob.fun(x - e, t)[1][k]) / (2 * h)
    ratio = diag[~isg].mean() / diag[isg].mean()
    # one Hutchinson sample per group: within a factor 2 of the true ratio of the means
    # (here above 1, where _metric does not clip it)
    assert ratio > 2.0
    assert 0.5 * ratio < metric[isg][0] < 2.0 * ratio


def test_warm_start_reuses_the_measured_curvature_ratio():
    """A warm solve takes the neighbour's D/G curvature ratio instead of measuring it."""
    rng = np.random.default_rng(5)
    blocks = [[-3, 0], [-2, 0], [-4, 0], [-1, 0]] * 6  # 60 channels
    n = 60
    m1 = crandn(rng, n, n) / np.sqrt(n)
    m2 = m1 + 1e-3 * crandn(rng, n, n) / np.sqrt(n)
    r1 = flexsat.mussv(m1, blocks, lower=False, tol=1e-3)
    ratio = r1.info["g_ratio"]
    assert ratio is not None and ratio > 0
    r2 = flexsat.mussv(m2, blocks, lower=False, tol=1e-3, warm=r1)
    assert r2.info["g_ratio"] == ratio
    check_certificate(m2, r2)
    # a warm start close to the optimum: within the tolerance of a cold solve (or below)
    cold = flexsat.mussv(m2, blocks, lower=False, tol=1e-3)
    assert r2.upper <= cold.upper * (1 + 2e-3)


@pytest.mark.parametrize("seed, nblocks", [(3, 12), (4, 40), (5, 67)])
def test_real_local_search_reaches_young_formula_from_a_poor_start(seed, nblocks):
    """The real-mu local search (largest real eigenvalue of ``M D`` over the box by feasible
    linear-programming steps, ``shrink_real``) from a singularising but poor perturbation
    (the least-squares solution of lambda = 1) reaches the
    exact rank-one real mu (Young 1994; Chen, Fan, Nett 1994); every iterate stays exactly
    singularising, so the result is verified by ``sigma_min(I - M Delta)``."""
    from flexsat.robust._ascent import shrink_real
    from flexsat.robust._lower import _Param, make_singular, residual

    rng = np.random.default_rng(seed)
    blocks = [[-int(k), 0] for k in rng.integers(1, 4, nblocks)]
    n = sizes(blocks)[0]
    a, b = crandn(rng, n), crandn(rng, n)
    m = np.outer(a, b.conj())
    exact = young_rank_one(a, b, blocks)
    par = _Param(parse_blocks(blocks))
    # lambda(M Delta(p)) = sum_b p_b z_b (rank one): the least-squares solution of
    # lambda = 1 is singularising and far from the optimum in the max norm
    z = np.array([par.jacobian(b, a)[i] for i in range(par.size)])
    p0 = np.linalg.lstsq(np.vstack([z.real, z.imag]), np.array([1.0, 0.0]), rcond=None)[0]
    start = make_singular(m, par, p0, maxit=8)
    assert start is not None and residual(m, start[1]) <= 1e-11 * np.abs(m).max()
    assert 1.0 / par.norm(start[0]) < 0.9 * exact  # a poor start
    p = shrink_real(m, par, start[0], maxiter=300)
    assert p is not None
    assert 1.0 / par.norm(p) == pytest.approx(exact, rel=1e-6)
    assert residual(m, par.delta(p)) <= 1e-11 * max(1.0, np.abs(m).max())


def test_stopped_at_atol_says_the_bound_is_a_certificate_not_the_optimum():
    """``info["stopped_at_atol"]``: the solve ended because the bound reached ``atol``.

    Reference: SLICOT AB13MD's bound on complex scalar blocks (the optimum of the same D
    scalings). With ``atol = 0`` the bound is AB13MD's and the flag is False; with a large
    ``atol`` the solve stops above it, flagged, and the bound stays valid (>= AB13MD).
    """
    slycot = pytest.importorskip("slycot")
    rng = np.random.default_rng(7)
    n = 8
    m = crandn(rng, n, n)
    ref, *_ = slycot.ab13md(m, np.ones(n, dtype=int), 2 * np.ones(n, dtype=int))
    blocks = [[1, 0]] * n
    tight = flexsat.mussv(m, blocks, lower=False)
    assert not tight.info["stopped_at_atol"] and not tight.info["budget_exhausted"]
    assert tight.upper == pytest.approx(ref, rel=1e-6)
    loose = flexsat.mussv(m, blocks, lower=False, atol=3.0 * ref)
    assert loose.info["stopped_at_atol"]
    assert ref * (1 - 1e-9) <= loose.upper <= 3.0 * ref * (1 + 1e-6)
    assert loose.upper > 1.05 * ref  # stopped well before the optimum (measured 1.4-3x)
