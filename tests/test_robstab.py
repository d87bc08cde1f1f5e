"""Tests of ``flexsat.robstab`` against analytic stability boundaries."""

from __future__ import annotations

import control
import numpy as np
import pytest

import flexsat


def damping_lfr(k0, c0, r):
    """x'' + c x' + k0 x = 0 with c = c0 (1 + r delta): unstable iff delta < -1/r."""
    a = np.array([[0.0, 1.0], [-k0, -c0]])
    b1 = np.array([[0.0], [-1.0]])
    c1 = np.array([[0.0, c0 * r]])
    return control.ss(a, b1, c1, 0.0), [("c", 1)]


def stiffness_lfr(k0, c0, r):
    """x'' + c0 x' + k x = 0 with k = k0 (1 + r delta): a real pole crosses 0 at -1/r."""
    a = np.array([[0.0, 1.0], [-k0, -c0]])
    b1 = np.array([[0.0], [-1.0]])
    c1 = np.array([[k0 * r, 0.0]])
    return control.ss(a, b1, c1, 0.0), [("k", 1)]


def cubic_lfr(a0, a10, a20, r1, r2):
    """s^3 + a2 s^2 + a1 s + a0 with a1 = a10 + r1 d1, a2 = a20 + r2 d2 (companion form)."""
    a = np.array([[0, 1, 0], [0, 0, 1], [-a0, -a10, -a20]], dtype=float)
    b1 = np.array([[0, 0], [0, 0], [-1.0, -1.0]])
    c1 = np.array([[0, r1, 0], [0, 0, r2]], dtype=float)
    return control.ss(a, b1, c1, np.zeros((2, 2))), [("a1", 1), ("a2", 1)]


def routh_stable(a0, a1, a2):
    """Routh-Hurwitz for s^3 + a2 s^2 + a1 s + a0."""
    return a2 > 0 and a0 > 0 and a1 > 0 and a2 * a1 > a0


def check_worst_case(res, names):
    wc = res.worst_case
    assert wc is not None
    assert set(wc["normalized"]) == set(names)
    assert max(abs(v) for v in wc["normalized"].values()) == pytest.approx(res.margin.upper,
                                                                           rel=1e-12)
    pole = wc["pole"]
    assert abs(pole.real) <= 1e-7 * max(1.0, abs(pole))
    assert abs(abs(pole.imag) - res.critical_frequency) <= 1e-9 * max(1.0, abs(pole))
    assert wc["residual"] < 1e-6


def test_uncertain_damping_exact_margin():
    k0, c0, r = 4.0, 0.4, 1.6
    res = flexsat.robstab(damping_lfr(k0, c0, r))
    assert res.nominal_stable
    assert res.margin.upper == pytest.approx(1 / r, rel=1e-9)
    assert 0.98 / r <= res.margin.lower <= res.margin.upper
    assert res.critical_frequency == pytest.approx(np.sqrt(k0), rel=1e-7)
    assert res.worst_case["normalized"]["c"] == pytest.approx(-1 / r, rel=1e-9)
    assert res.certified
    assert res.certified_intervals[0][0] == 0.0 and res.certified_intervals[-1][1] == np.inf
    check_worst_case(res, ["c"])
    # mu curve: the peak of the upper bound is 1/margin at the critical frequency
    assert np.nanmax(res.mu.upper) == pytest.approx(r, rel=1e-3)


def test_uncertain_stiffness_crosses_at_zero_frequency():
    k0, c0, r = 2.0, 0.5, 2.5
    res = flexsat.robstab(stiffness_lfr(k0, c0, r))
    assert res.margin.upper == pytest.approx(1 / r, rel=1e-9)
    assert 0.98 / r <= res.margin.lower <= res.margin.upper
    assert res.critical_frequency == pytest.approx(0.0, abs=1e-6)
    check_worst_case(res, ["k"])


def test_lightly_damped_narrow_peak_is_certified():
    """zeta = 1e-3 at 10 rad/s: the mu peak has a half-width of ~0.01 rad/s."""
    k0, c0, r = 100.0, 0.02, 0.5
    res = flexsat.robstab(damping_lfr(k0, c0, r))
    assert res.certified
    assert res.margin.upper == pytest.approx(2.0, rel=1e-9)
    assert res.margin.lower >= 0.98 * 2.0
    assert res.margin.lower > 1  # robustly stable on the box, proven
    assert res.critical_frequency == pytest.approx(10.0, rel=1e-6)


