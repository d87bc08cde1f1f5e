"""Tests of ``flexsat.wcgain`` against closed-form worst cases, sampling and robstab."""

from __future__ import annotations

import control
import numpy as np
import pytest

import flexsat
from flexsat.uncertain import ureal


def peak_gain(k, c):
    """max_w |1 / (k - w^2 + j c w)| for c^2 < 2 k (classical resonance peak)."""
    return 1.0 / (c * np.sqrt(k - c * c / 4.0))


def oscillator_lfr(k, c0, r, scale=1.0):
    """x'' + c x' + k x = u, y = x, c = c0 (1 + r delta); Delta channel first.

    ``scale`` multiplies the Delta input column: the box becomes ``|delta| <= scale``.
    """
    a = np.array([[0.0, 1.0], [-k, -c0]])
    b = np.array([[0.0, 0.0], [-scale, 1.0]])
    c = np.array([[0.0, c0 * r], [1.0, 0.0]])
    return control.ss(a, b, c, np.zeros((2, 2))), [("c", 1)]


def test_uncertain_damping_closed_form():
    s = control.tf("s")
    z = ureal("z", 0.1, percent=50)
    g = 1 / (s ** 2 + 2 * z * 2.0 * s + 4.0)
    res = flexsat.wcgain(g)
    exact = peak_gain(4.0, 2 * 0.05 * 2.0)
    assert res.lower == pytest.approx(exact, rel=1e-6)
    assert exact <= res.upper <= 1.05 * exact
    assert res.certified
    assert res.worst_case == pytest.approx({"z": -1.0})
    assert res.worst_case_physical["z"] == pytest.approx(0.05)
    assert res.critical_frequency == pytest.approx(np.sqrt(4.0 - 2 * 0.1 ** 2), rel=1e-4)
    # verified: recomputed on the substituted system
    assert res.info["verified_gain"] == pytest.approx(res.lower, rel=1e-6)
    assert res.nominal == pytest.approx(peak_gain(4.0, 0.4), rel=1e-6)
    # curves: the upper curve bounds the worst-case system's response everywhere
    assert np.all(res.curves.lower <= res.curves.upper * (1 + 1e-6))


def test_uncertain_feedback_gain_closed_form():
    # T = k / (s + 1 + k), k in [1, 3]: the worst gain is k / (1 + k) at k = 3, w = 0
    s = control.tf("s")
    k = ureal("k", 2.0, range=(1.0, 3.0))
    t = flexsat.feedback(k / (s + 1), 1)
    res = flexsat.wcgain(t)
    assert res.lower == pytest.approx(0.75, rel=1e-6)
    assert 0.75 <= res.upper <= 0.75 * 1.05
    assert res.worst_case_physical["k"] == pytest.approx(3.0)
    assert res.critical_frequency == pytest.approx(0.0, abs=1e-6)


def two_mode_system():
    """Two uncertain modes sharing a damping parameter (``c`` repeated), with a lag."""
    s = control.tf("s")
    k1 = ureal("k1", 1.0, percent=20)
    k2 = ureal("k2", 4.0, percent=30)
    c = ureal("c", 0.2, percent=40)
    g1 = 1 / (s ** 2 + c * s + k1)
    g2 = 0.5 / (s ** 2 + 0.1 * c * s + k2)
    return flexsat.series(g1 + g2, 1 / (0.05 * s + 1))


def test_no_sample_above_upper_bound():
    g = two_mode_system()
    res = flexsat.wcgain(g, seed=3)
    assert res.certified and np.isfinite(res.upper)
    assert res.upper <= 1.05 * res.lower
    rng = np.random.default_rng(7)
    names = [n for n, _ in g.blocks]
    worst_sample = 0.0
    for _ in range(60):
        d = dict(zip(names, rng.uniform(-1, 1, len(names)), strict=True))
        gam = flexsat.hinfnorm(g.substitute_normalized(d)).gamma
        worst_sample = max(worst_sample, gam)
        assert gam <= res.upper * (1 + 1e-9)
    for corner in np.array(np.meshgrid(*[[-1, 1]] * len(names))).reshape(len(names), -1).T:
        gam = flexsat.hinfnorm(g.substitute_normalized(dict(zip(names, corner,
                                                                strict=True)))).gamma
        assert gam <= res.upper * (1 + 1e-9)
        worst_sample = max(worst_sample, gam)
    assert worst_sample <= res.lower * (1 + 1e-6)  # the search found the worst of these


