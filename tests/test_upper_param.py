"""The D,G solver's parametrisation (``Gt = c sinh(X)``, ``Dh = expm(S)``): gradient and
stored scalings, checked against finite differences and against the bound they certify."""

from __future__ import annotations

import numpy as np
import pytest

from flexsat.robust import _upper
from flexsat.robust._structure import parse_blocks


def crandn(rng, *shape):
    return rng.standard_normal(shape) + 1j * rng.standard_normal(shape)


@pytest.mark.parametrize("gscale", [1.0, 0.05])
def test_smoothed_gradient_matches_central_differences(gscale):
    """Repeated real blocks of sizes 1-3 (matrix G and D blocks), a complex repeated block
    and a full block, away from G = 0 (the sinh and its divided differences matter)."""
    rng = np.random.default_rng(3)
    blocks = [[-2, 0], [-3, 0], [-1, 0], [-2, 0], [2, 0], [1, 1]]
    m = crandn(rng, 11, 11)
    st = parse_blocks(blocks, m.shape)
    lay = _upper._layout(st)
    prob = _upper._Problem(m / np.abs(m).max(), st, lay)
    prob.gscale = gscale
    x = prob.osborne() + 0.7 * rng.standard_normal(lay.nparam)
    t = 0.05
    f, g = prob.fun(x, t)
    h = 1e-6
    eye = np.eye(lay.nparam)
    fd = np.array([(prob.fun(x + h * e, t)[0] - prob.fun(x - h * e, t)[0]) / (2 * h)
                   for e in eye])
    assert np.max(np.abs(fd - g)) <= 1e-6 * max(1.0, np.max(np.abs(g)))


def test_g_parameters_far_out_are_rejected_not_overflowed():
    """A step beyond the parametrisation's range (_XMAX) is an infinite value, no warning."""
    rng = np.random.default_rng(1)
    blocks = [[-2, 0], [-1, 0]]
    m = crandn(rng, 3, 3)
    st = parse_blocks(blocks, m.shape)
    lay = _upper._layout(st)
    prob = _upper._Problem(m, st, lay)
    x = prob.osborne()
    x[lay.slices[("g", 0)]] = 2.0 * _upper._XMAX
    f, g = prob.fun(x, 0.1)
    assert f == np.inf and not np.any(g)
    assert prob.lam_max(x) == np.inf


@pytest.mark.parametrize("seed", [0, 1])
def test_stored_scalings_reproduce_the_bound(seed):
    """The stored x (linear Gt of M itself) warm-starts to the same certified bound, and
    the returned bound is lambda_max of (1) at the returned dense scalings."""
    rng = np.random.default_rng(seed)
    blocks = [[-3, 0], [-2, 0], [-1, 0], [2, 0], [-2, 0]]
    st = parse_blocks(blocks)
    m = 40.0 * crandn(rng, st.n_q, st.n_p)
    res = _upper.upper_bound(m, st, tol=1e-6, maxiter=300)
    again = _upper.upper_bound(m, st, x0=res.x, maxiter=0)
    assert again.upper == pytest.approx(res.upper, rel=1e-9)
    mt = res.dhat_l @ m @ np.linalg.inv(res.dhat_r)
    j = 1j * (res.gtilde @ mt)
    lam = np.linalg.eigvalsh(mt.conj().T @ mt + j + j.conj().T).max()
    assert np.sqrt(lam) == pytest.approx(res.upper, rel=1e-9)
    # the FTD certificate (Fan, Tits, Doyle 1991) holds at the returned bound
    assert np.all(np.linalg.eigvalsh(res.dr) > 0)
    lmi = _upper.ftd_lmi(m, res.dl, res.dr, res.g, res.upper)
    assert np.linalg.eigvalsh(lmi).max() <= 1e-9 * res.upper ** 2 * np.linalg.norm(res.dr, 2)


@pytest.mark.parametrize("dtype", [np.complex128, np.complex64, np.float64, np.float32])
def test_leading_pairs_match_numpy_eigh(dtype):
    """hetrd + stemr + unmqr (``_leading_pairs``) from the lower triangle only: the r
    largest eigenvalues of numpy's eigvalsh and eigenvectors with small residuals."""
    rng = np.random.default_rng(5)
    st = parse_blocks([[-2, 0], [-1, 0]])
    prob = _upper._Problem(np.eye(3), st, _upper._layout(st))
    cplx = np.issubdtype(dtype, np.complexfloating)
    tol = 1e-5 if dtype in (np.complex64, np.float32) else 1e-12
    for n in (2, 7, 40):
        a = crandn(rng, n, n) if cplx else rng.standard_normal((n, n))
        h = (a @ a.conj().T).astype(dtype)
        for r in sorted({1, min(3, n - 1)}):  # r < n, as in _Problem._fun
            lam, v = _upper._leading_pairs(prob._tridiag(np.asfortranarray(np.tril(h))), r)
            ref = np.linalg.eigvalsh(h.astype(complex))[-r:]
            assert v.dtype == dtype and v.shape == (n, r)
            np.testing.assert_allclose(lam, ref, rtol=0, atol=tol * ref[-1])
            res = np.linalg.norm(h @ v - v * lam) / np.linalg.norm(h)
            assert res < tol and np.linalg.norm(v.conj().T @ v - np.eye(r)) < 10 * tol