def test_cubic_margin_matches_routh_hurwitz():
    a0, a10, a20, r1, r2 = 1.0, 3.0, 2.0, 1.0, 0.8
    res = flexsat.robstab(cubic_lfr(a0, a10, a20, r1, r2))
    # Routh-Hurwitz boundary a2 a1 = a0, reached first at d1 = d2 = -k
    roots = np.roots([r1 * r2, -(a20 * r1 + a10 * r2), a10 * a20 - a0])
    kex = min(x.real for x in roots if abs(x.imag) < 1e-12 and x.real > 0)
    assert res.margin.upper == pytest.approx(kex, rel=1e-8)
    assert 0.97 * kex <= res.margin.lower <= res.margin.upper
    assert res.critical_frequency == pytest.approx(np.sqrt(a10 - r1 * kex), rel=1e-7)
    check_worst_case(res, ["a1", "a2"])
    # independent sweep: every point of the box scaled to the certified margin is stable
    g = np.linspace(-1, 1, 41) * res.margin.lower * (1 - 1e-9)
    for d1 in g:
        for d2 in g:
            assert routh_stable(a0, a10 + r1 * d1, a20 + r2 * d2)


class _Duck:
    """Minimal object with the UncertainSystem interface used by robstab."""

    def __init__(self, a0, a10, a20, r1, r2):
        self.args = (a0, a10, a20, r1, r2)

    def lft_form(self):
        return cubic_lfr(*self.args)

    def substitute_normalized(self, values):
        a0, a10, a20, r1, r2 = self.args
        a1 = a10 + r1 * values["a1"]
        a2 = a20 + r2 * values["a2"]
        a = np.array([[0, 1, 0], [0, 0, 1], [-a0, -a1, -a2]], dtype=float)
        return control.ss(a, np.zeros((3, 1)), np.zeros((1, 3)), 0.0)


def test_duck_typed_uncertain_system_and_substituted_poles():
    res = flexsat.robstab(_Duck(1.0, 3.0, 2.0, 1.0, 0.8))
    wc = res.worst_case
    poles = np.asarray(wc["poles_substituted"])
    k = int(np.argmax(poles.real))
    assert abs(poles[k].real) < 1e-7
    assert abs(poles[k].imag) == pytest.approx(res.critical_frequency, rel=1e-7)


def test_nominally_unstable_has_zero_margin():
    a = np.array([[0.0, 1.0], [1.0, -0.1]])
    m = control.ss(a, [[0.0], [1.0]], [[1.0, 0.0]], 0.0)
    res = flexsat.robstab((m, [("p", 1)]))
    assert not res.nominal_stable
    assert res.margin == (0.0, 0.0)
    assert "unstable" in res.message


def test_bad_inputs_raise():
    m, blocks = damping_lfr(4.0, 0.4, 1.0)
    with pytest.raises(TypeError, match="system"):
        flexsat.robstab(m)
    with pytest.raises(ValueError, match="system"):
        flexsat.robstab((m, [("c", 3)]))
    with pytest.raises(ValueError, match="system"):
        flexsat.robstab((m, [("c", 0)]))
    with pytest.raises(ValueError, match="omega"):
        flexsat.robstab((m, blocks), omega=[-1.0, 2.0])
    with pytest.raises(TypeError, match="system"):
        flexsat.robstab((np.eye(2), blocks))
    with pytest.raises(ValueError, match="margin_goal"):
        flexsat.robstab((m, blocks), margin_goal=0.0)


def test_repeated_real_block_two_mode_damping():
    """Damping c0 (1 + r delta) of two coupled modes: one repeated block delta I_2."""
    kmat = np.array([[2.0, -1.0], [-1.0, 2.0]])
    c0, r = 0.1, 1.25
    a = np.block([[np.zeros((2, 2)), np.eye(2)], [-kmat, -c0 * np.eye(2)]])
    b1 = np.vstack([np.zeros((2, 2)), -np.eye(2)])
    c1 = np.hstack([np.zeros((2, 2)), c0 * r * np.eye(2)])
    m = control.ss(a, b1, c1, np.zeros((2, 2)))
    res = flexsat.robstab((m, [("c", 2)]))
    assert res.margin.upper == pytest.approx(1 / r, rel=1e-9)
    assert 0.98 / r <= res.margin.lower <= res.margin.upper
    assert min(abs(res.critical_frequency - 1.0), abs(res.critical_frequency - np.sqrt(3))) \
        < 1e-6
    assert res.certified
    check_worst_case(res, ["c"])


