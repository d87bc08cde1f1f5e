"""The upper-bound sweep of :func:`flexsat.wcgain`: certificates over frequency.

A :class:`Sweep` holds the state of the sweep (the level ``b`` being proven, the mu
solves and their warm starts, the certified intervals) and evaluates frequencies one by
one, each certified as soon as it is evaluated (:mod:`flexsat.robust.wcgain` for the
theory: ``gamma_wc <= b`` when ``mu(S_b M(jw)) < 1`` on ``[0, inf]``).

The initial grid can be split into contiguous frequency bands swept independently
(:func:`sweep_band`, each from its own cold start at the common level, as Dask tasks
when a cluster is given) and merged (:func:`merge`): a band's certificates hold at the
largest level of the bands (``Phi_b`` decreases in ``b``), so the merged state is valid
and depends on the bands only, not on where they ran.
"""

from __future__ import annotations

import time as _time

import numpy as np

from ._blas import blas_threads
from ._branch import Box, branch_and_bound
from ._certificate import _certify_interval, _gap_point, _spot_check, _uncovered
from ._loop import _Loop
from ._rank import reduce_repeated
from ._skew import _beta_of, _scaled
from .ssv import MussvResult, mussv

# below this fraction of the smallest pole modulus, the certified DC point stands for the
# frequencies between it and the intervals proven above (M(jw) = M(0) + O(w))
_DC_BAND = 1e-8
# quasi-Newton iterations of the first (rough) try at each frequency
_ROUGH_ITERS = 15
# split-structure solves start from the scalings of the nearest frequency evaluated (True)
# or, as before, with a rough cold solve then from the previous full solve (False; kept
# for the tests that compare the two)
_NEIGHBOUR_WARM = True
# full-structure solves start from the nearest cold-started one within _ANCHOR in log
# frequency, cold where there is none or where that warm solve fails. Until stop 25 they
# started from the previous full solve: on spacecraft A's challenging loop that chain of
# warm starts drifted into nearly singular scalings (an optimum at infinity in one
# direction of a repeated block): the solves at 72-98 rad/s took 2-6 s and could not
# prove the level at 78-85 rad/s (mu 1.2-1.7 after 800 iterations: 4 branched
# frequencies, 80.43 rad/s alone 37-41 s). A cold solve proves it there in 1-6 s (mu
# 0.945-0.98 at 10 frequencies), and a solve warm started from the previous point's cold
# solve in 0.3-1.6 s (all 9 points of 74.6-89.8 rad/s; 9.4 s against 31.6 s cold)
_ANCHOR = 0.3
# a point skips the split solve when the split solve last tried near it (within _NEAR
# in log frequency) did not prove the level (True), or tries it first everywhere (False,
# as before): where the repeated blocks need their full scalings, each split solve
# runs to convergence for nothing (spacecraft A: 72-105 rad/s)
_SKIP_SPLIT = True
_NEAR = 0.1
# the initial grid evaluated point by point, skipping points already certified (True),
# or evaluated whole before any certification (False, as before)
_SWEEP = True
# relative shifts ``alpha I`` tried on the normalised D scaling of a certificate
_SHIFTS = (0.0, 1e-4, 1e-2, 0.1, 0.3)
# ... only where the unshifted scalings prove less than this width (``_width``, about a
# relative width): on spacecraft A's challenging loop the unshifted interval was the
# widest at all 113 certificates, and the 4 shifts took 9 of the certificates' 17 s
_SHIFT_BELOW = 0.01


def _nearest(keys, w: float, radius: float = np.inf) -> float | None:
    """Return the frequency of ``keys`` nearest ``w`` in log, closer than ``radius``."""
    best, dist = None, radius
    for k in keys:
        d = abs(np.log(max(k, 1e-300) / max(w, 1e-300)))
        if d < dist:
            best, dist = k, d
    return best


