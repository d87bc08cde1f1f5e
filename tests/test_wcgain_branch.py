"""Branch and bound of ``flexsat.wcgain``'s upper bound (robust._branch).

Checked against the closed-form worst case of a Chebyshev polynomial in a repeated real
parameter (where the D,G scalings of the whole box, warm started, are conservative),
dense sampling of the box, the un-branched bound, and the substituted system for the
recentred LFR.
"""

from __future__ import annotations

import control
import numpy as np
import pytest

import flexsat
import flexsat.robust._wcsweep as sweep_module
from flexsat.robust._branch import recentred_matrices
from flexsat.robust.wcgain import _Perf
from flexsat.uncertain import ureal


def peak_gain(k, c):
    """max_w |1 / (k - w^2 + j c w)| for c^2 < 2 k (classical resonance peak)."""
    return 1.0 / (c * np.sqrt(k - c * c / 4.0))


def test_recentred_lfr_is_the_sub_box():
    # F_u(M', delta') == F_u(M, c + r delta') for the recentred LFR, by frequency response
    rng = np.random.default_rng(4)
    sizes = np.array([1, 2, 1])
    nd, nx = int(sizes.sum()), 5
    a = rng.standard_normal((nx, nx))
    a -= (np.max(np.linalg.eigvals(a).real) + 1.0) * np.eye(nx)
    b = rng.standard_normal((nx, nd + 2))
    c = rng.standard_normal((nd + 1, nx))
    d = 0.2 * rng.standard_normal((nd + 1, nd + 2))
    b[:, :nd] *= 0.1
    d[:, :nd] *= 0.1
    m = control.ss(a, b, c, d)
    perf = _Perf(m, sizes, [nd], [nd, nd + 1])
    centre, radius = np.array([0.5, -0.25, 0.0]), np.array([0.5, 0.25, 1.0])
    sub = perf.recentred(centre, radius)
    omega = np.array([0.0, 0.3, 1.0, 4.0])
    for _ in range(3):
        dp = rng.uniform(-1, 1, 3)
        direct = perf.closed(centre + radius * dp)
        via = sub.closed(dp)
        fd = direct(1j * omega)
        fv = via(1j * omega)
        assert np.max(np.abs(fd - fv)) <= 1e-10 * max(1.0, np.max(np.abs(fd)))
    # the whole box (centre 0, radius 1) is the LFR itself
    mats = recentred_matrices(perf.a, perf.b, perf.c, perf.d, perf.rep, np.zeros(3),
                              np.ones(3))
    for got, want in zip(mats, (perf.a, perf.b, perf.c, perf.d), strict=True):
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-14)


def chebyshev_t5():
    """``T5(d1) (1 + 0.2 d2) / (s^2 + 0.2 s + 1)`` (d1 repeated 5 times) and its exact
    worst-case gain ``1.2 / (0.2 sqrt(0.99))`` (``|T5| <= 1`` on ``[-1, 1]``)."""
    s = control.tf("s")
    d1 = ureal("d1", 0.0, range=(-1.0, 1.0))
    d2 = ureal("d2", 0.0, range=(-1.0, 1.0))
    h = 1 / (s ** 2 + 0.2 * s + 1)
    return (16 * d1 ** 5 - 20 * d1 ** 3 + 5 * d1) * h * (1 + 0.2 * d2), 1.2 * peak_gain(1.0, 0.2)


