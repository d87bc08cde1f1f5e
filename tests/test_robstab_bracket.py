"""Tight mode on large problems (``robust._bracket``): the bracket's level certified directly.

The bracket mode runs only above 40 Delta channels; here the threshold is lowered so that
the cubic family of ``test_robstab`` (three real parameters, closed-form real mu) goes
through it, and the results are checked against the exact real mu.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import minimize_scalar

import flexsat
from flexsat.robust import _analysis, _bracket, _worstcase
from test_robstab import check_worst_case, cubic3_lfr, cubic3_real_mu

PAR = (6.0, 11.0, 6.0, 1.0, 2.0, 1.5)  # nominal (s + 1)(s + 2)(s + 3)


def exact_peak():
    """Peak frequency and value of the exact real mu of the cubic family."""
    peak = minimize_scalar(lambda x: -cubic3_real_mu(x, *PAR), bounds=(2.0, 2.6),
                           method="bounded", options={"xatol": 1e-10})
    return float(peak.x), -float(peak.fun)


def exact_mu_on(lo, hi, n=400):
    """Largest exact real mu on a dense grid of ``[lo, hi]`` (``hi`` finite or inf)."""
    lo = max(lo, 1e-3)
    hi = min(hi, 1e4)
    w = np.geomspace(lo, hi, n) if hi > lo else np.array([lo])
    return max(cubic3_real_mu(x, *PAR) for x in w)


def analysis():
    m, blocks = cubic3_lfr(*PAR)
    sizes = np.array([r for _, r in blocks])
    return _analysis.Analysis(m, [n for n, _ in blocks], sizes, None, None, 1e-3, 1.01, 0,
                              2, 50, 20, 800, None)


def test_tight_mode_on_a_large_problem_certifies_the_brackets_level(monkeypatch):
    monkeypatch.setattr(_analysis, "_TIGHT_ND", 0)
    called = []
    real = _bracket.bracket

    def spy(an, grid, gap):
        called.append(gap)
        return real(an, grid, gap)

    monkeypatch.setattr(_analysis, "bracket", spy)
    _, mu_peak = exact_peak()
    true_margin = 1.0 / mu_peak
    res = flexsat.robstab(cubic3_lfr(*PAR), margin_goal=None)
    assert called == [_analysis._BRACKET_GAP]
    assert res.certified
    assert res.margin.lower <= true_margin <= res.margin.upper * (1 + 1e-8)
    assert res.margin.upper / res.margin.lower <= 1.0 + _analysis._BRACKET_GAP + 1e-9
    # the worst case is the exact one (Routh-Hurwitz boundary of the family)
    assert res.margin.upper == pytest.approx(true_margin, rel=1e-6)
    check_worst_case(res, ["a0", "a1", "a2"])
    assert res.info["bracket_solves"] > 0
    # every certified interval is below the certified level in the exact real mu
    for lo, hi in res.certified_intervals:
        assert exact_mu_on(lo, hi) <= res.certified_level * (1 + 1e-9)


def test_a_level_below_the_exact_mu_rises_to_a_valid_one():
    """Asked for half the exact peak, the certification raises the level where no bound
    reaches it; every interval it returns holds at the returned level (exact real mu on
    a dense grid of each), and together they cover ``[0, inf]``."""
    an = analysis()
    an.dc_point()
    grid = np.geomspace(0.1, 30.0, 25)
    an.rough_pass(grid)
    w_peak, mu_peak = exact_peak()
    intervals, gaps, level, _ = _bracket._certify_at(an, 0.5 * mu_peak, [float(w) for w in
                                                                          grid], 40)
    assert not gaps
    assert mu_peak <= level <= 1.05 * mu_peak
    for lo, hi in intervals.values():
        if hi > lo:
            assert exact_mu_on(lo, hi) <= level * (1 + 1e-9)


def test_points_inside_a_certified_interval_are_not_solved():
    """A dense candidate list above the peak's level: after the first points the others lie
    inside certified intervals and get no solve at all."""
    an = analysis()
    an.dc_point()
    grid = np.geomspace(0.1, 30.0, 60)
    an.rough_pass(grid)
    _, mu_peak = exact_peak()
    order = np.argsort([-an.rough[float(w)].upper for w in grid])
    intervals, gaps, level, _ = _bracket._certify_at(an, 1.5 * mu_peak,
                                                     [float(w) for w in grid[order]], 40)
    assert not gaps
    assert level == pytest.approx(1.5 * mu_peak)
    assert an.counts["bracket_skipped"] > 30
    assert len(intervals) + an.counts["bracket_skipped"] == len(grid)
    for lo, hi in intervals.values():
        if hi > lo:
            assert exact_mu_on(lo, hi) <= level * (1 + 1e-9)


def test_no_verified_crossing_falls_back_to_the_usual_refinement(monkeypatch):
    """Without a verified worst case there is no bracket to certify: the usual phases run
    (their own worst-case search finds the exact one) and the margin is bracketed."""
    monkeypatch.setattr(_analysis, "_TIGHT_ND", 0)
    monkeypatch.setattr(_bracket, "_verified_rho", lambda an, found: None)
    _, mu_peak = exact_peak()
    res = flexsat.robstab(cubic3_lfr(*PAR), margin_goal=None)
    assert "bracket_solves" not in res.info
    assert res.certified
    assert res.margin.lower <= 1.0 / mu_peak <= res.margin.upper * (1 + 1e-8)
    assert res.margin.upper == pytest.approx(1.0 / mu_peak, rel=1e-6)


def test_a_warm_start_that_stalls_above_the_level_is_retried_cold(monkeypatch):
    """The warm-started solve is short; when its bound stays above the level (made so
    here) a cold solve follows, and the better bound is kept: below the level, above the
    exact real mu (a valid bound)."""
    an = analysis()
    w_peak, _ = exact_peak()
    w = float(w_peak)
    mu_w = cubic3_real_mu(w, *PAR)
    level = 1.2 * mu_w
    near = flexsat.mussv(an.loop.freqresp(np.array([1.05 * w]))[0], an.blocks, lower=False)
    an.solved[1.05 * w] = near
    calls = []
    real = _bracket.mussv

    def stalled_warm(m, blocks, **kw):
        r = real(m, blocks, **kw)
        calls.append((kw["warm"] is not None, kw["maxiter"]))
        if kw["warm"] is not None:
            r.upper = 2.0 * level  # a warm start stuck far above (still a valid bound)
        return r

    monkeypatch.setattr(_bracket, "mussv", stalled_warm)
    best = _bracket._solve_below(an, w, level)
    assert calls[0] == (True, min(an.maxiter, _bracket._WARM_ITERS))
    assert calls[1] == (False, an.maxiter)
    assert mu_w * (1 - 1e-9) <= best.upper <= level
    assert an.evals[w] is best and an.solved[w] is best


def test_a_first_worst_case_that_is_not_the_smallest_gives_way_to_a_smaller_one(
        monkeypatch):
    """The bracket starts from the first verified crossing; made here a crossing 1.2 to 2
    times the exact margin (an axis ray of the cubic family), its level is below the
    exact mu near the peak, where no bound can reach it. A local search there finds a
    smaller verified worst case and the level follows it: the bracket stays within the
    gap around the exact margin, instead of widening to ``level_factor`` (5 % here)
    above the bound."""
    monkeypatch.setattr(_analysis, "_TIGHT_ND", 0)
    _, mu_peak = exact_peak()
    true_margin = 1.0 / mu_peak

    def larger(self, ws, ups, top, margin_lower, certified):
        for i in range(3):
            for sign in (1.0, -1.0):
                d = sign * np.eye(3)[i]
                rho = _worstcase._ray_crossing(self.loop, d, 50.0)
                if rho is not None and 1.2 * true_margin < rho < 2.0 * true_margin:
                    return rho, d
        raise AssertionError("no axis ray crosses between 1.2 and 2 times the margin")

    monkeypatch.setattr(_analysis.Analysis, "find_worst", larger)
    res = flexsat.robstab(cubic3_lfr(*PAR), margin_goal=None, level_factor=1.05)
    assert res.info["bracket_worst_searches"] >= 1
    assert "smaller worst case" in res.message
    assert res.certified
    assert res.margin.lower <= true_margin <= res.margin.upper * (1 + 1e-8)
    assert res.margin.upper / res.margin.lower <= 1.0 + _analysis._BRACKET_GAP + 1e-9
    check_worst_case(res, ["a0", "a1", "a2"])
    for lo, hi in res.certified_intervals:
        assert exact_mu_on(lo, hi) <= res.certified_level * (1 + 1e-9)