def _interval(loop: _Loop, dmat: np.ndarray, gmat: np.ndarray, w0: float):
    """Widest certified interval around ``w0`` from ``(D + alpha I, G)``, ``alpha >= 0``.

    The scalings of the solver can be nearly singular (an optimum at infinity in one
    direction of a repeated block): ``Phi`` is then negative by a hair and the
    Hamiltonian test proves only a tiny interval. ``Phi`` is affine in ``D`` and
    ``M^H E M - E`` is negative where the scaled ``M`` is small, so where the unshifted
    interval is that small (below ``_SHIFT_BELOW``) a few shifted scalings are tried;
    each interval found is proven on its own (the same test), and the widest is kept.
    """
    scale = np.linalg.norm(dmat, 2)
    if not np.isfinite(scale) or scale == 0:
        return (w0, w0)
    dn, gn = dmat / scale, gmat / scale
    best = (w0, w0)
    for alpha in _SHIFTS:
        dd = dn + alpha * np.eye(dn.shape[0])
        lo, hi = _certify_interval(loop, dd, gn, 1.0, w0)
        # (the spot check only shrinks an interval: one no wider than the best so far
        # cannot be kept, and is not checked)
        if hi > lo and _width(lo, hi, w0) > _width(*best, w0):
            lo, hi = _spot_check(loop, dd, gn, 1.0, lo, hi, w0)
        if _width(lo, hi, w0) > _width(*best, w0):
            best = (lo, hi)
        if best[0] == 0.0 and best[1] == np.inf:
            break
        if alpha == 0.0 and _width(*best, w0) >= _SHIFT_BELOW:
            break  # not the tiny interval of nearly singular scalings
    return best


def _covered_dc(gaps: list, dc_ok: bool, band: float) -> list:
    """Drop a gap ``(0, e)`` with ``e <= band`` when ``w = 0`` itself is certified."""
    if dc_ok:
        gaps = [(lo, hi) for lo, hi in gaps if not (lo == 0.0 and hi <= band)]
    return gaps


def _width(lo: float, hi: float, w0: float) -> float:
    if hi <= lo:
        return 0.0
    return np.log1p(hi / max(w0, 1e-300)) - np.log1p(lo / max(w0, 1e-300))