def test_interval_certificate_ends_where_popov_function_is_singular():
    """The Hamiltonian interval ends are frequencies where Phi(w) = [M; I]^H Pi [M; I] is
    singular, checked by direct frequency-response evaluation."""
    from flexsat.robust._certificate import _certify_interval
    from flexsat.robust._loop import _Loop

    m, _ = cubic_lfr(1.0, 3.0, 2.0, 1.0, 0.8)
    loop = _Loop(m, np.array([1, 1]))
    w0 = 0.7
    mw = loop.freqresp(np.array([w0]))[0]
    res = flexsat.mussv(mw, [[-1, 0], [-1, 0]])
    level = res.upper * 1.05
    lo, hi = _certify_interval(loop, res.D, res.G, level, w0)
    assert lo < w0 < hi

    def phi_max(w):
        mm = loop.freqresp(np.array([w]))[0]
        top = np.hstack([mm.conj().T, np.eye(2)])
        pi = np.block([[res.D, -1j * res.G], [1j * res.G, -level ** 2 * res.D]])
        ph = top @ pi @ top.conj().T
        return np.linalg.eigvalsh(0.5 * (ph + ph.conj().T)).max()

    inside = np.linspace(lo, hi if np.isfinite(hi) else 10 * w0, 50)[1:-1]
    assert all(phi_max(w) < 0 for w in inside)
    for end in (lo, hi):
        if 0 < end < np.inf:
            assert abs(phi_max(end)) < 1e-6 * np.linalg.norm(res.D, 2) * level ** 2
            # just outside the end the certificate fails
            out = end * (1 + 1e-3) if end == hi else end * (1 - 1e-3)
            assert phi_max(out) > 0


def test_uncertain_system_from_flexsat_uncertain():
    """x'' + c x' + 4 x = u with c = 0.4 +- 0.64: unstable for c <= 0, delta = -0.625."""
    uncertain = pytest.importorskip("flexsat.uncertain")
    if not hasattr(uncertain, "ureal"):
        pytest.skip("flexsat.uncertain.ureal not available")
    c = flexsat.ureal("c", 0.4, plusminus=0.64)
    s = control.tf("s")
    g = 1 / (s**2 + c * s + 4)
    res = flexsat.robstab(g)
    assert res.margin.upper == pytest.approx(0.625, rel=1e-9)
    assert res.critical_frequency == pytest.approx(2.0, rel=1e-7)
    assert res.worst_case["physical"]["c"] == pytest.approx(0.0, abs=1e-9)
    poles = np.asarray(res.worst_case["poles_substituted"])
    assert np.max(np.abs(poles.real)) < 1e-7
    assert np.max(np.abs(poles.imag)) == pytest.approx(2.0, rel=1e-7)


def mass_stiffness_lfr(m0, c0, k0, rm, rk):
    """m x'' + c0 x' + k x = 0, m = m0 (1 + rm dm), k = k0 (1 + rk dk).

    The mass enters through the acceleration, which vanishes at w = 0: its block rows of
    ``M11(0)`` are zero. The mass block is repeated twice (a duplicated output, rank one
    at every frequency). The stiffness makes a real pole cross s = 0 at ``dk = -1/rk``;
    the mass cannot destabilise before ``dm = -1/rm`` (ill-posed), so with ``rm < rk`` the
    margin is exactly ``1/rk`` at w = 0.
    """
    a = np.array([[0.0, 1.0], [-k0 / m0, -c0 / m0]])
    # inputs w = [w_k, w_m1, w_m2]; x'' = (-c0 x' - k0 x - k0 rk w_k)/m0 - rm w_m1
    b1 = np.array([[0.0, 0.0, 0.0], [-k0 * rk / m0, -rm, 0.0]])
    # outputs z = [x, x'', 0.5 x'']
    acc = np.array([-k0 / m0, -c0 / m0])
    c1 = np.vstack([[1.0, 0.0], acc, 0.5 * acc])
    d11 = np.array([[0.0, 0.0, 0.0], [-k0 * rk / m0, -rm, 0.0],
                    [-0.5 * k0 * rk / m0, -0.5 * rm, 0.0]])
    return control.ss(a, b1, c1, d11), [("k", 1), ("m", 2)]


