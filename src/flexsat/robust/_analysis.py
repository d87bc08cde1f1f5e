"""The robust stability analysis of :func:`flexsat.robstab`, in named phases.

:class:`Analysis` holds the state shared by the phases (the loop, the mu bounds solved so
far by frequency, the levels) and runs them in order (METHOD.md s.4):

1. :meth:`Analysis.initial_grid` -- log grid and pole frequencies;
2. :meth:`Analysis.rough_pass` -- few-iteration upper bounds (valid, loose) for the level;
3. :meth:`Analysis.early_disproof` -- a destabilising perturbation inside the goal's box;
4. :meth:`Analysis.evaluate` -- upper bounds refined as far as the goal or the peak needs;
5. :meth:`Analysis.refine_peaks` -- cold re-solves and a scalar search around the maxima,
   and :meth:`Analysis.resolve_spikes` (no level from a solve that ran out of iterations);
6. :meth:`Analysis.certify_axis` -- the interval certificate (:mod:`._certificate`) over
   ``[0, inf]``, gaps filled by new points;
7. :meth:`Analysis.search_worst_case` -- the closed-loop worst case (:mod:`._worstcase`);
8. :meth:`Analysis.lower_bounds` -- the verified mu lower bound at every grid point
   (:mod:`._sweep`);
9. :meth:`Analysis.result` -- the margin bracket and the result.

In tight mode (no goal) on large problems, phases 4-7 are replaced by
:func:`flexsat.robust._bracket.bracket`: the worst case from the rough bounds first, then
the certificate of the level of a 1.9 % bracket around it.
"""

from __future__ import annotations

import time

import control
import numpy as np
from scipy.optimize import minimize_scalar

from ._bracket import bracket
from ._certificate import _certify_interval, _gap_point, _spot_check, _uncovered
from ._loop import _Loop
from ._rank import reduce_repeated
from ._results import Margin, MuCurve, RobstabResult
from ._structure import parse_blocks
from ._sweep import lower_curve
from ._tasks import Mapper, serial_map
from ._worstcase import (
    _crossings,
    _ill_posed_worst,
    _local_maxima,
    _pole_starts,
    _polish_worst,
    _search_starts,
    _worst_case,
)
from .ssv import MussvResult, mussv

__all__ = ["Analysis"]

# Delta sizes up to which the bounds are always refined to the tight level
_TIGHT_ND = 40
# quasi-Newton iterations of the first (rough) pass over the grid
_DISPROVED_ITERS = 100  # upper-bound iterations per point once the goal is disproved
_ROUGH_ITERS = 15
# large problems: points where the mu lower bound gets power-iteration starts, and where
# its local search runs (the other points get the neighbours' perturbations)
_LOWER_POWER_POINTS = 8
_LOWER_SHRINK_POINTS = 6
# tight mode (no goal): the margin bracket aimed at, relative (Analysis.tighten)
_TIGHT_GAP = 0.02
# large problems in tight mode: the bracket certified directly (robust._bracket), a
# little narrower than the one aimed at
_BRACKET_GAP = 0.019
# fraction of the goal's level that a bound must reach to be accepted without more work
# (the slack widens the certified frequency interval around the point)
_GOAL_SLACK = 0.9
# early disproof: the rays reach this many times the goal's box; a crossing found beyond
# the box is polished (_polish_worst) and disproves the goal if it ends inside
_EARLY_REACH = 1.1
_EARLY_RESTARTS = 4  # random sign patterns of the early search (besides the power ones)
_EARLY_POLISH = 3  # crossings beyond the box polished at most


def _dc_point(loop: _Loop, tol: float, maxiter: int, atol: float):
    """Bounds of mu at ``w = 0`` on the exactly rank-reduced problem (``robust._rank``).

    Returns ``(upper, lower, delta, converged)`` with ``delta`` the per-block scalars of
    the verified perturbation (``det(I - M11(0) Delta) = 0``, so ``A_cl(delta)`` is
    singular) or None, and ``converged`` as :func:`_converged` says of the solve.
    """
    m0 = loop.freqresp(np.array([0.0]))[0].real  # M11(0) = D11 - C1 A^-1 B1 is real
    mr, sr = reduce_repeated(m0, loop.sizes)
    keep = np.nonzero(sr > 0)[0]
    if keep.size == 0:
        return 0.0, 0.0, None, True  # M11(0) = 0: mu = 0 exactly
    res = mussv(mr, [[-int(sr[i]), 0] for i in keep], tol=tol, maxiter=maxiter, atol=atol,
                threads=None)
    delta = None
    if res.lower > 0 and res.delta is not None:
        diag = np.real(np.diag(res.delta))
        first = np.concatenate([[0], np.cumsum(sr[keep])[:-1]])
        delta = np.zeros(len(loop.sizes))
        delta[keep] = diag[first]
    return float(res.upper), float(res.lower), delta, _converged(res)


def _converged(res) -> bool:
    """Whether a `mussv` upper bound is its solver's converged value, not a certificate.

    False for a solve that stopped once the bound reached its ``atol`` (the level the
    analysis needed) or that ran out of iterations (the rough pass).
    """
    return not (res.info.get("stopped_at_atol", False)
                or res.info.get("budget_exhausted", False))


# ---------------------------------------------------------------------------------------


# ---------------------------------------------------------------------------------------
def _physical(source, normalized: dict) -> dict | None:
    if source is None:
        return None
    for attr in ("physical_values", "to_physical", "denormalize"):
        fn = getattr(source, attr, None)
        if callable(fn):
            try:
                return dict(fn(normalized))
            except Exception:  # pragma: no cover - depends on the other module
                pass
    params = getattr(source, "parameters", None) or getattr(source, "uncertain", None)
    if isinstance(params, tuple | list):  # flexsat.uncertain: Parameter(name, ...).value()
        params = {getattr(p, "name", None): p for p in params}
    if isinstance(params, dict):
        out = {}
        for name, value in normalized.items():
            p = params.get(name)
            for attr in ("value", "from_normalized", "physical", "denormalize", "value_at"):
                fn = getattr(p, attr, None)
                if callable(fn):
                    try:
                        out[name] = float(fn(value))
                        break
                    except Exception:  # pragma: no cover
                        continue
        return out or None
    return None