def test_leading_pairs_window_back_transforms_only_the_window():
    """With ``span``, the eigenvectors of the eigenvalues above ``lam_max - span`` (numpy's
    eigh), and None when all ``r`` computed eigenvalues lie inside the window."""
    rng = np.random.default_rng(8)
    st = parse_blocks([[-2, 0], [-1, 0]])
    prob = _upper._Problem(np.eye(3), st, _upper._layout(st))
    n = 60
    a = crandn(rng, n, n)
    h = a @ a.conj().T
    ref, vref = np.linalg.eigh(h)
    span = 0.5 * (ref[-1] - ref[-8])  # fewer than 8 eigenvalues inside
    lam, v = _upper._leading_pairs(prob._tridiag(np.asfortranarray(np.tril(h))), 12, span)
    inside = ref > ref[-1] - span
    assert v.shape == (n, int(np.count_nonzero(inside)))
    np.testing.assert_allclose(lam, ref[-12:], rtol=0, atol=1e-12 * ref[-1])
    # the same invariant subspace as numpy's eigenvectors (distinct eigenvalues)
    proj = vref[:, inside].conj().T @ v
    np.testing.assert_allclose(np.abs(proj), np.eye(v.shape[1]), atol=1e-9)
    wide, none = _upper._leading_pairs(prob._tridiag(np.asfortranarray(np.tril(h))), 4,
                                       ref[-1] - ref[0])
    assert none is None and wide.shape == (4,)


_REAL60 = [[-k, 0] for k in (3, 1, 2, 4, 1, 3, 2, 5, 1, 2, 3, 4, 2, 1, 3, 2, 4, 3, 2, 3, 4,
                             2, 3)]
_MIXED60 = [[-3, 0], [2, 0], [-1, 0], [3, 3], [-2, 0], [4, 0], [1, 0], [-4, 0], [2, 0],
            [-2, 0], [1, 2], [-3, 0], [3, 0], [-1, 0], [-2, 0], [2, 1], [-3, 0], [4, 0],
            [-2, 0], [1, 0], [-3, 0], [2, 0], [-1, 0], [3, 0]]


@pytest.mark.parametrize("blocks", [_REAL60, _MIXED60], ids=["real", "mixed"])
def test_h_matrix_and_gradient_at_60_channels_match_dense_forms(blocks):
    """At about 60 channels (partial eigen-window via stemr; all blocks real, or with
    complex and full blocks): the eigenvalues of the solver's H (lower triangle) equal
    numpy's of ``Mt^H Mt + j (Gt Mt - Mt^H Gt^H)`` formed from the dense scalings, and the
    gradient matches central differences."""
    rng = np.random.default_rng(4)
    st = parse_blocks(blocks)
    n = st.n_p
    m = crandn(rng, st.n_q, st.n_p)
    st = parse_blocks(blocks, m.shape)
    lay = _upper._layout(st)
    prob = _upper._Problem(m / np.abs(m).max(), st, lay)
    x = prob.osborne() + 0.3 * rng.standard_normal(lay.nparam)
    prob.gscale = 0.7
    s, dh, gt, mt, dinv, h = prob._forms(x)
    dhl, dhr, gtl = _upper._dense_scalings(prob, x)
    mtd = dhl @ prob.m @ np.linalg.inv(dhr)
    j = 1j * (gtl @ mtd)
    want = np.linalg.eigvalsh(mtd.conj().T @ mtd + j + j.conj().T)
    got = np.linalg.eigvalsh(np.tril(h) + np.tril(h, -1).conj().T)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-10 * want[-1])
    lam = want[-1]
    t = 0.02 * lam  # a window of a few eigenvalues: stemr, not the full eigh
    f, g = prob.fun(x, t)
    assert 3 < prob.nvec < n / 3
    hstep = 1e-6
    idx = rng.choice(lay.nparam, 25, replace=False)
    fd = np.array([(prob.fun(x + hstep * e, t)[0] - prob.fun(x - hstep * e, t)[0])
                   / (2 * hstep) for e in np.eye(lay.nparam)[idx]])
    assert np.max(np.abs(fd - g[idx])) <= 1e-6 * max(1.0, np.max(np.abs(g)))