def test_dc_crossing_with_inertial_block_that_vanishes_at_zero_frequency():
    """The w = 0 point is solved on the rank-reduced problem (``robust._rank``)."""
    m0, c0, k0, rm, rk = 2.0, 0.6, 3.0, 0.3, 2.5
    system = mass_stiffness_lfr(m0, c0, k0, rm, rk)
    # the LFR itself, against the physical model with the same deltas
    for dk, dm in [(0.3, -0.2), (-0.1, 0.8)]:
        cl = control.ss(*_closed(system[0], np.array([dk, dm, dm])))
        m, k = m0 * (1 + rm * dm), k0 * (1 + rk * dk)
        ref = np.roots([m, c0, k])
        assert np.allclose(np.sort_complex(cl.poles()), np.sort_complex(ref), rtol=1e-10)
    res = flexsat.robstab(system)
    assert res.margin.upper == pytest.approx(1 / rk, rel=1e-9)
    assert 0.98 / rk <= res.margin.lower <= res.margin.upper
    assert res.critical_frequency == pytest.approx(0.0, abs=1e-6)
    assert res.mu.omega[0] == 0.0 and res.mu.upper[0] == pytest.approx(rk, rel=2e-3)
    assert res.worst_case["normalized"]["k"] == pytest.approx(-1 / rk, rel=1e-9)


def _closed(m, delta):
    """Close the LFR ``m`` with ``diag(delta)`` (upper LFT, all channels uncertain)."""
    a, b, c, d = (np.asarray(x, dtype=float) for x in (m.A, m.B, m.C, m.D))
    dd = np.diag(delta)
    x = np.linalg.solve(np.eye(len(delta)) - d @ dd, c)
    return a + b @ dd @ x, np.zeros((a.shape[0], 0)), np.zeros((0, a.shape[0])), \
        np.zeros((0, 0))


def test_loop_frequency_response_modal_route_matches_direct_solve():
    """M11(jw) from the modal form equals C (jw I - A)^-1 B + D by LU (1e-10), and is
    exactly real at w = 0 (the DC point relies on it)."""
    from flexsat.robust._loop import _Loop

    rng = np.random.default_rng(3)
    nx, nd = 12, 7
    a = rng.standard_normal((nx, nx))
    a -= (np.max(np.linalg.eigvals(a).real) + 0.5) * np.eye(nx)
    b = rng.standard_normal((nx, nd))
    c = rng.standard_normal((nd, nx))
    d = rng.standard_normal((nd, nd))
    loop = _Loop(control.ss(a, b, c, d), np.array([3, 2, 1, 1]))
    w = np.array([0.0, 0.3, 2.0, 17.0])
    got = loop.freqresp(w)
    ref = np.array([c @ np.linalg.solve(1j * x * np.eye(nx) - a, b) + d for x in w])
    assert np.max(np.abs(got - ref)) <= 1e-10 * np.max(np.abs(ref))
    assert np.all(got[0].imag == 0)


def test_phi_block_products_match_dense():
    """Phi(M) with D M and G M formed block by block equals the dense formula."""
    from flexsat.robust._certificate import _phi
    from flexsat.robust._loop import _Loop

    rng = np.random.default_rng(4)
    sizes = np.array([3, 1, 2, 2])
    n = int(sizes.sum())
    loop = _Loop(control.ss(-np.eye(2), rng.standard_normal((2, n)),
                            rng.standard_normal((n, 2)), np.zeros((n, n))), sizes)
    dmat = np.zeros((n, n), dtype=complex)
    gmat = np.zeros((n, n), dtype=complex)
    start = 0
    for k in sizes:
        x = rng.standard_normal((k, k)) + 1j * rng.standard_normal((k, k))
        dmat[start:start + k, start:start + k] = x @ x.conj().T + np.eye(k)
        y = rng.standard_normal((k, k)) + 1j * rng.standard_normal((k, k))
        gmat[start:start + k, start:start + k] = y + y.conj().T
        start += k
    ms = rng.standard_normal((3, n, n)) + 1j * rng.standard_normal((3, n, n))
    dense = _phi(ms, dmat, gmat, 0.8)
    blockwise = _phi(ms, dmat, gmat, 0.8, loop.block_groups())
    assert np.max(np.abs(dense - blockwise)) < 1e-12 * np.max(np.abs(dense))
    # a non-block-diagonal D falls back to the dense product
    dmat[0, n - 1] = dmat[n - 1, 0] = 0.1
    assert np.allclose(_phi(ms, dmat, gmat, 0.8), _phi(ms, dmat, gmat, 0.8, loop.block_groups()))