def test_gain_infinite_at_robstab_margin():
    # c = 0.2 (1 + 2 delta): the damping vanishes at delta = -1/2 (robstab's margin)
    m, blocks = oscillator_lfr(1.0, 0.2, 2.0)
    stab = flexsat.robstab((m[:1, :1], blocks))
    margin = stab.margin.upper
    assert margin == pytest.approx(0.5, rel=1e-6)
    gains = []
    for frac in (0.9, 0.99, 0.999):
        res = flexsat.wcgain(oscillator_lfr(1.0, 0.2, 2.0, scale=frac * margin))
        c_min = 0.2 * (1 - 2.0 * frac * margin)
        assert res.lower == pytest.approx(peak_gain(1.0, c_min), rel=1e-5)
        assert res.certified and res.lower <= res.upper <= 1.05 * res.lower
        gains.append(res.lower)
    assert gains[0] < gains[1] < gains[2]
    assert gains[2] > 500 * flexsat.hinfnorm(m[1:, 1:]).gamma
    beyond = flexsat.wcgain(oscillator_lfr(1.0, 0.2, 2.0, scale=1.01 * margin))
    assert beyond.lower == np.inf and beyond.upper == np.inf
    assert beyond.worst_case["c"] < -1 / (2.0 * 1.01 * margin)
    assert beyond.info["verified_abscissa"] >= 0  # the worst case is indeed unstable


def test_channel_selection_and_mimo():
    s = control.tf("s")
    k = ureal("k", 2.0, percent=25)
    g1 = 1 / (s ** 2 + 0.3 * s + k)
    g = flexsat.uncertain.vstack([g1, 2 * g1 * (1 / (s + 1))])
    full = flexsat.wcgain(g)
    first = flexsat.wcgain(g, outputs=[0])
    exact_first = peak_gain(1.5, 0.3)
    assert first.lower == pytest.approx(exact_first, rel=1e-6)
    assert full.lower >= first.lower
    assert full.upper <= 1.05 * full.lower


def test_bad_input():
    m, blocks = oscillator_lfr(1.0, 0.2, 0.5)
    with pytest.raises(ValueError, match="outputs"):
        flexsat.wcgain((m, blocks), outputs=["nope"])
    with pytest.raises(ValueError, match="omega"):
        flexsat.wcgain((m, blocks), omega=[-1.0])
    with pytest.raises(ValueError, match="no performance"):
        flexsat.wcgain((m[:1, :1], blocks))
    with pytest.raises(TypeError, match="system"):
        flexsat.wcgain(3.0)
    with pytest.raises(ValueError, match="gap"):
        flexsat.wcgain((m, blocks), gap=0.0)


def test_uncertified_search_objective_is_a_lower_bound():
    # the local searches maximise sigma_max at the local maxima found without the
    # Hamiltonian test (certify=False): never above the norm (SLICOT AB13DD through
    # control.linfnorm), equal to it where the global peak is among them; the
    # certified gain equals AB13DD's norm
    from flexsat.robust.robstab import _unpack
    from flexsat.robust.wcgain import _Perf

    g = two_mode_system()
    m, _, sizes, _ = _unpack(g)
    nd = int(sizes.sum())
    perf = _Perf(m, sizes, list(range(nd, m.noutputs)), list(range(nd, m.ninputs)))
    rng = np.random.default_rng(11)
    equal = 0
    for _ in range(20):
        d = rng.uniform(-1, 1, len(sizes))
        ref = float(control.linfnorm(perf.closed(d), tol=1e-10)[0])
        cert, _, _ = perf.gain(d, 1e-9)
        quick, w, grad = perf.gain(d, 1e-9, certify=False, hint=[1.0])
        assert cert == pytest.approx(ref, rel=1e-8)
        assert quick <= ref * (1 + 1e-9)
        assert grad is not None and np.all(np.isfinite(grad))
        equal += quick >= ref * (1 - 1e-8)
    assert equal >= 18  # lightly damped modes: the peak sits near a pole
    # a loop with non-finite entries is an error, not an "unstable" (infinite) gain
    perf.a = perf.a.copy()
    perf.a[0, 0] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        perf.gain(np.zeros(len(sizes)), 1e-9, certify=False)