def _lower_over_grid(loop: _Loop, st, ws: np.ndarray, ups: np.ndarray, evals: dict,
                     seeds: dict, seed: int, mapper: Mapper = serial_map
                     ) -> tuple[np.ndarray, list]:
    """Return verified mu lower bounds at the positive finite grid frequencies (else 0).

    :func:`flexsat.robust._sweep.lower_curve` with the closed-loop worst case as a seed,
    the power-iteration starts at every point on small problems and at the largest upper
    bounds on large ones, and the upper bound's ``D`` scalings. Also returns, per point,
    the per-block values of the perturbation (None where none was verified).
    """
    out = np.zeros(len(ws))
    deltas: list = [None] * len(ws)
    pos = np.nonzero((ws > 0) & np.isfinite(ws))[0]
    if pos.size == 0 or loop.nd == 0:
        return out, deltas
    wp = ws[pos]
    ms = loop.freqresp(wp)
    upp = np.nan_to_num(np.asarray(ups, dtype=float)[pos], nan=0.0)
    scal = [evals[float(w)].Dhat if float(w) in evals else None for w in wp]
    local = {int(np.nonzero(pos == k)[0][0]): v for k, v in seeds.items() if k in pos}
    if loop.nd <= _TIGHT_ND:
        power, max_shrink = None, len(wp)
    else:
        # half at the largest upper bounds, half spread over the grid (the upper bounds
        # away from the peak are often loose: narrow peaks hide between them)
        half = _LOWER_POWER_POINTS // 2
        power = np.union1d(np.argsort(-upp)[:half],
                           np.linspace(0, len(wp) - 1, half).round().astype(int))
        max_shrink = _LOWER_SHRINK_POINTS
    res = lower_curve(ms, st, scalings=scal, seeds=local, weight=upp, power=power,
                      max_shrink=max_shrink, seed=seed, mapper=mapper)
    for k, r in zip(pos, res, strict=True):
        out[k] = r.lower
        if r.delta is not None:
            deltas[k] = np.real(np.diag(r.delta))[loop.first]
    return out, deltas