def test_worst_case_through_infinity_is_reported_as_ill_posed():
    """M11 = -1 / (s + 1) + d: the closed loop is x' = (-1 - delta / (1 - d delta)) x,
    stable for delta in (-1 / (1 - d), 1 / d) and ill-posed at delta = 1 / d, where the
    pole passes from -inf to +inf. The margin is exactly 1 / d = 1.25 (for d = 0.8): mu
    peaks at w = inf (mu(D11) = d; M11(jw) is complex elsewhere, real mu 0.2 at w = 0)."""
    d = 0.8
    m = control.ss([[-1.0]], [[1.0]], [[-1.0]], [[d]])
    res = flexsat.robstab((m, [("p", 1)]))
    assert res.margin.lower == pytest.approx(1 / d, rel=2e-2)
    assert res.margin.upper == pytest.approx(1 / d, rel=1e-9)
    assert res.worst_case is not None and res.worst_case["ill_posed"]
    assert res.critical_frequency == np.inf
    assert abs(res.worst_case["normalized"]["p"]) == pytest.approx(1 / d, rel=1e-9)


def cubic3_lfr(a00, a10, a20, r0, r1, r2):
    """s^3 + a2 s^2 + a1 s + a0, each coefficient ``a_i = a_i0 + r_i delta_i``."""
    a = np.array([[0, 1, 0], [0, 0, 1], [-a00, -a10, -a20]], dtype=float)
    b1 = np.array([[0, 0, 0], [0, 0, 0], [-1.0, -1.0, -1.0]])
    c1 = np.diag([r0, r1, r2]).astype(float) @ np.eye(3)
    return control.ss(a, b1, c1, np.zeros((3, 3))), [("a0", 1), ("a1", 1), ("a2", 1)]


def cubic3_real_mu(w, a00, a10, a20, r0, r1, r2):
    """Exact real mu of the loop above at ``j w`` (``w > 0``).

    ``j w`` is a root iff ``a1 = w^2`` and ``a0 = a2 w^2`` (real and imaginary parts of
    the characteristic polynomial): ``delta_1`` is fixed and ``(delta_0, delta_2)`` lies on
    the line ``r0 d0 - w^2 r2 d2 = w^2 a20 - a00``, whose point of least inf-norm has norm
    ``|c| / (|r0| + w^2 |r2|)`` (the dual of the inf-norm is the 1-norm).
    """
    d1 = (w ** 2 - a10) / r1
    c = w ** 2 * a20 - a00
    return 1.0 / max(abs(d1), abs(c) / (abs(r0) + w ** 2 * abs(r2)))


def test_mu_lower_curve_is_the_exact_real_mu():
    par = (6.0, 11.0, 6.0, 1.0, 2.0, 1.5)  # nominal (s + 1)(s + 2)(s + 3)
    res = flexsat.robstab(cubic3_lfr(*par))
    w, lo, up = res.mu.omega, res.mu.lower, res.mu.upper
    pos = w > 0
    exact = np.array([cubic3_real_mu(x, *par) for x in w[pos]])
    # a lower bound never exceeds the exact value; here it reaches it at every point
    assert np.all(lo[pos] <= exact * (1 + 1e-9))
    assert np.all(lo[pos] >= exact * (1 - 1e-6))
    fin = np.isfinite(up)
    assert np.all(lo[fin] <= up[fin] * (1 + 1e-9))
    # the margin is bracketed by the two curves: exact margin 1 / max_w mu
    from scipy.optimize import minimize_scalar

    peak = minimize_scalar(lambda x: -cubic3_real_mu(x, *par), bounds=(2.0, 2.6),
                           method="bounded", options={"xatol": 1e-10})
    true_margin = -1.0 / peak.fun
    assert res.margin.lower <= true_margin <= res.margin.upper * (1 + 1e-8)
    assert res.margin.upper <= 1.0 / lo.max() * (1 + 1e-9)
    assert res.margin.upper == pytest.approx(true_margin, rel=1e-4)


def test_mu_lower_curve_zero_where_no_real_perturbation_exists():
    """One real parameter: ``det(1 - m(jw) delta) = 0`` needs ``m(jw)`` real."""
    k0, c0, r = 4.0, 0.4, 1.6
    res = flexsat.robstab(damping_lfr(k0, c0, r))
    w, lo = res.mu.omega, res.mu.lower
    m = c0 * r * 1j * w / (-(w ** 2) + 1j * w * c0 + k0)  # -C1 (jw - A)^-1 B1, scalar
    off = (w > 0) & (np.abs(w - np.sqrt(k0)) > 1e-3)
    assert np.all(lo[off] == 0.0)
    at = np.argmin(np.abs(w - np.sqrt(k0)))
    assert lo[at] == pytest.approx(abs(m[at]), rel=1e-6)


def test_no_uncertain_block_says_so_with_the_nominal_verdict():
    m, _ = damping_lfr(4.0, 0.4, 1.6)
    with pytest.raises(ValueError, match="no uncertain block.*nominal loop is stable"):
        flexsat.robstab((m, []))
    with pytest.raises(TypeError, match="no uncertain block.*unstable"):
        flexsat.robstab(control.ss([[1.0]], [[1.0]], [[1.0]], [[0.0]]))