class Sweep:
    """State of the upper-bound sweep at one level, over the frequencies evaluated.

    Parameters
    ----------
    perf : wcgain._Perf
        The LFR on the performance channels.
    beta : float
        The level ``b`` to prove (raised where a frequency needs more).
    tol, gap, maxiter, branch : float, float, int, int
        As in :func:`flexsat.wcgain`.

    Attributes
    ----------
    evals : dict
        ``w -> [(mussv result or None, b(w))]``, best first (None: a branched point).
    intervals : dict
        ``w -> (lo, hi, level)``: the interval certified from ``w``'s scalings.
    points, split_proved, anchors, branched, splits : dict
        Per frequency: time and path (``info["points"]``), whether its split solve
        proved the level, its cold-started full solve, its sub-boxes, its split solve.
    """

    def __init__(self, perf, beta: float, tol: float, gap: float, maxiter: int,
                 branch: int) -> None:
        self.perf, self.nd = perf, perf.nd
        self.beta = float(beta)
        self.tol, self.gap, self.maxiter, self.branch = tol, gap, maxiter, branch
        self.unbounded = False
        self.evals: dict[float, list] = {}
        self.intervals: dict[float, tuple[float, float, float]] = {}
        self.points: dict[float, dict] = {}
        self.split_proved: dict[float, bool] = {}
        self.anchors: dict[float, MussvResult] = {}
        self.branched: dict[float, list[Box]] = {}
        self.splits: dict[float, MussvResult] = {}
        self.prev: dict = {"split": None, "boxes": None, "history": {}}
        self.split_blocks = (None if np.all(perf.sizes == 1) else
                             [[-1, 0]] * perf.nd + [[perf.p, perf.p]])
        self._loops: dict[float, _Loop] = {}
        self.band: tuple[float, float, float] | None = None  # (w_min, w_max, time_s)
        self.time_certify = 0.0  # time (s) of the interval certificates
        self.gap_points: list[float] = []  # frequencies added to close the gaps
        self.rounds = 0  # rounds of gap filling

    def __getstate__(self) -> dict:
        # the scaled loops are a cache (rebuilt on demand), not shipped between processes
        state = dict(self.__dict__)
        state["_loops"] = {}
        return state

    def raise_level(self, bw: float) -> None:
        """Raise the level above ``bw`` (with half the gap to spare) when it is below."""
        if bw > self.beta:
            self.beta = (1.0 + self.gap / 2) * bw

    # -- the level at one frequency ------------------------------------------------------
    def beta_point(self, w: float, mw: np.ndarray, warm, nd: int | None = None,
                   blocks=None, prove: bool = False):
        """``b(w)``: mu solves at increasing b while mu > 1, then the scalings' value.

        ``prove``: only whether the level holds matters (the DC point, certified for a band
        below the first interval): a first solve that proves it with 5 % to spare ends the
        search (its scalings' value, not refined).
        """
        nd = self.nd if nd is None else nd
        blocks = self.perf.blocks if blocks is None else blocks
        tol, maxiter = self.tol, self.maxiter
        b = self.beta
        r = None
        for k in range(40):
            r = mussv(_scaled(mw, nd, b), blocks, tol=tol, maxiter=maxiter, lower=False,
                      warm=warm, atol=0.95 if prove and k == 0 else 0.0, threads=None)
            warm = r
            if prove and k == 0 and r.upper <= 1.0:
                bw = _beta_of(mw, nd, r.D, r.G)
                if bw is not None and bw <= b:
                    return r, bw
            if r.upper <= 1.0:
                break
            b *= max(1.05, min(r.upper ** 2, 10.0))
            if b > 1e12 * max(1.0, self.beta):
                return r, np.inf
        bw = _beta_of(mw, nd, r.D, r.G) if r.upper <= 1.0 else None
        if bw is None:
            return r, b
        # refine at the scalings' own level: the solver may find better scalings there
        for _ in range(3):
            if bw <= 0:
                break
            r2 = mussv(_scaled(mw, nd, bw * (1 + tol)), blocks, tol=tol,
                       maxiter=maxiter, lower=False, warm=r, threads=None)
            if r2.upper > 1.0:
                break
            b2 = _beta_of(mw, nd, r2.D, r2.G)
            if b2 is None or b2 >= bw * (1 - tol):
                break
            r, bw = r2, b2
        return r, bw

    def dc_point(self) -> float:
        """``b(0)`` on the exactly rank-reduced real problem (``robust._rank``).

        ``M(0)`` is real and the block rows of the inertial channels vanish there: the
        scalings of the full-size problem would have to be singular (as in `robstab`),
        and the intervals certified from ``w > 0`` shrink towards 0 without reaching it.
        The repeated real blocks are reduced (Sylvester's determinant identity), the
        performance block kept whole; the performance rows are not touched by the
        reduction, so ``S_b`` commutes with it.
        """
        perf = self.perf
        m0 = perf.resp(0.0)[0].real
        mr, sr = reduce_repeated(m0, perf.all_sizes, keep={len(perf.sizes)})
        real = sr[:-1]
        blocks = [[-int(k), 0] for k in real if k > 0] + [[perf.p, perf.p]]
        r, bw = self.beta_point(0.0, mr.astype(complex), None, nd=int(real.sum()),
                                blocks=blocks, prove=True)
        if np.isfinite(bw):
            self.raise_level(bw)
        return bw

    # -- evaluation of frequencies -------------------------------------------------------
    def evaluate(self, ws) -> None:
        """Certificates at each frequency: ``evals[w]`` = list of ``(result, b(w))``.

        The structure with every repeated block split into independent scalars (a larger
        set: its mu bounds the original's, and its diagonal scalings are valid for it) is
        tried first: its scalings are well conditioned and vary smoothly with frequency,
        so they prove wide intervals. The full-block scalings of the repeated blocks can
        be tighter but tend to an optimum at infinity (one direction of ``D`` orthogonal
        to ``M12(jw)`` at ``w`` only), which proves little beyond the point itself.

        Each solve stops as soon as its bound proves the level (``atol``). The split
        one starts from the split scalings of the nearest frequency evaluated so far (in
        ``log w``; they vary slowly between neighbours), the full one from the nearest
        cold-started full solve.
        """
        ws = [float(w) for w in np.atleast_1d(ws) if float(w) not in self.evals]
        if not ws:
            return
        ms = self.perf.resp(np.array(ws))
        for w, mw in zip(ws, ms, strict=True):
            self.evaluate_point(w, mw)

    def evaluate_point(self, w: float, mw: np.ndarray) -> None:
        t_point = _time.perf_counter()
        try:
            self._evaluate_point(w, mw)
        finally:
            ev = self.evals.get(w)
            self.points[w] = {
                "time_s": _time.perf_counter() - t_point,
                "path": ("branched" if w in self.branched else
                         "split" if ev and ev[0][0] is self.splits.get(w) else "full"),
                "bound": float(ev[0][1]) if ev else float("nan")}

    def _nearest_split(self, w: float):
        """Return the split-structure solve at the evaluated frequency nearest ``w`` (log)."""
        near = _nearest(self.splits, w)
        return None if near is None else self.splits[near]

    def split_solve(self, w: float, mw: np.ndarray, b: float):
        """Split-structure scalings proving ``b`` at ``w``: ``(result, b(w) or None)``."""
        if _NEIGHBOUR_WARM:
            warm = self._nearest_split(w)
            plan = (((_ROUGH_ITERS, None), (self.maxiter, "rough")) if warm is None
                    else ((self.maxiter, warm),))
        else:  # a rough cold solve, then the full one from the previous full solve
            plan = ((_ROUGH_ITERS, None), (self.maxiter, self.prev["split"]))
        r = bw = None
        iters = 0
        for iters, start in plan:
            start = r if isinstance(start, str) else start  # "rough": from the first try
            r = mussv(_scaled(mw, self.nd, b), self.split_blocks, tol=self.tol,
                      maxiter=iters, lower=False, warm=start, atol=0.95, threads=None)
            bw = _beta_of(mw, self.nd, r.D, r.G) if r.upper <= 1.0 else None
            if bw is not None and bw <= b:
                break
        if iters == self.maxiter:
            self.prev["split"] = r
        return r, bw

    def split_hopeless(self, w: float) -> bool:
        """Whether the split solve last tried near ``w`` (within ``_NEAR`` in log) failed."""
        if not _SKIP_SPLIT or w <= 0:
            return False
        near = _nearest(self.split_proved, w, _NEAR)
        return near is not None and not self.split_proved[near]

    def full_solve(self, w: float, mw: np.ndarray, b: float):
        """Full-structure scalings at level ``b``: ``(result, b(w) or None)``.

        Warm started from the nearest cold-started full solve within ``_ANCHOR`` (log
        frequency), never from a warm-started one; cold where there is none, or where
        the warm solve does not prove the level (that cold solve is then an anchor).
        """
        def solve(warm):
            r = mussv(_scaled(mw, self.nd, b), self.perf.blocks, tol=self.tol,
                      maxiter=self.maxiter, lower=False, warm=warm, atol=0.95,
                      threads=None)
            return r, (_beta_of(mw, self.nd, r.D, r.G) if r.upper <= 1.0 else None)

        near = _nearest(self.anchors, w, _ANCHOR)
        if near is not None:
            r, bw = solve(self.anchors[near])
            if bw is not None and bw <= b:
                return r, bw
        r, bw = solve(None)
        self.anchors[w] = r
        return r, bw

    def _evaluate_point(self, w: float, mw: np.ndarray) -> None:
        b = self.beta
        cands = []
        if self.split_blocks is not None and not self.split_hopeless(w):
            r, bw = self.split_solve(w, mw, b)
            self.splits[w] = r
            self.split_proved[w] = bw is not None and bw <= b
            if bw is not None:
                cands.append((r, bw))
        if not cands or cands[0][1] > b:
            r, bw = self.full_solve(w, mw, b)
            leaves = (self.branch_point(w, mw, r, b)
                      if (bw is None or bw > b) and self.branch > 0 else [])
            if leaves is None:  # a sub-box centre is unstable: no finite bound
                self.unbounded = True
                self.evals[w] = [(r, np.inf)]
                return
            if leaves:
                self.branched[w] = leaves
                bmax = max(lf.beta for lf in leaves)
                self.raise_level(bmax)
                self.evals[w] = sorted(cands + [(None, bmax)], key=lambda c: c[1])
                return
            if bw is None or bw > b:
                r, bw = self.beta_point(w, mw, r)
                if not np.isfinite(bw):
                    self.unbounded = True
                else:
                    self.raise_level(bw)
            cands.append((r, bw))
        self.evals[w] = sorted(cands, key=lambda c: c[1])

    # -- branch and bound ----------------------------------------------------------------
    def branch_point(self, w: float, mw: np.ndarray, r0, b: float) -> list[Box] | None:
        """Sub-boxes proving ``b`` at ``w``; ``[]`` when ``branch`` of them do not.

        A partition that proves the level starts the next frequency's; one that does not
        is dropped (the point then gets the whole box's own level, as without branching:
        the own levels of the sub-boxes, from scalings optimised at ``b``, can be far
        worse, and raising the level to them spoils every later point).
        """
        leaves = branch_and_bound(self.perf, w, mw, r0, b, self.branch, self.tol,
                                  self.maxiter, start=self.prev["boxes"],
                                  history=self.prev["history"])
        if leaves is not None and any(lf.beta is None or lf.beta > b for lf in leaves):
            leaves = []
        self.prev["boxes"] = leaves or None
        return leaves

    def branch_interval(self, w: float, beta: float) -> tuple[float, float]:
        """Frequencies around ``w`` where every sub-box's scalings prove ``beta``."""
        lo, hi = 0.0, np.inf
        for lf in self.branched[w]:
            if not (lf.beta is not None and np.isfinite(lf.beta) and lf.beta < beta):
                return (w, w)
            lo2, hi2 = _interval(lf.perf.scaled_loop(beta), lf.result.D, lf.result.G, w)
            lo, hi = max(lo, lo2), min(hi, hi2)
            if hi <= lo:
                return (w, w)
        return (lo, hi)

    # -- certification of frequency intervals --------------------------------------------
    def certify(self, w: float) -> None:
        """Certify the widest interval around ``w`` its scalings prove at today's level.

        An interval certified at a lower level stays valid at a higher one (``Phi``
        decreases in ``b``).
        """
        t0 = _time.perf_counter()
        beta = self.beta
        if beta not in self._loops:
            self._loops[beta] = self.perf.scaled_loop(beta)
        lo = hi = w
        for r, bw in self.evals[w]:
            if np.isfinite(bw) and bw < beta:
                lo2, hi2 = (self.branch_interval(w, beta) if r is None else
                            _interval(self._loops[beta], r.D, r.G, w))
                if _width(lo2, hi2, w) > _width(lo, hi, w):
                    lo, hi = lo2, hi2
        self.intervals[w] = (lo, hi, beta)
        self.time_certify += _time.perf_counter() - t0

    def covered(self, w: float) -> bool:
        return any(lo < w < hi for lo, hi, _ in self.intervals.values())

    def sweep(self, grid) -> None:
        """Evaluate ``grid`` in increasing frequency, certifying each point at once.

        A point inside an interval already certified is skipped (its neighbour's scalings
        prove it; many grid points are pole frequencies close together).
        """
        if not _SWEEP:
            self.evaluate(grid)
            return
        for w in np.sort(np.asarray(grid, dtype=float)):
            if self.covered(float(w)):
                continue
            self.evaluate([w])
            if float(w) in self.evals and not self.unbounded:
                self.certify(float(w))

    def gaps(self, b_dc: float, dc_band: float) -> list:
        """Frequency gaps no certified interval covers (the DC band counted if proven)."""
        return _covered_dc(_uncovered([(lo, hi) for lo, hi, _ in self.intervals.values()]),
                           b_dc < self.beta, dc_band)

    def close_gaps(self, b_dc: float, dc_band: float, max_points: int,
                   segment: tuple[float, float] = (0.0, np.inf)) -> int:
        """Certify every point, then add points in the gaps until none is left.

        Only the gaps inside ``segment`` count (a band's share of ``[0, inf]``). At most
        ``max_points`` frequencies are added, in at most 61 rounds; returns the number of
        rounds.
        """
        rounds = 0
        n0 = len(self.evals)
        a, b = segment
        while not self.unbounded:
            for w in sorted(self.evals):
                if w in self.intervals and self.intervals[w][1] > self.intervals[w][0]:
                    continue  # certified at a lower level: still valid
                if self.covered(w):
                    continue
                self.certify(w)
            gaps = [(max(lo, a), min(hi, b)) for lo, hi in self.gaps(b_dc, dc_band)
                    if min(hi, b) > max(lo, a)]
            if not gaps or len(self.evals) >= n0 + max_points or rounds > 60:
                break
            rounds += 1
            new = [_gap_point(lo, hi) for lo, hi in gaps]
            new = new[: max(1, n0 + max_points - len(self.evals))]
            new = [w for w in new if float(w) not in self.evals]
            if not new:
                break
            self.gap_points.extend(float(w) for w in new)
            self.evaluate(np.array(new))
        self.rounds += rounds
        return rounds


