"""Tight mode of :func:`flexsat.robstab` on large problems: certify a bracket's level.

A verified destabilising perturbation of size ``u`` (a closed-loop crossing) bounds the
margin from above; a certificate ``mu <= L`` on ``[0, inf]`` bounds it from below by
``1 / L``. With ``L = (1 + gap) / u`` the margin is bracketed within ``gap``, and that
certificate is all the tight mode needs: the closed-loop worst case is searched first,
from the rough bounds, and every frequency then gets only the effort that proves
``mu <= L`` there (with a small slack that widens its interval), in decreasing order of
its rough bound, skipping the points that lie inside an interval certified already.

The alternative (refine every bound to its tightest, certify the level they give, then
re-solve the bounds above the bracket's level) spends most of its time on solves that
cannot reach a level they are not asked for (spacecraft A's nominal loop, 152 channels:
of 490 s, 75 s in 57 warm-started solves running to ``maxiter`` above 80 % of the peak,
69 s in a scalar search on a peak that is an artefact of such solves, 171 s in 25 cold
re-solves at four times the iterations).

A bound that stays above the level after a warm, a cold and a longer continued solve
says that mu may exceed ``(1 + gap) / u`` there: the first worst case was not the
smallest. A real-mu local search at that frequency (:func:`_smaller_worst`) then looks
for a smaller destabilising perturbation ``u' < u``, verified on the closed loop, and the
level becomes ``(1 + gap) / u'``, the bracket kept at ``gap`` (spacecraft A's challenging
loop: 1.5803 at 256 rad/s below the first one, 1.6106 at 167.9 rad/s). Only when none is
found does the level rise to the bound (the bracket widens). A certificate at a lower
level stays valid at a higher one, since ``D > 0``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ._certificate import _certify_interval, _gap_point, _spot_check, _uncovered
from ._sweep import _scaled
from ._worstcase import _ill_posed_worst, _polish_worst, _shrink_at
from .ssv import MussvResult, mussv

if TYPE_CHECKING:  # pragma: no cover
    from ._analysis import Analysis

__all__ = ["bracket"]

# each solve stops once its bound is below this fraction of the level (the slack widens
# the certified interval around the point, as the goal's slack does: _GOAL_SLACK) ...
_TARGET = 0.9
# ... and a bound this fraction below the level is kept without a further try
_ACCEPT_SLACK = 0.005
# a cold or longer retry (the warm start stalled) stops at this fraction of the level
# (spacecraft A at 403 rad/s: 0.520 after 1685 cold iterations, 11 s)
_RETRY_TARGET = 0.95
# iterations of the warm-started try before a cold start is tried (a warm start from a
# distant frequency can stall in a badly scaled region: spacecraft A at 266 rad/s, 0.574
# after 800 warm iterations, 0.515 after 293 cold ones)
_WARM_ITERS = 200
# the longest solve, in multiples of maxiter, before the level is allowed to rise
_LONG_ITERS = 4


def _verified_rho(an: Analysis, found) -> float | None:
    """Size of a crossing ``(rho, d)`` verified on the closed loop, else None.

    Verified means: with ``rho d`` the closed loop has its rightmost pole on the
    imaginary axis (relative ``1e-7``), or the loop is ill-posed (``det(I - D11 Delta) =
    0``, checked by :func:`flexsat.robust._worstcase._ill_posed_worst`).
    """
    rho, d = found
    acl = an.loop.state_matrix(rho * d)
    if acl is None:
        return rho if _ill_posed_worst(an.loop, rho * d) is not None else None
    pl = np.linalg.eigvals(acl)
    k = int(np.argmax(pl.real))
    return rho if abs(pl[k].real) <= 1e-7 * max(1.0, abs(pl[k])) else None


def _crossing_frequency(an: Analysis, found) -> float | None:
    """Frequency of the rightmost closed-loop pole of a crossing (None: ill-posed)."""
    rho, d = found
    acl = an.loop.state_matrix(rho * d)
    if acl is None:
        return None
    pl = np.linalg.eigvals(acl)
    return float(abs(pl[int(np.argmax(pl.real))].imag))


def _count(an: Analysis, key: str) -> None:
    an.counts[key] = an.counts.get(key, 0) + 1


def _solve_below(an: Analysis, w: float, level: float) -> MussvResult:
    """Return an upper bound at ``w``, below ``level`` if the solver reaches it.

    The rough bound if it is already below the target ``_TARGET * level``; else a
    short solve warm-started from the nearest solved point, then (unless that one is
    below ``level / (1 + _ACCEPT_SLACK)``) a cold one, then the best continued with
    ``_LONG_ITERS`` times the iterations while still above the level. The first stops
    as soon as it is below the target, the retries below ``_RETRY_TARGET * level``.
    """
    target = _TARGET * level
    accept = level / (1.0 + _ACCEPT_SLACK)
    best = an.rough.get(w)
    if best is not None and best.upper <= target:
        an.evals[w] = best
        return best
    rough = best
    mw = an.loop.freqresp(np.array([w]))[0]

    def solve(warm, maxiter, atol):
        _count(an, "bracket_solves")
        r = mussv(mw, an.blocks, tol=an.tol, lower=False, atol=atol, threads=None,
                  warm=warm, maxiter=maxiter)
        return r if best is None or r.upper < best.upper else best

    if an.solved:  # never from the rough pass: its scalings are badly scaled
        keys = np.array(list(an.solved))
        near = an.solved[float(keys[np.argmin(np.abs(np.log1p(keys) - np.log1p(w)))])]
        best = solve(near, min(an.maxiter, _WARM_ITERS), target)
    # the retries only need a certificate: they stop closer to the level
    if best is None or best.upper > accept:
        best = solve(None, an.maxiter, _RETRY_TARGET * level if an.solved else target)
    if best.upper > level and best is not rough:  # continued for longer
        best = solve(best, _LONG_ITERS * an.maxiter, _RETRY_TARGET * level)
    an.evals[w] = best
    if best is not rough:
        an.solved[w] = best
    an.refined = max(an.refined, best.upper)
    return best


def _smaller_worst(an: Analysis, w: float, r: MussvResult, found):
    """Return a verified crossing smaller than ``found = (rho, d)``, from ``w``; or None.

    At ``w`` the upper bound stays above ``(1 + gap) / rho``: a perturbation smaller than
    ``rho`` may put a pole at ``j w``. The real-mu lower bound of :func:`flexsat.mussv`
    (power iteration, restarts, the local search of ``robust._ascent``) on ``D M(jw)
    D^-1`` (``D`` the upper bound's scalings: the same mu and the same singularising
    ``Delta``), with ``rho d`` as a start, looks for one; its ray is then scanned on the
    closed loop up to its size (:func:`flexsat.robust._worstcase._shrink_at`, the step of
    :func:`_polish_worst`), polished and verified (:func:`_verified_rho`).
    """
    rho, d = found
    loop = an.loop
    _count(an, "bracket_worst_searches")
    ms = _scaled(loop.freqresp(np.array([w]))[0], r.Dhat)
    shrunk = _shrink_at(loop, an.blocks, ms, rho, d, restarts=1, seed=an.seed, rtol=0.0)
    if shrunk is None:
        return None
    cand = _polish_worst(loop, an.blocks, *shrunk)
    got = _verified_rho(an, cand)
    if got is None or not 0 < got < rho:
        return None
    return cand


def _certify_at(an: Analysis, level: float, candidates: list[float], budget: int,
                rise=None):
    """Cover ``[0, inf]`` by intervals at ``level``; candidates first, then gap points.

    At most ``budget`` gap points, plus one for each candidate skipped (inside an
    interval already). Returns ``(intervals, gaps, level, rounds)``; the level rises
    only where a bound cannot be brought below it: to ``rise(w, result, level)`` when
    given (the bracket's smaller worst case), else to the bound's level.
    """
    loop = an.loop
    intervals: dict[float, tuple[float, float]] = {}
    queue, added, rounds = list(candidates), 0, 0
    while True:
        for w in queue:
            if w in intervals or any(lo < w < hi for lo, hi in intervals.values()):
                _count(an, "bracket_skipped")
                continue  # inside a certified interval: nothing to prove here
            r = _solve_below(an, w, level)
            if r.upper >= level and rise is not None:
                level = rise(w, r, level)
            if r.upper >= level:
                level = an.level_of(r.upper)  # the intervals certified lower stay valid
            lo, hi = _certify_interval(loop, r.D, r.G, level, w)
            if hi > lo:
                lo, hi = _spot_check(loop, r.D, r.G, level, lo, hi, w)
            intervals[w] = (lo, hi)
        gaps = _uncovered(list(intervals.values()))
        # a skipped candidate leaves its evaluation to a gap point: the points solved
        # never exceed the candidates and the budget
        room = budget + an.counts.get("bracket_skipped", 0) - added
        if not gaps or room <= 0 or rounds > 60:
            break
        rounds += 1
        queue = [float(_gap_point(lo, hi)) for lo, hi in gaps][:room]
        queue = [w for w in queue if w not in intervals]
        if not queue:
            break
        added += len(queue)
    return intervals, gaps, level, rounds


def bracket(an: Analysis, grid: np.ndarray, gap: float) -> bool:
    """Certify ``mu <= (1 + gap) / u`` with ``u`` a worst case found from the rough pass.

    Runs :meth:`Analysis.dc_point`, the closed-loop worst-case search on the rough bounds
    and the certification; sets the analysis' certificate like
    :meth:`Analysis.certify_axis` and its crossing (``bracket_worst``) for
    :meth:`Analysis.search_worst_case`. Returns False (nothing set but the DC point)
    when no verified crossing is found: the caller then refines as usual.
    """
    an.dc_point()
    ws_r = np.array(sorted(an.rough))
    ups_r = np.array([an.rough[float(w)].upper for w in ws_r])
    ws0 = np.concatenate([[0.0], ws_r])
    ups0 = np.concatenate([[an.dc_up], ups_r])
    found = an.find_worst(ws0, ups0, float(ups0.max()), np.inf, False)
    if found is None:
        return False
    rho = _verified_rho(an, found)
    if rho is None or not rho > 0:
        return False
    an.bracket_worst = found
    level = max((1.0 + gap) / rho, an.level_of(an.dc_up))
    wc = _crossing_frequency(an, found)
    order = np.argsort([-an.rough[float(w)].upper for w in grid], kind="stable")
    cands = [float(w) for w in np.asarray(grid)[order]]
    if wc is not None and 0 < wc < np.inf:
        cands.insert(0, wc)

    def rise(w: float, r: MussvResult, level: float) -> float:
        # the bound at w stays above the level: a smaller worst case there lowers the
        # bracket's upper end, and the level follows it (the gap kept)
        better = _smaller_worst(an, w, r, an.bracket_worst)
        if better is None:
            return level
        an.bracket_worst = better
        an.message.append(f"tight bracket: a smaller worst case ({better[0]:.6g}) found "
                          f"from {w:.6g} rad/s, where the bound stayed above the level")
        return max(level, (1.0 + gap) / better[0])

    intervals, gaps, level, rounds = _certify_at(an, level, cands, an.max_points, rise)
    if gaps:  # as certify_axis: a 10 % slack widens every interval
        ws, ups = an.peak()
        intervals, gaps, level, _, r2 = an.certify(1.1 * level, float(ups.max()),
                                                   max(1, an.max_points // 4))
        rounds += r2
    an.set_certificate(intervals, gaps, level, rounds)
    an.message.append(f"tight bracket: the level {level:.6g} certified from the worst case "
                      f"first ({an.counts.get('bracket_solves', 0)} solves, "
                      f"{an.counts.get('bracket_skipped', 0)} points inside certified "
                      "intervals skipped)")
    return True