def _initial_grid(poles: np.ndarray, npts: int, omega: np.ndarray | None = None
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Return robstab's initial grid and its lightly damped poles (upper half plane).

    Without ``omega``: ``npts`` log-spaced points from a tenth of the slowest to ten
    times the fastest pole, the poles' natural frequencies and the damped frequencies of
    the well-damped ones (the lightly damped ones get the natural frequency only: the
    damped one is within the peak's half-width of it; their flanks come in a second
    stage). With ``omega``: its positive points. Never empty.
    """
    wn = np.abs(poles[np.abs(poles) > 0])
    light = poles[:0]
    if omega is None:
        lo = 0.1 * (wn.min() if wn.size else 1.0)
        hi = 10 * (wn.max() if wn.size else 1.0)
        heavy = poles[(np.abs(poles) > 0) & (-poles.real >= 0.2 * np.abs(poles))]
        grid = np.concatenate([np.logspace(np.log10(lo), np.log10(hi), npts), wn,
                               np.abs(heavy.imag)])
        light = poles[(np.abs(poles) > 0) & (-poles.real < 0.2 * np.abs(poles))
                      & (poles.imag > 0)]
    else:
        grid = np.array(omega, dtype=float)
    grid = np.unique(np.round(grid[grid > 0], 14))
    if grid.size == 0:
        grid = np.array([max(1.0, float(np.median(wn)) if wn.size else 1.0)])
    return grid, light


class Analysis:
    """One run of :func:`flexsat.robstab` (arguments already checked)."""

    def __init__(self, m: control.StateSpace, names: list[str], sizes: np.ndarray, source,
                 omega, tol: float, level_factor: float, seed: int, restarts: int,
                 max_points: int, npts: int, maxiter: int, margin_goal: float | None,
                 refine_disproved: bool = True, mapper: Mapper = serial_map):
        self.loop = _Loop(m, sizes)
        # runs the independent pieces (rays of the worst-case search, local searches of
        # the lower bound) in order or on a Dask cluster (robust._tasks), same result
        self.map = mapper
        self.refine_disproved = refine_disproved
        self.disproved = False  # goal disproved early, kept for refinement (not proof)
        self.early_worst: tuple[float, np.ndarray] | None = None  # (rho, direction)
        self.names, self.source = names, source
        self.blocks = [[-int(r), 0] for r in sizes]
        self.st = parse_blocks(self.blocks)
        self.omega, self.tol, self.level_factor = omega, tol, level_factor
        self.seed, self.restarts, self.max_points = seed, restarts, max_points
        self.npts, self.maxiter, self.margin_goal = npts, maxiter, margin_goal
        loop = self.loop
        self.poles = np.linalg.eigvals(loop.a) if loop.nx else np.zeros(0)
        # mu upper bounds by frequency: every point (evals), those refined from a
        # non-rough start (solved: the warm starts), the first pass (rough)
        self.evals: dict[float, MussvResult] = {}
        self.solved: dict[float, MussvResult] = {}
        self.rough: dict[float, MussvResult] = {}
        # half the largest rough bound (flanks), largest refined bound, goal's mu level
        self.rough_floor = 0.0
        self.refined = 0.0
        self.goal = None if margin_goal is None else 1.0 / (margin_goal * level_factor)
        # on large problems with a goal, a rough bound below what evaluate() accepts (90 %
        # of the goal's level) needs no more iterations
        self.ratol = (_GOAL_SLACK * self.goal if self.goal is not None
                      and loop.nd > _TIGHT_ND else 0.0)
        self.light = self.poles[:0]
        self.times: dict[str, float] = {}
        self.counts = {"rounds": 0, "re_solved_for_goal": 0, "spikes_re_solved": 0}
        self.message: list[str] = []
        self.extra_seeds: dict[float, np.ndarray] = {}
        self.bracket_worst: tuple[float, np.ndarray] | None = None  # (rho, direction)

    # -- phases -------------------------------------------------------------------------
    def run(self) -> RobstabResult:
        """Run the phases in order and return the result."""
        pscale = max(1.0, float(np.max(np.abs(self.poles), initial=0.0)))
        if self.poles.size and np.max(self.poles.real) >= -1e-12 * pscale:
            return self.unstable_result()
        t0 = time.perf_counter()
        grid = self.initial_grid()
        prev0 = self.rough_pass(grid)
        # With a goal on a large Delta the certification alone places the points near the
        # lightly damped poles (it cannot miss a peak: it proves bounds on whole
        # intervals); pre-placing them cost time for nothing there (spacecraft loop: 45 s
        # instead of 57 s, the same margin).
        # tight mode on a large problem: the worst case first, then the certificate of
        # the bracket's level (robust._bracket), which needs no flanks either
        tight_large = self.margin_goal is None and self.loop.nd > _TIGHT_ND
        if not self.ratol and not tight_large:
            grid = self.add_flanks(grid, prev0)
        if self.early_disproof() and self.ratol and not self.disproved:
            grid = self.add_flanks(grid, prev0)  # the tightest bounds are wanted: flanks
        t_rough = time.perf_counter()
        if tight_large and bracket(self, grid, _BRACKET_GAP):
            t1 = t2 = t_rough  # its time counts as certify's
        else:
            if tight_large:  # no verified worst case to bracket: the usual refinement
                grid = self.add_flanks(grid, prev0)
            self.evaluate(grid)
            t1 = time.perf_counter()
            self.refine_peaks()
            self.counts["spikes_re_solved"] = self.resolve_spikes()
            t2 = time.perf_counter()
            self.dc_point()
            self.certify_axis()
        t3 = time.perf_counter()
        self.search_worst_case()
        t4 = time.perf_counter()
        self.lower_bounds()
        t5 = time.perf_counter()
        self.tighten()
        t6 = time.perf_counter()
        self.times = {"time_grid_s": t1 - t0, "time_peak_refine_s": t2 - t1,
                      "time_certify_s": t3 - t2, "time_worst_case_s": t4 - t3,
                      "time_lower_bound_s": t5 - t4, "time_tighten_s": t6 - t5}
        return self.result()

    def unstable_result(self) -> RobstabResult:
        """Margin 0 with the unstable nominal pole (no analysis)."""
        poles, names = self.poles, self.names
        k = int(np.argmax(poles.real))
        curve = MuCurve(np.zeros(0), np.zeros(0), np.zeros(0))
        wc = {"normalized": dict.fromkeys(names, 0.0), "physical": _physical(
            self.source, dict.fromkeys(names, 0.0)), "poles": poles, "pole": poles[k],
              "residual": 0.0}
        return RobstabResult(Margin(0.0, 0.0), float(abs(poles[k].imag)), wc, curve, False,
                             True, [], np.inf, "nominal system is unstable: margin 0 "
                             f"(pole {poles[k]:.6g})")

    def initial_grid(self) -> np.ndarray:
        """Log grid plus the pole natural (and, for damped poles, damped) frequencies."""
        if self.omega is not None:
            return _initial_grid(self.poles, self.npts, self.omega)[0]
        grid, self.light = _initial_grid(self.poles, self.npts)
        return grid

    def rough_pass(self, ws: np.ndarray, prev0: MussvResult | None = None):
        """Few-iteration upper bounds (still valid) to know the peak level.

        Far below it only "mu <= a fraction of the peak" needs to be proven. ``w = 0`` is
        not in this pass: ``M11(0)`` is real with rank-deficient block rows and its
        full-size bound stalls far above the true value (:meth:`dc_point`).
        """
        for w, mw in zip(ws, self.loop.freqresp(ws), strict=True):
            prev0 = mussv(mw, self.blocks, tol=self.tol, maxiter=_ROUGH_ITERS, lower=False,
                          warm=prev0, atol=self.ratol, threads=None)
            self.rough[float(w)] = prev0
            self.rough_floor = max(self.rough_floor, 0.5 * prev0.upper)
        return prev0

    def add_flanks(self, grid: np.ndarray, prev0: MussvResult | None) -> np.ndarray:
        """Add the flanks of the lightly damped poles whose peak matters.

        Those whose rough bound at the natural frequency is above half the rough peak:
        narrow peaks hide there.
        """
        keys = np.array(sorted(self.rough))

        def rough_at(w):  # the rough bound at the grid point nearest to w
            return self.rough[float(keys[np.argmin(np.abs(keys - w))])].upper

        flanks = [abs(p.imag) + (-p.real) * np.array([-1.0, -0.5, 0.5, 1.0])
                  for p in self.light if rough_at(abs(p)) >= self.rough_floor]
        if flanks:
            extra = np.unique(np.round(np.concatenate(flanks), 14))
            extra = extra[(extra > 0) & ~np.isin(extra, grid)]
            self.rough_pass(extra, prev0)
            grid = np.union1d(grid, extra)
        return grid

    def early_disproof(self) -> bool:
        """Search a destabilising perturbation inside the goal's box (a few rays).

        The rays reach ``_EARLY_REACH`` times the goal's box; a crossing found beyond the
        box is polished by the real-mu local search at its frequency and counts only if
        it ends inside (of size at most ``margin_goal``). When one is found the goal is
        dropped (``self.goal = None``): the tightest bounds are wanted after all, and
        refined as usual; with ``refine_disproved=False`` the rest of the run needs valid
        bounds only (rough bounds below the goal's mu level kept, no flanks, no spike
        re-solves) and the perturbation is a candidate of the final worst-case search.
        """
        if self.goal is None:
            return False
        keys_r = np.array(sorted(self.rough))
        ups_r = np.array([self.rough[float(w)].upper for w in keys_r])
        edge = self.margin_goal  # a perturbation this large (box units) disproves it
        starts = _search_starts(self.loop, self.st, keys_r, ups_r,
                                np.random.default_rng(self.seed), _EARLY_RESTARTS)
        early = None
        for rho, d in _crossings(self.loop, starts, _EARLY_REACH * edge,
                                 mapper=self.map)[:_EARLY_POLISH]:
            if rho > edge and len(self.loop.sizes) > 1:
                # just outside the box: the real-mu local search at its crossing
                # frequency can carry it inside (Fig. 10 re-check of spacecraft A: 1.0018
                # -> 0.9975 in 2 s; the goal was otherwise disproved after 290 s of
                # refinement). Which crossing a ray finds first is sensitive to rounding:
                # on that loop with C scaled by 1 +- 1e-14, the crossings found (1.004 to
                # 1.03) stayed outside, so this is a cheap chance, not a guarantee
                rho, d = _polish_worst(self.loop, self.blocks, rho, d)
            if rho <= edge:
                early = (rho, d)
                break
        if early is None:
            return False
        self.early_worst = early
        if self.refine_disproved:
            self.goal = None
        else:
            self.disproved = True
            self.message.append(f"margin goal {self.margin_goal:g} disproved by the first "
                                "search: bounds refined only as far as the goal asks "
                                "(refine_disproved=False)")
        return True

    def evaluate(self, ws) -> None:
        """Upper bounds at ``ws``, refined as far as the goal or the peak needs."""
        loop, blocks, tol, maxiter = self.loop, self.blocks, self.tol, self.maxiter
        rough, evals, solved = self.rough, self.evals, self.solved
        ws = np.atleast_1d(ws)
        # largest rough bounds first: the refined peak is known early, and the points
        # whose (valid) rough bound is already below 80 % of it need no refinement. The
        # threshold is relative to refined values only: 15-iteration bounds can be ten
        # times too high, and a floor taken from them accepted loose bounds everywhere.
        ws = ws[np.argsort([-(rough[float(w)].upper if float(w) in rough else np.inf)
                            for w in ws], kind="stable")]
        ms = loop.freqresp(ws)
        prev = None
        for w, mw in zip(ws, ms, strict=True):
            # only mu <= 80% of the (refined) peak needs proving away from the peak, and
            # never more than what proves the margin goal
            atol = 0.8 * self.refined
            if self.goal is not None:
                # proving the goal is enough here (small problems: the tight bound is
                # cheap, so it is taken when it is below the goal's)
                atol = (min(atol, _GOAL_SLACK * self.goal) if loop.nd <= _TIGHT_ND
                        else _GOAL_SLACK * self.goal)
            cheap = rough.get(float(w))
            if cheap is not None and (cheap.upper <= atol or self.disproved):
                # (a disproved goal, not refined: the rough bound is valid, and enough;
                # refining those above the goal's mu level cost the Fig. 10 re-check of
                # spacecraft A 81 s instead of 50 s for a lower end 0.68 instead of 0.13)
                evals[float(w)] = cheap  # already proves mu <= a fraction of the peak
                continue
            # warm start from the nearest refined point, never from the rough pass: its
            # 15-iteration scalings sit in badly scaled regions that a warm start (fine
            # smoothing only) cannot leave (76-channel loop at 10.8 rad/s: 7.36 from the
            # rough start, 0.90 from a refined neighbour, 1.02 cold)
            if solved:
                keys = np.array(list(solved))
                prev = solved[float(keys[np.argmin(np.abs(np.log1p(keys) - np.log1p(w)))])]
            # a disproved goal needs valid bounds, not tight ones: a short solve
            r = mussv(mw, blocks, tol=tol, lower=False, warm=prev, atol=atol, threads=None,
                      maxiter=min(maxiter, _DISPROVED_ITERS) if self.disproved else maxiter)
            goal = self.goal
            if goal is not None and not self.disproved and r.upper > goal:
                # proving the goal: try cold too (pointless once the goal is disproved)
                rc = mussv(mw, blocks, tol=tol, maxiter=maxiter, lower=False,
                           atol=_GOAL_SLACK * goal, threads=None)
                r = rc if rc.upper < r.upper else r
            evals[float(w)] = r
            solved[float(w)] = r
            self.refined = max(self.refined, r.upper)

    def peak(self) -> tuple[np.ndarray, np.ndarray]:
        """Frequencies solved so far (sorted) and their upper bounds."""
        ws = np.array(sorted(self.evals))
        ups = np.array([self.evals[w].upper for w in ws])
        return ws, ups

    def upper_converged(self) -> np.ndarray:
        """Per point of the curves (``self.ws``), whether its upper bound converged.

        :func:`_converged` of the point's solve (``w = 0``: the rank-reduced DC solve);
        False for a point without a solve of its own.
        """
        return np.array([self.dc_converged if w == 0 else
                         (float(w) in self.evals and _converged(self.evals[float(w)]))
                         for w in self.ws], dtype=bool)

    def _update_refined(self) -> None:
        self.refined = max(e.upper for e in self.evals.values())

    def recheck_top(self, count: int = 5, rounds: int = 4) -> None:
        """Re-solve the largest bounds from a cold start (they set the margin).

        A warm start from a distant frequency can leave the solver in a badly scaled
        region; the better of the two certificates is kept.
        """
        done: set[float] = set()
        for _ in range(rounds):
            ws_, ups_ = self.peak()
            todo = [float(w) for w in ws_[np.argsort(-ups_)][:count] if float(w) not in done]
            if not todo:
                break
            for w in todo:
                done.add(w)
                mw = self.loop.freqresp(np.array([w]))[0]
                r = mussv(mw, self.blocks, tol=self.tol, maxiter=min(self.maxiter, 300),
                          lower=False, threads=None)
                if r.upper < self.evals[w].upper:
                    self.evals[w] = r
            self._update_refined()

    def refine_peaks(self) -> None:
        """Cold re-solves of the top (no goal) and a bounded search around the maxima.

        Skipped when the goal was disproved and ``refine_disproved`` is False: the peak's
        tightness sets no decision then (the verified worst case does).
        """
        if self.disproved:
            return
        if self.goal is None:  # the tightest peak is wanted, not just the goal's proof
            # (no goal asked, or the early ray search disproved it: the bounds set the margin)
            self.recheck_top(count=3, rounds=1)
        ws, ups = self.peak()
        idx = [k for k in _local_maxima(ups) if ups[k] > 0]
        for k in sorted(idx, key=lambda k: -ups[k])[:3]:
            a, b = ws[max(k - 1, 0)], ws[min(k + 1, len(ws) - 1)]
            if b <= a:
                continue

            def neg(w):
                self.evaluate(np.array([w]))
                return -self.evals[float(w)].upper

            minimize_scalar(neg, bounds=(a, b), method="bounded",
                            options={"maxiter": 12, "xatol": 1e-6 * max(b, 1e-9)})

    def resolve_spikes(self, rounds: int = 6) -> int:
        """Re-solve the top bounds that are spikes from a solve that ran out of iterations.

        No certified level may depend on where an iteration budget ended: a bound within
        5 % of the peak, above ``1.02`` times both neighbours, with ``budget_exhausted``,
        is solved again with four times the iterations, cold and from each neighbour's
        scalings (two-wing loop, Delta 86 x 86: 1.042 at 3.2693 rad/s from an
        under-converged solve, 0.134 with 3000 iterations, neighbours 0.835). The best
        certificate is kept. Skipped once the goal is disproved and not to be refined
        (``refine_disproved=False``): the bounds then need to be valid, not tight.
        """
        if self.disproved:
            return 0
        n = 0
        done: set[float] = set()
        evals = self.evals
        for _ in range(rounds):
            ws_, ups_ = self.peak()
            spikes = [k for k in np.argsort(-ups_)[:8]
                      if float(ws_[k]) not in done and ups_[k] >= 0.95 * ups_.max()
                      and evals[float(ws_[k])].info.get("budget_exhausted")
                      and ups_[k] > 1.02 * max(ups_[max(k - 1, 0)] if k > 0 else 0.0,
                                               ups_[k + 1] if k + 1 < len(ups_) else 0.0)]
            if not spikes:
                break
            for k in spikes:
                w = float(ws_[k])
                done.add(w)
                mw = self.loop.freqresp(np.array([w]))[0]
                best = evals[w]
                warms = [None] + [evals[float(ws_[j])] for j in (k - 1, k + 1)
                                  if 0 <= j < len(ws_)]
                for warm in warms:
                    r = mussv(mw, self.blocks, tol=self.tol, maxiter=4 * self.maxiter,
                              lower=False, warm=warm, threads=None)
                    if r.upper < best.upper:
                        best = r
                if best is not evals[w]:
                    evals[w] = best
                    n += 1
        if n:
            self._update_refined()
        return n

    def dc_point(self) -> None:
        """``w = 0`` on the exactly rank-reduced problem (:func:`_dc_point`)."""
        self.dc_up, self.dc_low, self.dc_delta, self.dc_converged = _dc_point(
            self.loop, self.tol, self.maxiter, atol=0.8 * self.refined)

    def level_of(self, top: float) -> float:
        """Certified level for a peak bound ``top``."""
        return self.level_factor * top if top > 0 else 1e-12

    def certify(self, level: float, top: float, budget: int):
        """Intervals at ``level`` from every needed point; fill gaps with new points."""
        loop, evals = self.loop, self.evals
        intervals: dict[float, tuple[float, float]] = {}
        rounds = 0
        n0 = len(evals)
        while True:
            for w in sorted(evals):
                if w in intervals or any(lo < w < hi for lo, hi in intervals.values()):
                    continue  # already inside a certified interval: no certificate needed
                r = evals[w]
                lo, hi = _certify_interval(loop, r.D, r.G, level, w)
                if hi > lo:
                    lo, hi = _spot_check(loop, r.D, r.G, level, lo, hi, w)
                intervals[w] = (lo, hi)
            gaps = _uncovered(list(intervals.values()))
            if not gaps or len(evals) >= n0 + budget or rounds > 60:
                break
            rounds += 1
            new = [_gap_point(lo, hi) for lo, hi in gaps][: max(1, n0 + budget
                                                                 - len(evals))]
            new = [w for w in new if float(w) not in evals]
            if not new:
                break
            self.evaluate(np.array(new))
            newtop = max(evals[float(w)].upper for w in new)
            if newtop > level and self.resolve_spikes(rounds=2):
                newtop = max(evals[float(w)].upper for w in new)
            if newtop > level:
                top = max(top, newtop)
                level = self.level_of(top)  # intervals certified lower stay valid
        return intervals, gaps, level, top, rounds

    def push_below(self, thr: float, count: int = 40) -> int:
        """Re-solve the largest bounds above ``thr``, highest first.

        Cold first, then from the scalings of lower neighbours (a point lowered here
        helps the next one).
        """
        n = 0
        tried: set[float] = set()
        evals = self.evals
        for _ in range(count):
            ws_, ups_ = self.peak()
            order = [k for k in np.argsort(-ups_) if float(ws_[k]) not in tried]
            if not order or ups_[order[0]] <= thr:
                break
            k = order[0]
            w = float(ws_[k])
            tried.add(w)
            mw = self.loop.freqresp(np.array([w]))[0]
            best = evals[w]
            tries = [None] + [evals[float(ws_[j])] for j in (k - 1, k + 1)
                              if 0 <= j < len(ws_) and ups_[j] < ups_[k]]
            for warm in tries:
                r = mussv(mw, self.blocks, tol=self.tol, maxiter=self.maxiter, lower=False,
                          warm=warm, atol=0.9 * thr, threads=None)
                if r.upper < best.upper:
                    best = r
                if best.upper <= thr:
                    break
            if best.upper < evals[w].upper * (1 - 1e-3):
                evals[w] = best
                n += 1
        self._update_refined()
        return n

    def pole_on_axis(self, delta: np.ndarray, w: float):
        """Closed-loop poles with ``delta`` and the index of one on the axis near ``j w``.

        ``None`` when the loop is ill-posed with ``delta`` or its pole nearest ``j w`` is
        not on the imaginary axis (relative ``1e-7``): the check that makes a mu lower
        bound's singularising perturbation a verified destabilising one.
        """
        acl = self.loop.state_matrix(delta)
        if acl is None:
            return None
        pl = np.linalg.eigvals(acl)
        j = int(np.argmin(np.abs(pl - 1j * w)))
        if abs(pl[j].real) > 1e-7 * max(1.0, abs(pl[j])):
            return None
        return pl, j

    def disprove_at_blockers(self) -> bool:
        """Search a disproof of the goal where its proof is blocked, before more effort.

        The points whose upper bound stays above the goal's level are where a
        destabilising perturbation inside the box, if any, is. The verified mu lower bound
        over the whole grid solved so far (:func:`_lower_over_grid`: continuation chains
        warm-started from the upper bounds' D scalings) is much cheaper than re-solving
        those bounds cold (:meth:`push_below`), which cannot succeed when the goal is
        false. The chains need the whole grid: on the Fig. 10 re-check of spacecraft A
        (152 channels, the worst case at 0.998 times the box near 330 rad/s) the search at
        the 8 largest bounds alone found nothing, and the goal was disproved only by the
        final lower bound, after 17 cold re-solves (498 s in all). A lower bound of at
        least ``1 / margin_goal`` at a point above the goal's level, whose closed loop
        has the pole on the imaginary axis, disproves the goal; its perturbation seeds
        the final lower bounds.
        """
        ws, ups = self.peak()
        if not np.any(ups > self.goal):
            return False
        curve, deltas = _lower_over_grid(self.loop, self.st, ws, ups, self.evals, {},
                                         self.seed, self.map)
        cand = np.nonzero((curve > 0) & (curve * self.margin_goal >= 1.0))[0]
        for k in cand[np.argsort(-curve[cand])]:
            if self.pole_on_axis(deltas[k], ws[k]) is None:
                continue
            self.extra_seeds[float(ws[k])] = deltas[k]
            self.message.append(f"margin goal {self.margin_goal:g} disproved by the mu "
                                f"lower bound at {ws[k]:.6g} rad/s, where its proof was "
                                "blocked")
            if self.refine_disproved:
                self.goal = None
            else:
                self.disproved = True
            return True
        return False

    def certify_axis(self) -> None:
        """Certify ``[0, inf]`` at the tightest level the bounds allow (or the goal's)."""
        max_points = self.max_points
        ws, ups = self.peak()
        top = max(float(ups.max()) if ups.size else 0.0, self.dc_up)
        level = self.level_of(top)
        intervals, gaps, level, top, rounds = self.certify(level, top, max_points)
        if (self.goal is not None and not self.disproved and top > 0
                and 1.0 / level <= self.margin_goal):
            # the margin of interest is not proven: the bounds above the level that would
            # prove it get more effort (the bound depends on the solver's start on large
            # problems), then the whole axis is certified again at the new level
            pushed = 0 if self.disprove_at_blockers() else self.push_below(self.goal)
            self.counts["re_solved_for_goal"] = pushed
            if pushed:
                ws, ups = self.peak()
                top = max(float(ups.max()), self.dc_up)
                intervals, gaps, level, top, r2 = self.certify(self.level_of(top), top,
                                                               max(1, max_points // 2))
                rounds += r2
        if gaps and self.goal is not None and not self.disproved and level < self.goal:
            # the tight level left gaps: certify the goal's level instead; its slack
            # widens every interval, so the points already solved usually cover the axis
            intervals, gaps, level, top, r2 = self.certify(self.goal, top,
                                                           max(1, max_points // 2))
            rounds += r2
        if gaps and (self.goal is None or self.disproved) and top > 0:
            # no goal to fall back on: a 10 % slack on the level widens every interval; a
            # slightly smaller margin proven on the whole axis beats a tight one on a grid
            intervals, gaps, level, top, r2 = self.certify(1.1 * level, top,
                                                           max(1, max_points // 4))
            rounds += r2
        self.set_certificate(intervals, gaps, level, rounds)

    def set_certificate(self, intervals: dict, gaps: list, level: float,
                        rounds: int) -> None:
        """Keep a certificate of the axis and the curves of the points solved so far."""
        self.counts["rounds"] = rounds
        self.intervals, self.level = intervals, level
        self.certified = not gaps
        ws, ups = self.peak()
        self.ws = np.concatenate([[0.0], ws])
        self.ups = np.concatenate([[self.dc_up], ups])
        self.top = float(self.ups.max())
        self.w_peak = float(self.ws[int(np.argmax(self.ups))])
        self.margin_lower = (1.0 / level if self.certified else
                             (1.0 / self.top if self.top > 0 else np.inf))

    def find_worst(self, ws: np.ndarray, ups: np.ndarray, top: float, margin_lower: float,
                   certified: bool):
        """Smallest closed-loop crossing ``(rho, d)`` found from the bounds ``ups``, or None.

        Rays from the sign patterns of :func:`_search_starts` (and the DC perturbation),
        and, without a goal or without a crossing, from the poles near the mu peaks; the
        best crossing is polished (:func:`_polish_worst`). Not yet verified.
        """
        loop, blocks = self.loop, self.blocks
        rng = np.random.default_rng(self.seed)
        starts = _search_starts(loop, self.st, ws, ups, rng, self.restarts)
        if self.dc_delta is not None:  # verified at w = 0: A_cl is singular at dc_delta
            starts.insert(3, self.dc_delta)
        # rays reach at least twice the box: a loose upper bound (4 / top small) must not
        # hide a destabilising perturbation inside or near the box itself
        rho_max = max(4.0 / top if top > 0 else 4.0, 2.0)
        if np.isfinite(margin_lower):
            rho_max = max(rho_max, 2.0 * margin_lower)
        rho_min = (0.999 * margin_lower if certified and np.isfinite(margin_lower)
                   else 0.0)
        found = _worst_case(loop, starts, rho_max, rho_min, self.map)
        if self.early_worst is not None and (found is None
                                             or self.early_worst[0] < found[0]):
            found = self.early_worst  # the early disproof's (already polished)
        if (found is None or self.goal is None) and len(loop.sizes) > 1:
            # no crossing from the sign patterns, or the tightest margin asked for: follow
            # the poles near the mu peaks too (a few seconds on the 152-channel loop)
            probe = 2.0 * margin_lower if np.isfinite(margin_lower) else 2.0
            more = _worst_case(loop, _pole_starts(loop, ws, ups, min(probe, rho_max)),
                               rho_max, rho_min, self.map)
            if more is not None and (found is None or more[0] < found[0]):
                found = more
        if found is not None and len(loop.sizes) > 1:
            found = _polish_worst(loop, blocks, *found)
        return found

    def search_worst_case(self) -> None:
        """Destabilising perturbation on the closed loop, verified (``self.worst``).

        In the bracket mode (:meth:`bracket`) the crossing it found before certifying is
        taken, not searched again.
        """
        loop, names, blocks = self.loop, self.names, self.blocks
        ws, ups = self.ws, self.ups
        found = (self.bracket_worst if self.bracket_worst is not None else
                 self.find_worst(ws, ups, self.top, self.margin_lower, self.certified))
        self.worst = None
        self.margin_upper = np.inf
        self.wc_freq = self.w_peak
        self.lower_curve = np.zeros_like(ups)
        self.lower_curve[0] = self.dc_low
        if found is None:
            return
        rho, d = found
        delta = rho * d
        acl = loop.state_matrix(delta)
        if acl is None:
            # the crossing is a loss of well-posedness: det(I - D11 Delta) = 0, a pole
            # through infinity (spacecraft loop, margin_goal=None: a real pole at +3.8e4
            # just beyond rho). Verified by the singular value and the unstable pole after.
            ill = _ill_posed_worst(loop, delta)
            if ill is not None:
                self.margin_upper = rho
                self.wc_freq = np.inf
                normalized = {n: float(v) for n, v in zip(names, delta, strict=True)}
                dmat = np.diag(delta[loop.rep]).astype(complex)
                res = mussv(loop.d.astype(complex), blocks, delta0=dmat, restarts=0,
                            local_search=False, upper=False, threads=None)
                self.worst = {"normalized": normalized,
                              "physical": _physical(self.source, normalized),
                              "poles": ill[0], "pole": complex(np.inf), "residual": ill[1],
                              "mussv_at_critical": res, "ill_posed": True}
                self.message.append("the worst case makes the loop ill-posed (det(I - D11 "
                                    "Delta) = 0: a pole through infinity)")
            return
        pl = np.linalg.eigvals(acl)
        k = int(np.argmax(pl.real))
        on_axis = abs(pl[k].real) <= 1e-7 * max(1.0, abs(pl[k]))
        self.wc_freq = wc_freq = float(abs(pl[k].imag))
        if not on_axis:
            return
        self.margin_upper = rho
        self.worst = self.worst_case_entry(delta, pl, k, wc_freq)
        res = self.worst["mussv_at_critical"]
        if wc_freq == 0.0:  # a real pole through s = 0: the DC point
            self.lower_curve[0] = max(self.lower_curve[0], res.lower, 1.0 / rho)
            return
        ws = np.append(ws, wc_freq)
        ups = np.append(ups, np.nan)
        lower = np.append(self.lower_curve, max(res.lower, 1.0 / rho))
        order = np.argsort(ws)
        ws, ups, lower = ws[order], ups[order], lower[order]
        # mu upper at the critical frequency itself (the bracket mode solved it already)
        if self.bracket_worst is None or wc_freq not in self.evals:
            self.evaluate(np.array([wc_freq]))
        self.ups = np.array([self.evals[float(w)].upper if np.isnan(u) else u
                             for w, u in zip(ws, ups, strict=True)])
        self.ws, self.lower_curve = ws, lower

    def worst_case_entry(self, delta: np.ndarray, pl: np.ndarray, k: int,
                         wc_freq: float) -> dict:
        """Build the ``worst_case`` dict of a perturbation with the closed-loop pole ``pl[k]``."""
        loop, names = self.loop, self.names
        mwc = loop.freqresp(np.array([wc_freq]))[0]
        dmat = np.diag(delta[loop.rep]).astype(complex)
        res = mussv(mwc, self.blocks, delta0=dmat, restarts=0, local_search=False,
                    upper=False, threads=None)
        resid = float(np.linalg.svd(np.eye(loop.nd) - mwc @ dmat, compute_uv=False)[-1])
        normalized = {n: float(v) for n, v in zip(names, delta, strict=True)}
        worst = {"normalized": normalized, "physical": _physical(self.source, normalized),
                 "poles": pl, "pole": pl[k], "residual": resid, "mussv_at_critical": res}
        sub = getattr(self.source, "substitute_normalized", None)
        if callable(sub):
            try:
                try:
                    pert = sub(normalized, allow_outside=True)
                except TypeError:
                    pert = sub(normalized)
                worst["system"] = pert
                worst["poles_substituted"] = control.poles(pert)
            except Exception as exc:  # pragma: no cover - depends on other module
                worst["substitute_error"] = repr(exc)
        return worst

    def lower_bounds(self) -> None:
        """Compute the mu lower bound at every grid frequency.

        A destabilising perturbation found there that is smaller than the worst case
        (and verified on the closed loop) becomes the worst case.
        """
        seeds = {}
        ws = self.ws
        worst = self.worst
        if worst is not None and not worst.get("ill_posed") and 0 < self.wc_freq < np.inf:
            k = int(np.argmin(np.abs(ws - self.wc_freq)))
            seeds[k] = np.array([worst["normalized"][n] for n in self.names])
        elif worst is not None and worst.get("ill_posed"):
            # det(I - D11 Delta) = 0 and M11(j w) -> D11: the ill-posed worst case nearly
            # singularises M11 at the highest grid frequency; continued from there down
            fin = np.nonzero(np.isfinite(ws) & (ws > 0))[0]
            if fin.size:
                seeds[int(fin[-1])] = np.array([worst["normalized"][n] for n in self.names])
        for w, d in self.extra_seeds.items():  # disproofs found during certification
            seeds.setdefault(int(np.argmin(np.abs(ws - w))), d)
        curve, deltas = _lower_over_grid(self.loop, self.st, ws, self.ups, self.evals,
                                         seeds, self.seed, self.map)
        self.lower_curve = np.where(curve > self.lower_curve, curve, self.lower_curve)
        if not curve.size:
            return
        k = int(np.argmax(curve))
        if not (curve[k] > 0 and 1.0 / curve[k] < self.margin_upper * (1 - 1e-9)):
            return
        # det(I - M(j w) Delta) = 0: with this Delta the loop has a pole at j w; accepted
        # as the worst case when the closed loop shows it
        delta = deltas[k]
        found = self.pole_on_axis(delta, ws[k])
        if found is None:
            return
        pl, j = found
        self.margin_upper = float(1.0 / curve[k])
        self.wc_freq = float(abs(pl[j].imag))
        self.worst = self.worst_case_entry(delta, pl, j, self.wc_freq)
        self.message.append(f"worst case from the mu lower bound at {ws[k]:.6g} rad/s")

    def tighten(self, gap: float = _TIGHT_GAP, iters: int = 4) -> None:
        """Tightest bounds (no goal): solve further the bounds a narrow bracket needs.

        With a verified worst case at ``margin_upper``, a certificate at the mu level
        ``(1 + gap) / margin_upper`` brackets the margin within ``gap``. The upper bounds
        above that level are re-solved with ``iters`` times the iterations (cold, then
        from lowered neighbours: :meth:`push_below`), and the axis is certified again;
        the new certificate replaces the old one only when it covers ``[0, inf]`` at a
        lower level. On the large spacecraft loops the D,G solver is far from converged
        after its default iterations away from the peak, and the loosest of those bounds
        set the certified margin (spacecraft A nominal loop: 46 bounds above the level,
        e.g. 0.581, 0.554 and 0.465 with 300, 800 and 3000 iterations at 376 rad/s; the
        certified margin 1.513 -> 1.699 against the verified 1.767, in 234 s more).
        The curves keep their points; their upper bounds are the lowered ones.
        """
        if (self.goal is not None or self.disproved or not np.isfinite(self.margin_upper)
                or self.margin_upper <= 0):
            return
        target = (1.0 + gap) / (self.margin_upper * self.level_factor)
        if self.certified and self.level <= target * self.level_factor:
            return
        saved = self.maxiter
        self.maxiter = iters * saved
        try:
            pushed = self.push_below(target, count=4 * self.max_points)
            if not pushed:
                return
            self.counts["tightened"] = pushed
            ws, ups = self.peak()
            top = max(float(ups.max()), self.dc_up)
            intervals, gaps, level, top, rounds = self.certify(
                self.level_of(top), top, max(1, self.max_points // 2))
        finally:
            self.maxiter = saved
        self.counts["rounds"] += rounds
        # the curves: the same points, with the lowered bounds (w = 0 stays the DC bound)
        self.ups = np.array([self.evals[float(w)].upper if float(w) in self.evals and k
                             else u for k, (w, u) in enumerate(zip(self.ws, self.ups,
                                                                   strict=True))])
        self.top = float(self.ups.max())
        self.w_peak = float(self.ws[int(np.argmax(self.ups))])
        if gaps or (self.certified and level >= self.level):
            return
        self.intervals, self.level, self.certified = intervals, level, True
        self.margin_lower = 1.0 / level
        self.message.append(f"{pushed} bounds above the level of a {100 * gap:g} % bracket "
                            f"solved further ({iters}x the iterations)")

    def result(self) -> RobstabResult:
        """Assemble the result: margin bracket, worst case and curves."""
        margin_lower, margin_upper = self.margin_lower, self.margin_upper
        certified = self.certified
        message = self.message
        if margin_lower > margin_upper:
            message.append(f"grid estimate {margin_lower:.6g} above the verified "
                           f"destabilising scale {margin_upper:.6g}: lower bound reduced "
                           "to it")
            margin_lower = margin_upper
            certified = False
        intervals = self.intervals
        ivs = sorted({iv for iv in intervals.values() if iv[1] > iv[0]})
        merged: list[list[float]] = []
        for lo, hi in ivs:
            if merged and lo <= merged[-1][1]:
                merged[-1][1] = max(merged[-1][1], hi)
            else:
                merged.append([lo, hi])
        status = ("certified on [0, inf]" if certified else
                  f"NOT certified on {len(_uncovered(list(intervals.values())))} gap(s)")
        message.insert(0, f"margin in [{margin_lower:.6g}, {margin_upper:.6g}]"
                          f" (mu peak {self.top:.6g} near {self.w_peak:.6g} rad/s; {status})")
        if margin_lower > 1 and certified:
            message.append("robustly stable on the whole uncertainty box")
        elif margin_lower > 1:
            message.append("mu below 1 on the frequencies analysed, but not on every "
                           "interval")
        elif margin_upper < 1:
            message.append("NOT robustly stable: the worst case lies inside the box")
        info = {"n_frequencies": len(self.evals), "mu_peak_frequency": self.w_peak,
                **self.counts, **self.times,
                "uncovered": _uncovered(list(intervals.values()))}
        return RobstabResult(
            margin=Margin(float(margin_lower), float(margin_upper)),
            critical_frequency=float(self.wc_freq), worst_case=self.worst,
            mu=MuCurve(self.ws, self.ups, self.lower_curve, self.upper_converged()),
            nominal_stable=True,
            certified=bool(certified), certified_intervals=[tuple(x) for x in merged],
            certified_level=float(self.level), message="; ".join(message),
            success=bool(certified), info=info)
