"""Roots of many bracketed scalar functions at once (vectorised false position).

The crossings of a loop's margins (`flexsat.aocs.margins`: every crossing of ``|L| = 1``
and of ``-180 deg`` refined together, one batched frequency response per step) are
bracketed roots of continuous functions whose evaluations cost more per call than per
point. Brent's method refines one root at a time (about 8 evaluations each, 2 of them
at the bracket's ends); here all the roots of a loop advance together, from the ends'
values already known, in 5 to 12 batched calls.

(Tried on the closed-loop worst-case search of `flexsat.robust._worstcase`, the
stability crossing along a ray: 848 instead of 1011 eigenvalue solves on the demo's
challenging loop, the 40-point scan being most of them, and a margin upper bound that
moved by 5e-9 through the SLSQP path; not kept there.)
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np

__all__ = ["Brackets", "bracketed_roots"]


class Brackets(NamedTuple):
    """Final brackets of :func:`bracketed_roots` (arrays, one entry per bracket)."""

    lo: np.ndarray
    hi: np.ndarray
    f_lo: np.ndarray
    f_hi: np.ndarray
    v_lo: np.ndarray
    v_hi: np.ndarray


def bracketed_roots(fun: Callable, evaluate: Callable, lo: np.ndarray, hi: np.ndarray,
                    f_lo: np.ndarray, f_hi: np.ndarray, v_lo: np.ndarray, v_hi: np.ndarray,
                    xtol: np.ndarray) -> Brackets:
    """Roots of many bracketed scalar functions at once (vectorised Anderson-Bjorck).

    Each bracket ``[lo_k, hi_k]`` holds a sign change of its function; every iteration
    evaluates all the unfinished brackets' next points in one call of ``evaluate(x)``
    (the functions are ``fun(x, which, evaluate(x))``, ``which`` the bracket numbers),
    so a loop given by a batched frequency response
    pays its per-call cost once per iteration, not once per point. The step is the
    regula falsi point with the Anderson-Bjorck modification (when the same end is kept
    twice, its value is scaled by ``1 - f(x) / f(moved end)``, or 1/2 if that is not
    positive; Anderson and Bjorck, BIT 13, 1973, order about 1.7), kept at least
    ``xtol / 2`` inside the bracket, with a bisection whenever the last four steps did
    not halve the bracket: convergence is guaranteed (a halving at least every five
    steps). On the axis loops of spacecraft A this takes 5 to 12 steps per loop (a
    check against two steps, Brent's rule, bisected too often: up to 26). A bracket
    is done when it is narrower than ``2 xtol`` or a point makes its function zero.

    A bracket without a sign change is returned as given (the caller decides). The
    number of steps is bounded by five per halving of the widest bracket.

    Parameters
    ----------
    fun : callable
        ``fun(x, which, v)``: the functions of the brackets ``which`` at ``x``, from the
        values ``v = evaluate(x)``.
    evaluate : callable
        ``evaluate(x)``: one batched evaluation at the points ``x`` (1-D).
    lo, hi : ndarray
        The brackets (``lo < hi``).
    f_lo, f_hi : ndarray
        The functions at their ends.
    v_lo, v_hi : ndarray
        The values at their ends (returned with the final ends).
    xtol : ndarray
        Per bracket, the absolute tolerance.

    Returns
    -------
    Brackets
        The final brackets ``lo, hi`` (each end keeps the sign of its function), the
        functions ``f_lo, f_hi`` and the values ``v_lo, v_hi`` there; at an exact zero
        both ends are that point.

    Raises
    ------
    ArithmeticError
        If the step bound is reached (not expected: a guard).
    """
    lo, hi = np.array(lo, dtype=float), np.array(hi, dtype=float)
    f_lo, f_hi = np.array(f_lo, dtype=float), np.array(f_hi, dtype=float)
    vtype = np.result_type(np.asarray(v_lo), np.asarray(v_hi))
    v_lo, v_hi = np.array(v_lo, dtype=vtype), np.array(v_hi, dtype=vtype)
    xtol = np.asarray(xtol, dtype=float)
    g_lo, g_hi = f_lo.copy(), f_hi.copy()         # weighted end values of the false position
    n = lo.size
    kept = np.zeros(n, dtype=int)                 # -1: lo kept last step, +1: hi
    history = np.full((n, 4), np.inf)             # bracket widths of the last 4 steps
    history[:, -1] = hi - lo
    bisect = np.zeros(n, dtype=bool)
    done = (np.sign(f_lo) * np.sign(f_hi) >= 0) | (hi - lo <= 2 * xtol)
    with np.errstate(divide="ignore", invalid="ignore"):
        halvings = np.log2(np.max((hi - lo) / np.maximum(xtol, 1e-300), initial=1.0))
    maxiter = 5 * int(np.ceil(min(halvings, 2000.0))) + 10
    for _ in range(maxiter):
        idx = np.nonzero(~done)[0]
        if idx.size == 0:
            break
        a, b, ga, gb, tol = lo[idx], hi[idx], g_lo[idx], g_hi[idx], 0.5 * xtol[idx]
        with np.errstate(divide="ignore", invalid="ignore"):
            x = b - gb * (b - a) / (gb - ga)
        mid = 0.5 * (a + b)
        x = np.where(bisect[idx] | ~np.isfinite(x), mid, x)
        x = np.clip(x, a + tol, b - tol)
        v = evaluate(x)
        fx = fun(x, idx, v)
        zero = fx == 0
        left = np.sign(fx) == np.sign(f_lo[idx])    # the root is right of x
        # move the end on the root's far side to x; reweight the other if kept twice
        i_l, i_r = idx[left & ~zero], idx[~left & ~zero]
        # Anderson-Bjorck weight of the kept end: 1 - f(x) / f(moved end), else 1/2
        with np.errstate(divide="ignore", invalid="ignore"):
            m_l = 1.0 - fx[left & ~zero] / f_lo[i_l]
            m_r = 1.0 - fx[~left & ~zero] / f_hi[i_r]
        m_l = np.where(m_l > 0, m_l, 0.5)
        m_r = np.where(m_r > 0, m_r, 0.5)
        lo[i_l], f_lo[i_l], g_lo[i_l], v_lo[i_l] = (x[left & ~zero], fx[left & ~zero],
                                                    fx[left & ~zero], v[left & ~zero])
        hi[i_r], f_hi[i_r], g_hi[i_r], v_hi[i_r] = (x[~left & ~zero], fx[~left & ~zero],
                                                    fx[~left & ~zero], v[~left & ~zero])
        s_l = kept[i_l] == 1
        g_hi[i_l[s_l]] *= m_l[s_l]
        s_r = kept[i_r] == -1
        g_lo[i_r[s_r]] *= m_r[s_r]
        kept[i_l], kept[i_r] = 1, -1
        i_z = idx[zero]
        lo[i_z], hi[i_z], f_lo[i_z], f_hi[i_z] = x[zero], x[zero], 0.0, 0.0
        v_lo[i_z], v_hi[i_z] = v[zero], v[zero]
        width = hi[idx] - lo[idx]
        bisect[idx] = width > 0.5 * history[idx, 0]
        history[idx, :-1] = history[idx, 1:]
        history[idx, -1] = width
        done[idx] = zero | (width <= 2 * xtol[idx])
    else:  # pragma: no cover - the bisections bound the steps
        raise ArithmeticError(f"bracketed_roots: not converged in {maxiter} steps")
    return Brackets(lo, hi, f_lo, f_hi, v_lo, v_hi)