def test_branch_and_bound_chebyshev_closed_form_and_sampling(monkeypatch):
    # g = T5(d1) (1 + 0.2 d2) / (s^2 + 0.2 s + 1): |T5| <= 1 on [-1, 1] (= 1 at d1 =
    # +-cos(k pi / 5)), so the worst gain is 1.2 ||h||_inf exactly; the whole-box scalings
    # of the repeated d1 (T5 complexified reaches 16 |d|^5 + 20 |d|^3 + 5 |d|) are
    # conservative there when each full-structure solve starts from the previous one's
    # scalings (T3 was used until the D,G solver's sinh G parametrisation, T4 until its
    # retempering at a tenth of the bound: each whole-box bound then came within the 3 %
    # gap of the exact gain, no branching needed). Since the full-structure solves start
    # cold or from a cold-started neighbour (stop 25) the whole box proves the 3 % level
    # for T5 as well. The old warm chain needed the branch and bound on one machine and
    # not on another (rounding): the branch and bound is checked where the whole-box
    # (and split) scalings are made to fail, near the peak at 1 rad/s, the solves
    # themselves untouched
    g, exact = chebyshev_t5()
    cold = flexsat.wcgain(g, branch=8)
    assert cold.certified and not cold.info["branched"]
    assert cold.lower == pytest.approx(exact, rel=1e-6)
    assert exact <= cold.upper <= 1.05 * exact
    full, split = sweep_module.Sweep.full_solve, sweep_module.Sweep.split_solve

    def failing(solve):
        def wrapped(self, w, mw, b):
            r, bw = solve(self, w, mw, b)
            return (r, None) if 0.8 < w < 1.25 else (r, bw)
        return wrapped

    monkeypatch.setattr(sweep_module.Sweep, "full_solve", failing(full))
    monkeypatch.setattr(sweep_module.Sweep, "split_solve", failing(split))
    plain = flexsat.wcgain(g)
    branched = flexsat.wcgain(g, branch=8)
    assert plain.certified and branched.certified
    assert branched.info["branched"]  # the branch and bound did run
    assert branched.lower == pytest.approx(exact, rel=1e-6)
    assert exact <= branched.upper <= 1.05 * exact
    assert branched.upper <= plain.upper * (1 + 1e-9)  # never looser than un-branched
    assert min(abs(abs(branched.worst_case["d1"]) - np.cos(k * np.pi / 5))
               for k in (0, 1, 2)) < 1e-6
    # dense sampling of the box: no sample above the branched upper bound
    worst = 0.0
    for x1 in np.linspace(-1, 1, 17):
        for x2 in (-1.0, 0.0, 1.0):
            gam = flexsat.hinfnorm(g.substitute_normalized({"d1": x1, "d2": x2})).gamma
            assert gam <= branched.upper * (1 + 1e-9)
            worst = max(worst, gam)
    assert worst == pytest.approx(exact, rel=1e-6)


def test_branch_bad_input():
    s = control.tf("s")
    k = ureal("k", 2.0, percent=25)
    g = 1 / (s ** 2 + 0.3 * s + k)
    with pytest.raises(ValueError, match="branch"):
        flexsat.wcgain(g, branch=-1)


def test_split_sensitivity_is_the_derivative():
    # finite differences of v^H Phi(Ms S) v in the range scale s_i of each parameter
    from flexsat.robust._branch import split_sensitivity

    rng = np.random.default_rng(2)
    sizes = np.array([2, 1, 1])
    nd, n = 4, 6
    rep = np.repeat(np.arange(3), sizes)
    ms = rng.standard_normal((n, n)) + 1j * rng.standard_normal((n, n))
    dmat = np.zeros((n, n), dtype=complex)
    gmat = np.zeros((n, n), dtype=complex)
    for lo, hi in ((0, 2), (2, 3), (3, 4)):
        x = rng.standard_normal((hi - lo, hi - lo)) + 1j * rng.standard_normal((hi - lo,) * 2)
        dmat[lo:hi, lo:hi] = x @ x.conj().T + np.eye(hi - lo)
        y = rng.standard_normal((hi - lo, hi - lo))
        gmat[lo:hi, lo:hi] = y + y.T
    dmat[nd:, nd:] = 1.7 * np.eye(n - nd)
    mu = 2.0

    def phi(m):
        gm = gmat @ m
        return m.conj().T @ dmat @ m + 1j * (gm - gm.conj().T) - mu ** 2 * dmat

    h = phi(ms)
    v = np.linalg.eigh(0.5 * (h + h.conj().T))[1][:, -1]
    got = split_sensitivity(ms, nd, rep, 3, dmat, gmat, mu)
    eps = 1e-6
    for i in range(3):
        scale = np.ones(n)
        scale[:nd][rep == i] += eps
        up = np.real(v.conj() @ phi(ms * scale[None, :]) @ v)
        scale[:nd][rep == i] -= 2 * eps
        down = np.real(v.conj() @ phi(ms * scale[None, :]) @ v)
        assert got[i] == pytest.approx((up - down) / (2 * eps), rel=1e-5, abs=1e-8)