def test_unstable_nominal_loop_result_says_so():
    m = control.ss([[0.5]], [[1.0]], [[1.0]], [[0.0]])
    res = flexsat.robstab((m, [("a", 1)]))
    assert not res.nominal_stable and not res.success
    assert res.margin == (0.0, 0.0) and "unstable" in res.message


def test_results_have_success_message_and_a_short_repr():
    res = flexsat.robstab(damping_lfr(4.0, 0.4, 1.6))
    assert res.success and res.certified
    assert "margin in" in res.message
    text = repr(res)
    assert len(text) < 600 and "margin=[" in text and "success=True" in text
    mu = flexsat.mussv(np.array([[0.5, 2.0], [0.0, 0.25]]), [[-1, 0], [-1, 0]])
    assert mu.success and "mu in" in mu.message and len(repr(mu)) < 300
    # one quasi-Newton iteration cannot converge on a 12 x 12 mixed problem: said so
    rng = np.random.default_rng(3)
    mm = rng.standard_normal((12, 12)) + 1j * rng.standard_normal((12, 12))
    short = flexsat.mussv(mm, [[-4, 0], [-4, 0], [4, 0]], maxiter=1, lower=False)
    assert not short.success and "ran out" in short.message
    # still a valid certificate: the FTD matrix at the bound is negative semidefinite
    lmi = short.lmi(mm)
    assert np.linalg.eigvalsh(0.5 * (lmi + lmi.conj().T)).max() <= 1e-9 * np.abs(lmi).max()


def test_a_spike_from_an_unconverged_solve_is_re_solved():
    """No level may rest on a bound whose iterations ran out (issue 14, two-wing loop)."""
    from flexsat.robust._analysis import Analysis

    m, blocks = cubic3_lfr(6.0, 11.0, 6.0, 1.0, 2.0, 1.5)
    sizes = np.array([r for _, r in blocks])
    an = Analysis(m, [n for n, _ in blocks], sizes, None, None, 1e-3, 1.01, 0, 2, 50, 20,
                  800, None)
    ws = np.linspace(1.0, 4.0, 13)
    an.evaluate(ws)
    w = float(ws[6])
    tight = an.evals[w].upper
    # one quasi-Newton iteration: a valid but loose bound at w (raised to three times
    # the tight one, still a valid bound, far above both neighbours as the spike was)
    mw = an.loop.freqresp(np.array([w]))[0]
    bad = flexsat.mussv(mw, an.blocks, maxiter=1, lower=False, tol=1e-12)
    bad.upper = 3.0 * tight
    bad.info["budget_exhausted"] = True
    an.evals[w] = bad
    assert an.resolve_spikes() == 1
    assert an.evals[w].upper == pytest.approx(tight, rel=1e-3)
    assert not an.evals[w].info["budget_exhausted"]


def test_refine_disproved_false_keeps_a_valid_bracket():
    # M11 = 2 / (s + 1) with one real parameter: 1 - 2 delta / (s + 1) = 0 puts the pole
    # at s = 2 delta - 1, which crosses at delta = 1/2 (w = 0): margin exactly 0.5, below
    # the goal 1. Without refinement the bracket stays valid and the worst case exact.
    import control

    m = control.ss(-1.0, [[1.0, 0.0]], [[2.0], [0.0]], [[0.0, 0.0], [0.0, 0.0]])
    m = control.ss(m.A, m.B[:, :1], m.C[:1], m.D[:1, :1])
    for refine in (True, False):
        res = flexsat.robstab((m, [("a", 1)]), refine_disproved=refine)
        lo, hi = res.margin
        assert lo <= 0.5 + 1e-9 and hi == pytest.approx(0.5, rel=1e-6)
        assert abs(res.worst_case["normalized"]["a"]) == pytest.approx(0.5, rel=1e-6)
        assert ("disproved" in res.message) is (not refine)