def bands(grid: np.ndarray, count: int) -> list[tuple[np.ndarray, tuple[float, float]]]:
    """Split the sorted ``grid`` into ``count`` contiguous bands of equal size (at most).

    Returns ``(points, segment)`` per band: the band's grid points and its share of
    ``[0, inf]`` (bounded by the geometric means of the neighbouring bands' end points),
    where it closes the gaps between its certificates.
    """
    grid = np.sort(np.asarray(grid, dtype=float))
    count = max(1, min(int(count), grid.size))
    parts = [b for b in np.array_split(grid, count) if b.size]
    cuts = ([0.0] + [float(np.sqrt(p[-1] * q[0])) for p, q in zip(parts[:-1], parts[1:],
                                                                  strict=True)] + [np.inf])
    return [(p, (cuts[k], cuts[k + 1])) for k, p in enumerate(parts)]


def sweep_band(perf, grid: np.ndarray, beta: float, tol: float, gap: float, maxiter: int,
               branch: int, gaps: tuple | None = None, threads: int | None = None) -> Sweep:
    """Sweep one band from a cold start at level ``beta`` (a Dask task): its state.

    ``gaps``: ``(b_dc, dc_band, max_points, segment)``, then the gaps inside ``segment``
    are closed as well (:meth:`Sweep.close_gaps`); ``threads``: BLAS threads (None: as
    set).
    """
    t0 = _time.perf_counter()
    sweep = Sweep(perf, beta, tol, gap, maxiter, branch)
    with blas_threads(threads):
        sweep.sweep(grid)
        if gaps is not None:
            sweep.close_gaps(*gaps)
    sweep.band = (float(np.min(grid)), float(np.max(grid)), _time.perf_counter() - t0)
    return sweep


def merge(main: Sweep, parts: list[Sweep]) -> Sweep:
    """Merge the bands' states into ``main`` (in band order); returns ``main``.

    The level is the largest of them (each band's intervals stay valid there); the
    warm-start state of the gap filling that follows is the last band's.
    """
    for part in parts:
        main.beta = max(main.beta, part.beta)
        main.unbounded = main.unbounded or part.unbounded
        for name in ("evals", "intervals", "points", "split_proved", "anchors", "branched",
                     "splits"):
            getattr(main, name).update(getattr(part, name))
        main.prev = part.prev
        main.time_certify += part.time_certify
        main.gap_points.extend(part.gap_points)
        main.rounds += part.rounds
    return main
