"""Vectorised bracketed root finding (flexsat.lti._roots) against scipy's brentq."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import brentq

from flexsat.lti._roots import bracketed_roots

# functions where plain false position stalls (x^9: one end never moves; a steep tanh
# step), a smooth pair, and one with an exact zero at the end of its bracket
FUNS = [lambda x: x ** 9 - 0.1, lambda x: np.tanh(40 * (x - 0.3)),
        lambda x: np.exp(x) - 2.0, lambda x: np.cos(x) - x, lambda x: x - 0.25]
LO = np.array([0.0, -1.0, 0.0, 0.0, 0.25])
HI = np.array([1.0, 1.0, 3.0, 1.0, 1.0])


def _fun(x, which, v):
    return np.array([FUNS[k](xi) for k, xi in zip(which, v, strict=True)])


def test_roots_match_brent_in_few_batched_calls():
    calls = []

    def evaluate(x):
        calls.append(x.size)
        return x.copy()

    every = np.arange(len(FUNS))
    br = bracketed_roots(_fun, evaluate, LO, HI, _fun(LO, every, LO), _fun(HI, every, HI),
                         LO, HI, np.full(len(FUNS), 1e-13))
    for k in range(4):
        ref = brentq(FUNS[k], LO[k], HI[k], xtol=1e-14)
        assert br.lo[k] <= ref + 1e-14 and ref - 1e-14 <= br.hi[k]      # bracketed
        assert br.hi[k] - br.lo[k] <= 2e-13                              # to tolerance
        # each end keeps the sign of its function (or sits on an exact zero)
        assert np.sign(br.f_lo[k]) in (0.0, np.sign(FUNS[k](LO[k])))
        assert np.sign(br.f_hi[k]) in (0.0, np.sign(FUNS[k](HI[k])))
    assert br.lo[4] == 0.25 and br.f_lo[4] == 0.0   # a zero at an end: returned as given
    np.testing.assert_array_equal(br.v_lo, br.lo)                        # values follow
    # one call per step for all brackets; the bisection guard bounds the steps (5 per
    # halving: ~210 here), false position takes far fewer
    assert len(calls) < 60
    assert max(calls) == 4                                               # all but the zero


def test_no_sign_change_is_returned_unrefined():
    br = bracketed_roots(_fun, lambda x: x, np.array([0.5]), np.array([1.0]),
                         np.array([1.0]), np.array([2.0]), np.zeros(1), np.zeros(1),
                         np.full(1, 1e-12))
    assert (br.lo[0], br.hi[0]) == (0.5, 1.0)


def test_infinite_values_fall_back_to_bisection():
    # f = inf beyond 0.6 (as the spectral abscissa of an ill-posed loop): the crossing
    # from negative to non-negative is still found, at 0.6
    def f(x):
        return np.where(x < 0.6, x - 0.7, np.inf)

    br = bracketed_roots(lambda x, which, v: v, f, np.array([0.0]), np.array([1.0]),
                         f(np.zeros(1)), f(np.ones(1)), f(np.zeros(1)), f(np.ones(1)),
                         np.full(1, 1e-12))
    assert br.hi[0] == pytest.approx(0.6, abs=3e-12)
    assert br.f_lo[0] < 0 and br.f_hi[0] == np.inf