def test_tight_mode_solves_further_the_bounds_that_its_bracket_needs(monkeypatch):
    """``margin_goal=None``: no certified margin may depend on where an iteration budget
    ran out. With 2 iterations per bound the certificate alone leaves a 4.9 % bracket;
    the bounds above the level of a 2 % bracket are solved further (``tighten``) and the
    bracket closes to within 2 %, still around the exact margin (real mu of the cubic
    family, closed form)."""
    from scipy.optimize import minimize_scalar

    from flexsat.robust import _analysis

    par = (6.0, 11.0, 6.0, 1.0, 2.0, 1.5)
    peak = minimize_scalar(lambda x: -cubic3_real_mu(x, *par), bounds=(2.0, 2.6),
                           method="bounded", options={"xatol": 1e-10})
    true_margin = -1.0 / peak.fun
    res = flexsat.robstab(cubic3_lfr(*par), margin_goal=None, maxiter=2)
    assert res.certified
    assert res.margin.lower <= true_margin <= res.margin.upper * (1 + 1e-8)
    assert res.margin.upper / res.margin.lower <= 1.02
    assert res.info["tightened"] > 0
    monkeypatch.setattr(_analysis.Analysis, "tighten", lambda self: None)
    loose = flexsat.robstab(cubic3_lfr(*par), margin_goal=None, maxiter=2)
    assert loose.margin.upper / loose.margin.lower > 1.03


def test_lower_curve_continuation_crosses_a_point_without_solution():
    """One real parameter: ``det(1 - m delta) = 0`` needs ``m`` real, and then
    ``mu = |m|`` exactly. A point with complex ``m`` has no solution; the continuation
    from the only seed (at the first point) carries over it to the points beyond."""
    from flexsat.robust._structure import parse_blocks
    from flexsat.robust._sweep import lower_curve

    ms = np.array([2.0, 2.1, 1j, 2.2, 2.3], dtype=complex).reshape(5, 1, 1)
    res = lower_curve(ms, parse_blocks([[-1, 0]]), seeds={0: np.array([0.5])}, power=[],
                      max_shrink=0)
    assert [r.lower for r in res] == pytest.approx([2.0, 2.1, 0.0, 2.2, 2.3], rel=1e-12)
    assert res[2].delta is None


def test_a_false_goal_is_disproved_by_the_lower_bound_before_any_cold_re_solve(monkeypatch):
    """A goal 2 % above the exact margin (cubic family, closed-form real mu) cannot be
    proven: the verified lower bound over the grid disproves it where the certificate
    stops, and the cold re-solves of the blocking bounds (``push_below``) never run. The
    cheap ray search that usually disproves it first is switched off, as on the
    152-channel spacecraft loops where it finds nothing."""
    from scipy.optimize import minimize_scalar

    from flexsat.robust import _analysis

    par = (6.0, 11.0, 6.0, 1.0, 2.0, 1.5)
    peak = minimize_scalar(lambda x: -cubic3_real_mu(x, *par), bounds=(2.0, 2.6),
                           method="bounded", options={"xatol": 1e-10})
    true_margin = -1.0 / peak.fun

    def no_push(self, thr, count=40):
        raise AssertionError("push_below ran although the goal is false")

    monkeypatch.setattr(_analysis.Analysis, "early_disproof", lambda self: False)
    monkeypatch.setattr(_analysis.Analysis, "push_below", no_push)
    res = flexsat.robstab(cubic3_lfr(*par), margin_goal=1.02 * true_margin,
                          refine_disproved=False)
    assert "where its proof was blocked" in res.message
    assert res.margin.lower <= true_margin <= res.margin.upper * (1 + 1e-8)
    assert res.margin.upper == pytest.approx(true_margin, rel=1e-4)
    check_worst_case(res, ["a0", "a1", "a2"])


def test_early_disproof_compares_the_perturbation_with_the_goal_in_box_units():
    # 1 - 2 delta / (s + 1) = 0 at delta = 1/2 (w = 0): margin exactly 0.5. A goal
    # below it (0.25) is proven, not "disproved" (the early search once reached
    # 1 / margin_goal = 4 times the box and took the perturbation of size 0.5 for a
    # disproof); goals above it (0.6, 2) are disproved by that verified perturbation.
    import control

    m = control.ss(-1.0, [[1.0]], [[2.0]], [[0.0]])
    for goal, disproved in ((0.25, False), (0.6, True), (2.0, True)):
        res = flexsat.robstab((m, [("a", 1)]), margin_goal=goal, refine_disproved=False)
        lo, hi = res.margin
        assert lo <= 0.5 + 1e-9 and hi == pytest.approx(0.5, rel=1e-6), goal
        assert ("disproved" in res.message) is disproved, (goal, res.message)
        if not disproved:
            assert lo >= goal


def test_early_disproof_polishes_a_crossing_just_outside_the_goals_box(monkeypatch):
    """The early search's rays reach 10 % beyond the goal's box; a crossing found there is
    polished by the real-mu local search at its frequency, and disproves the goal when
    it ends inside. Here the rays are replaced by one crossing at 1.05 times the exact
    margin (cubic family, closed-form real mu) along the worst direction, beyond a goal
    of 1.02 times the margin: only the polish can disprove it."""
    from scipy.optimize import minimize_scalar

    from flexsat.robust import _analysis

    par = (6.0, 11.0, 6.0, 1.0, 2.0, 1.5)
    peak = minimize_scalar(lambda x: -cubic3_real_mu(x, *par), bounds=(2.0, 2.6),
                           method="bounded", options={"xatol": 1e-10})
    true_margin = -1.0 / peak.fun
    exact = flexsat.robstab(cubic3_lfr(*par), margin_goal=None)
    d = np.array([exact.worst_case["normalized"][n] for n in ("a0", "a1", "a2")])
    d = d / np.max(np.abs(d))
    calls = []

    def one_crossing(loop, starts, rho_max, rho_min=0.0, mapper=None):
        calls.append(rho_max)
        return [(1.05 * true_margin, d)] if 1.05 * true_margin <= rho_max else []

    monkeypatch.setattr(_analysis, "_crossings", one_crossing)
    goal = 1.02 * true_margin
    res = flexsat.robstab(cubic3_lfr(*par), margin_goal=goal, refine_disproved=False)
    assert calls and calls[0] == pytest.approx(1.1 * goal)
    assert "disproved by the first search" in res.message
    assert res.margin.upper == pytest.approx(true_margin, rel=1e-4)
    assert res.margin.lower <= true_margin
    check_worst_case(res, ["a0", "a1", "a2"])


def test_parallel_pieces_give_the_serial_result_bit_for_bit(monkeypatch):
    """``workers=2``: the rays of the worst-case search and the local searches of the mu
    lower bound run as Dask tasks (embedded cluster); the analysis is the serial one,
    bound for bound and frequency for frequency, worst case included."""
    pytest.importorskip("distributed")
    from flexsat.tuning import _parallel

    calls = []
    real = _parallel.map_ordered

    def spy(fun, tasks, **kw):
        calls.append(len(tasks))
        return real(fun, tasks, **kw)

    monkeypatch.setattr(_parallel, "map_ordered", spy)
    system = cubic_lfr(6.0, 11.0, 6.0, 2.0, 1.5)
    serial = flexsat.robstab(system)
    assert not calls
    par = flexsat.robstab(system, workers=2)
    assert len(calls) >= 2 and all(n >= 2 for n in calls)  # pieces mapped on the cluster
    assert tuple(par.margin) == tuple(serial.margin)
    assert par.critical_frequency == serial.critical_frequency
    assert par.worst_case["normalized"] == serial.worst_case["normalized"]
    for key in ("omega", "lower", "upper"):
        assert np.array_equal(getattr(par.mu, key), getattr(serial.mu, key))
    with pytest.raises(ValueError, match="workers"):
        flexsat.robstab(system, workers=0)
    with pytest.raises(TypeError, match="client"):
        flexsat.robstab(system, client="tcp://127.0.0.1:1")


def test_mu_curve_says_which_upper_bounds_converged():
    """``mu.upper_converged``: True where ``upper`` is the converged D, G bound.

    Reference: a cold 3000-iteration ``mussv`` solve at tolerance 1e-9 at every 8th grid
    point of the cubic loop. Where the curve says converged, its bound equals the cold one
    to 1e-3 (measured 1.0000-1.0001); elsewhere it is a valid bound stopped at the level
    the decision needed (measured up to 1.5 times the cold one), so it is never below.
    """
    from flexsat.robust._loop import _Loop

    m, blocks = cubic3_lfr(6.0, 11.0, 6.0, 1.0, 2.0, 1.5)
    res = flexsat.robstab((m, blocks))
    w, up, conv = res.mu.omega, res.mu.upper, res.mu.upper_converged
    assert conv.dtype == bool and conv.shape == w.shape
    assert conv.any() and not conv.all()
    loop = _Loop(m, np.array([r for _, r in blocks]))
    ratios = {True: [], False: []}
    for k in range(1, len(w), 8):
        mw = loop.freqresp(np.array([w[k]]))[0]
        cold = flexsat.mussv(mw, [[-int(r), 0] for _, r in blocks], lower=False,
                             maxiter=3000, tol=1e-9).upper
        ratios[bool(conv[k])].append(up[k] / cold)
    assert ratios[True] and ratios[False]
    assert max(abs(r - 1.0) for r in ratios[True]) <= 1e-3
    assert min(ratios[False]) >= 1.0 - 1e-6
