"""Worst-case H-infinity gain of an LFR over the real parameter box (robust performance).

For ``M`` with inputs ``[w_Delta; w_p]`` and outputs ``[z_Delta; z_p]`` closed by
``w_Delta = Delta z_Delta``, ``Delta = blkdiag(delta_i I_ri)``, ``|delta_i| <= 1``, the
worst-case gain is ``gamma_wc = sup_Delta ||F_u(M, Delta)||_inf``.

* Upper bound (main loop theorem, Packard and Doyle 1993, Thm. 9.1; Zhou, Doyle, Glover
  1996 Thm. 11.9): with ``S_b = blkdiag(I, I / b)`` on the outputs, ``gamma_wc <= b`` when
  ``M`` is stable and ``mu(S_b M(jw)) < 1`` on ``[0, inf]`` for the structure
  ``blkdiag(Delta, Delta_p)``, ``Delta_p`` a full complex performance block (the padded,
  square ``p x p`` block with ``p = max(dim z_p, dim w_p)``: zero rows or columns do not
  change mu). The Fan-Tits-Doyle (1991) scalings ``D, G`` of :func:`flexsat.mussv` make
  ``Phi_b(M) = M^H S_b D S_b M + j (G M - M^H G) - D < 0``; ``G`` vanishes on the
  performance block, so ``Phi_b = X + Y / b^2`` with ``Y = M_p^H d_p M_p >= 0`` and the
  smallest ``b`` these scalings certify at ``w`` is the generalised eigenvalue
  ``b(w)^2 = lambda_max(Y, -X)`` (a skewed-mu value in the sense of Fan and Tits 1992 and
  Ferreres 1999, ch. 5). A scaling that certifies ``b`` certifies every ``b' > b``
  (``Phi`` decreases with ``b``), so each one is extended to a frequency interval by the
  Hamiltonian test of :func:`flexsat.robstab` (KYP lemma on ``Phi``) at the final level,
  and gaps are filled with new points until ``[0, inf]`` is covered.
* Lower bound: the H-infinity norm of ``F_u(M, Delta)`` for a ``delta`` in the box,
  maximised by projected quasi-Newton steps (L-BFGS-B) on the norm with its peak gradient
  ``d gamma / d delta_i = Re(u^H M21 (I - Delta M11)^-1 E_i (I - M11 Delta)^-1 M12 v)``
  from seeded vertex starts, gradient-sign vertices, and the perturbation of the mu lower
  bound (power iteration) at the critical frequency. Inside a search the objective is the
  largest local maximum of ``sigma_max`` found from the poles and the peaks met so far
  (no Hamiltonian test: a lower bound of the norm, equal to it where the global peak is
  among them); the start and end of each search are certified. The returned ``delta`` is
  verified:
  the norm is recomputed on the system closed with it (by ``substitute_normalized`` when
  the system offers it). A ``delta`` of the box that destabilises gives ``inf``.

With ``branch > 0``, a frequency whose whole-box scalings do not prove the level is
bounded by branch and bound on the parameter box (:mod:`flexsat.robust._branch`; Newlin,
Young 1997): the largest bound over sub-boxes that cover the box, each on its recentred
LFR, certified on the intersection of the sub-boxes' frequency intervals.

The upper bound is certified at a level set from the lower bound (``(1 + gap) lower``),
which needs only ``mu <= 1`` at each frequency (early-stopped solver) instead of the
bisection of every point; where that fails, the point's own level ``b(w)`` is computed
(a few mu solves: ``b <- b mu(S_b M)`` while above 1, then the exact value of the
scalings) and the level raised to it.
"""

from __future__ import annotations

from contextlib import ExitStack, nullcontext
from dataclasses import dataclass, field
from typing import Any

import control
import numpy as np
import scipy.linalg as sla
from scipy.optimize import minimize

from flexsat.lti.norms import hinfnorm, hinfnorm_matrices

from ._analysis import _physical
from ._blas import blas_threads
from ._branch import recentred_matrices
from ._loop import _Loop
from ._skew import _scaled
from ._wcsweep import _DC_BAND, Sweep, merge, sweep_band
from ._wcsweep import bands as _bands
from .robstab import _unpack
from .ssv import mussv

__all__ = ["GainCurve", "WcgainResult", "wcgain"]


@dataclass
class GainCurve:
    """Worst-case gain bounds over frequency.

    ``upper[k]`` bounds the worst gain at ``omega[k]`` (from the scalings found there;
    tight near the peak only), ``lower[k]`` is ``sigma_max`` of the worst-case system.
    """

    omega: np.ndarray
    upper: np.ndarray
    lower: np.ndarray


@dataclass
class WcgainResult:
    """Result of :func:`wcgain`.

    Attributes
    ----------
    lower : float
        Gain of the verified worst-case system (``inf`` when a ``delta`` of the box
        destabilises it).
    upper : float
        Certified upper bound of the worst-case gain over the box (``inf`` when none).
    worst_case : dict
        Normalised parameter values ``{name: delta}`` of the worst case found.
    worst_case_physical : dict or None
        The same in physical units, when the system gives them.
    critical_frequency : float
        Peak frequency (rad/s) of the worst-case system's gain.
    nominal : float
        H-infinity norm of the nominal system.
    curves : GainCurve
        Bounds over frequency, for plotting.
    certified : bool
        True when the certified intervals cover ``[0, inf]`` (``upper`` is proven).
    certified_intervals : list of tuple
        Frequency intervals on which ``gain <= upper`` is proven.
    message : str
        Summary in words.
    info : dict
        Solver details; ``verified_gain`` is the norm recomputed on the substituted system;
        ``points`` gives, per frequency evaluated, its time (s), how its level was proven
        (``"split"``: scalings of the structure with the repeated blocks split,
        ``"full"``: of the structure itself, ``"branched"``: sub-boxes) and its bound;
        ``intervals`` the interval certified from each (where the time goes, and why);
        ``split_solves`` the number of split-structure solves tried,
        ``cold_full_solves`` of full-structure ones started cold; ``bands`` the
        ``(w_min, w_max, time_s)`` of each band of the initial grid (``bands=``),
        ``time_bands_s`` the wall time of the bands, ``time_certify_s`` the time of the
        interval certificates (summed over the bands), ``gap_points`` the frequencies
        added to close the gaps between certificates.
    """

    lower: float
    upper: float
    worst_case: dict
    worst_case_physical: dict | None
    critical_frequency: float
    nominal: float
    curves: GainCurve
    certified: bool
    certified_intervals: list
    message: str
    info: dict = field(default_factory=dict)

    @property
    def bounds(self) -> tuple[float, float]:
        """``(lower, upper)``."""
        return (self.lower, self.upper)


# ---------------------------------------------------------------------------------------
def _select(m: control.StateSpace, nd: int, which, names: list[str], kind: str) -> list[int]:
    """Return the indices of the performance channels among the non-Delta ones."""
    free = list(range(nd, len(names)))
    if which is None:
        if not free:
            raise ValueError(f"system: no performance {kind} (every channel is a Delta one)")
        return free
    if isinstance(which, str | int):
        which = [which]
    out = []
    for item in which:
        if isinstance(item, str):
            if item not in names[nd:]:
                raise ValueError(f"{kind}: {item!r} is not a performance {kind[:-1]} "
                                 f"(known: {names[nd:]})")
            out.append(names.index(item, nd))
        elif isinstance(item, int | np.integer) and not isinstance(item, bool):
            if not 0 <= item < len(free):
                raise ValueError(f"{kind}: index {item} outside the {len(free)} performance "
                                 f"{kind}")
            out.append(free[int(item)])
        else:
            raise TypeError(f"{kind}: expected names or indices, got {item!r}")
    if not out or len(set(out)) != len(out):
        raise ValueError(f"{kind}: expected a non-empty list of distinct channels")
    return out


class _Perf:
    """The LFR restricted to the performance channels, padded to a square full block."""

    def __init__(self, m: control.StateSpace, sizes: np.ndarray, rows: list[int],
                 cols: list[int]):
        nd = int(sizes.sum())
        a = np.asarray(m.A, dtype=float)
        b = np.asarray(m.B, dtype=float)[:, list(range(nd)) + cols]
        c = np.asarray(m.C, dtype=float)[list(range(nd)) + rows, :]
        d = np.asarray(m.D, dtype=float)[np.ix_(list(range(nd)) + rows,
                                                list(range(nd)) + cols)]
        self.nd, self.nz, self.nw = nd, len(rows), len(cols)
        self.p = max(self.nz, self.nw)
        self.a, self.b, self.c, self.d = a, b, c, d
        self.sizes = sizes
        self.rep = np.repeat(np.arange(len(sizes)), sizes)
        n = nd + self.p
        self.n = n
        bp = np.zeros((a.shape[0], n))
        bp[:, :nd + self.nw] = b
        cp = np.zeros((n, a.shape[0]))
        cp[:nd + self.nz] = c
        dp = np.zeros((n, n))
        dp[:nd + self.nz, :nd + self.nw] = d
        self.padded = (a, bp, cp, dp)
        self.all_sizes = np.append(sizes, self.p)
        self.loop = _Loop(control.ss(a, bp, cp, dp), self.all_sizes)
        self.blocks = [[-int(r), 0] for r in sizes] + [[self.p, self.p]]

    def recentred(self, centre: np.ndarray, radius: np.ndarray) -> _Perf | None:
        """Return the LFR of the sub-box ``delta = centre + radius delta'`` (:mod:`._branch`).

        None when the sub-box centre is ill-posed or its system unstable (then the box is
        not robustly stable and no finite bound exists).
        """
        mats = recentred_matrices(self.a, self.b, self.c, self.d, self.rep, centre, radius)
        if mats is None:
            return None
        a, b, c, d = mats
        if a.size and np.max(np.linalg.eigvals(a).real) >= 0:
            return None
        nd = self.nd
        return _Perf(control.ss(a, b, c, d), self.sizes, list(range(nd, nd + self.nz)),
                     list(range(nd, nd + self.nw)))

    def scaled_loop(self, beta: float) -> _Loop:
        """Return the loop of ``S_beta M`` (performance rows divided by ``beta``)."""
        a, bp, cp, dp = self.padded
        cp, dp = cp.copy(), dp.copy()
        cp[self.nd:] /= beta
        dp[self.nd:] /= beta
        return _Loop(control.ss(a, bp, cp, dp), self.all_sizes)

    def resp(self, omega) -> np.ndarray:
        """Return the padded ``M(j omega)``, shape ``(nw, n, n)``."""
        return self.loop.freqresp(np.atleast_1d(np.asarray(omega, dtype=float)))

    def closed(self, delta: np.ndarray) -> control.StateSpace | None:
        """``F_u(M, Delta)`` as a state-space system (None if ill-posed)."""
        mats = self.closed_matrices(delta)
        return None if mats is None else control.ss(*mats)

    def closed_matrices(self, delta: np.ndarray):
        """Return ``(A, B, C, D)`` of ``F_u(M, Delta)`` (None if ill-posed)."""
        nd = self.nd
        dv = delta[self.rep]
        a, b, c, d = self.a, self.b, self.c, self.d
        d11 = d[:nd, :nd]
        lhs = np.eye(nd) - d11 * dv[None, :]
        try:
            lu = sla.lu_factor(lhs, check_finite=False)
        except (ValueError, sla.LinAlgError):
            return None
        if nd and np.min(np.abs(np.diag(lu[0]))) < 1e-13 * max(1.0, np.abs(lhs).max()):
            return None
        # w = Delta z, z = (I - D11 Delta)^-1 (C1 x + D12 u)
        lc = sla.lu_solve(lu, c[:nd], check_finite=False)
        ld = sla.lu_solve(lu, d[:nd, nd:], check_finite=False)
        b1d = b[:, :nd] * dv[None, :]
        d21d = d[nd:, :nd] * dv[None, :]
        return (a + b1d @ lc, b[:, nd:] + b1d @ ld, c[nd:] + d21d @ lc,
                d[nd:, nd:] + d21d @ ld)

    def gain(self, delta: np.ndarray, tol: float = 1e-7, *, certify: bool = True,
             hint=None):
        """``(gamma, omega_peak, gradient)`` of ``||F_u(M, Delta)||_inf`` (peak gradient).

        ``certify`` False: the largest local maximum of ``sigma_max`` found from the
        poles, a log grid and the frequencies ``hint`` (no Hamiltonian test): a lower
        bound of the norm, equal to it whenever the global peak is among those found (the
        local searches' objective; their end points are certified).
        """
        mats = self.closed_matrices(delta)
        if mats is None:
            return np.inf, np.inf, None
        if not all(np.all(np.isfinite(x)) for x in mats):
            # (not an unstable loop: a norm of NaNs would read as one)
            raise ValueError(f"system: the loop closed at delta = {np.round(delta, 6)} has "
                             "non-finite entries (M too large or badly scaled)")
        hn = hinfnorm_matrices(*mats, tol, omega_hint=hint, certify=certify)
        if not np.isfinite(hn.gamma):  # unstable (its own eigenvalues, no second solve)
            return np.inf, np.nan, None
        wp = float(hn.omega)
        if not hn.u:
            return float(hn.gamma), wp, np.zeros(len(self.sizes))
        mw = self.resp(wp)[0] if np.isfinite(wp) else self.padded[3].astype(complex)
        nd = self.nd
        m11 = mw[:nd, :nd]
        m12 = mw[:nd, nd:nd + self.nw]
        m21 = mw[nd:nd + self.nz, :nd]
        dv = delta[self.rep].astype(complex)
        u, v = hn.u[0], hn.v[0]
        left = np.eye(nd) - dv[:, None] * m11  # I - Delta M11
        right = np.eye(nd) - m11 * dv[None, :]  # I - M11 Delta
        arow = np.linalg.solve(left.T, (u.conj() @ m21))  # u^H M21 (I - Delta M11)^-1
        bcol = np.linalg.solve(right, m12 @ v)
        per = (arow * bcol).real
        grad = np.bincount(self.rep, weights=per, minlength=len(self.sizes))
        return float(hn.gamma), wp, grad


# ---------------------------------------------------------------------------------------
def wcgain(system: Any, *, omega: np.ndarray | None = None, inputs=None, outputs=None,
           tol: float = 1e-3, gap: float = 0.03, seed: int = 0, restarts: int = 6,
           npts: int = 60, max_points: int = 300, maxiter: int = 800,
           threads: int | None = 1, branch: int = 0, workers: int | None = None,
           client: Any = None, scheduler: str | None = None, bands: int = 1) -> WcgainResult:
    """Worst-case H-infinity gain of an uncertain system over its parameter box.

    Parameters
    ----------
    system : tuple or object
        ``(M, blocks)`` with ``M`` a ``control.StateSpace`` whose first ``sum(r_i)``
        inputs/outputs are the Delta channels (``blocks``: ``(name, r_i)`` repeated real
        scalars normalised to ``[-1, 1]``) and the others the performance channels; or an
        object with ``lft_form()`` (e.g. ``flexsat.uncertain.UncertainSystem``).
    omega : array_like, optional
        Frequencies (rad/s) of the initial grid (default: logarithmic grid and the pole
        frequencies). The intervals between them are certified and gaps refined.
    inputs, outputs : list of str or int, optional
        Performance channels (names of ``M``'s signals, or indices among the non-Delta
        channels); default all of them.
    tol : float
        Relative accuracy of the mu upper bounds (and of ``b(w)``).
    gap : float
        Relative gap between the bounds the certification aims at: the upper bound is
        first tried at ``(1 + gap) * lower``.
    seed : int
        Seed of ``numpy.random.default_rng`` for the random vertex starts.
    restarts : int
        Random vertex starts of the worst-case search.
    npts : int
        Size of the initial logarithmic grid.
    max_points : int
        Cap on frequencies added to close the gaps between certified intervals.
    maxiter : int
        Upper-bound solver iterations per frequency.
    threads : int or None
        OpenBLAS threads during the computation.
    branch : int
        Largest number of sub-boxes per frequency of the branch and bound on the parameter
        box (0: none). Where the scalings of the whole box do not prove the level, the
        box is split (the parameter the bound is most sensitive to, in halves) and each
        sub-box bounded on its own recentred LFR until the level is proven or ``branch``
        sub-boxes are reached; the bound there is the largest of the sub-boxes' (Newlin,
        Young 1997). Where ``branch`` sub-boxes do not prove the level, the point gets the
        whole box's own level as without branching (never looser). One mu solve per
        sub-box and a few rough ones per split.
    workers : int, optional
        Run the lower bound's local searches (one per start) on an embedded local Dask
        cluster of this many one-thread workers (``flexsat.tuning._parallel``), made for
        the main search and closed before the upper bound. The result does not depend on
        where the searches run: it is the serial one.
    client : dask.distributed.Client, optional
        Run them (and the second, shorter search) on this existing cluster instead.
    scheduler : str, optional
        Address of an existing Dask scheduler, connected for the main search.
    bands : int
        Contiguous frequency bands of the initial grid (equal numbers of points), each
        swept on its own from a cold start at the common level, closing the gaps between
        its certificates in its share of the frequency axis (``max_points`` per band),
        then merged (a certificate at one band's level holds at the largest level of the
        bands) and what is left closed in this process. With ``workers`` / ``client`` /
        ``scheduler`` the bands run as tasks of the cluster, nearest the worst case's
        peak first, and the cluster stays open until they are done. The result depends
        on ``bands``, not on where the bands run; 1: one sweep (the default).

    Returns
    -------
    WcgainResult
        Bounds, verified worst case, critical frequency, curves over frequency.

    Raises
    ------
    TypeError, ValueError
        If ``system``, ``omega`` or the channels are malformed, or ``workers`` /
        ``client`` / ``scheduler`` are (an unreachable scheduler included: after the
        nominal norm, before any long computation).

    Notes
    -----
    References: Packard, Doyle, Automatica 29(1), 1993; Fan, Tits, Doyle, IEEE TAC 36(1),
    1991; Ferreres, *A practical approach to robustness analysis with aeronautical
    applications*, Kluwer 1999, ch. 5 (skewed mu, worst-case performance).
    """
    m, names, sizes, source = _unpack(system)
    nd = int(sizes.sum())
    rows = _select(m, nd, outputs, list(m.output_labels), "outputs")
    cols = _select(m, nd, inputs, list(m.input_labels), "inputs")
    if omega is not None:
        omega = np.asarray(omega, dtype=float).ravel()
        if omega.size == 0 or np.any(~np.isfinite(omega)) or np.any(omega < 0):
            raise ValueError("omega: expected finite non-negative frequencies")
    if not (0 < tol < 0.1):
        raise ValueError(f"tol: must lie in (0, 0.1), got {tol}")
    if not (0 < gap < 1):
        raise ValueError(f"gap: must lie in (0, 1), got {gap}")
    for label, val in (("restarts", restarts), ("npts", npts), ("max_points", max_points),
                       ("maxiter", maxiter), ("branch", branch), ("bands", bands)):
        if isinstance(val, bool) or not isinstance(val, int | np.integer) or val < 0:
            raise ValueError(f"{label}: expected a non-negative integer, got {val!r}")
    if bands < 1:
        raise ValueError(f"bands: expected a positive integer, got {bands!r}")
    from flexsat.tuning._parallel import check_parallel, engine

    check_parallel(workers, client, scheduler)

    def first_engine():
        # the first (main) lower-bound search's engine: the given client, else one made
        # for that search alone and closed after it (an idle cluster in this process
        # slowed the upper bound that follows by 4 %); the second search, short, then
        # runs serially unless a client was given
        return nullcontext(client) if client is not None else engine(workers, scheduler)

    with blas_threads(threads):
        return _wcgain(_Perf(m, sizes, rows, cols), names, source, omega, tol, gap,
                       seed, restarts, npts, max_points, maxiter, branch, client,
                       first_engine, bands)


def _grid(perf: _Perf, omega, npts: int) -> np.ndarray:
    poles = np.linalg.eigvals(perf.a) if perf.a.size else np.zeros(0)
    wn = np.abs(poles[np.abs(poles) > 0])
    if omega is not None:
        grid = omega
    else:
        lo = 0.1 * (wn.min() if wn.size else 1.0)
        hi = 10 * (wn.max() if wn.size else 1.0)
        grid = np.concatenate([np.logspace(np.log10(lo), np.log10(hi), max(npts, 2)), wn,
                               np.abs(poles.imag)])
    grid = np.unique(np.round(grid[grid > 0], 14))
    return grid if grid.size else np.array([1.0])


def _search_one(perf: _Perf, d0: np.ndarray, tol_h: float, maxiter: int = 30,
                threads: int | None = None):
    """One local search of the norm over the box from ``d0`` (a Dask task or a call).

    Returns ``(gamma, delta, omega, unstable)``: the best of the start and the search's
    end; ``unstable`` when a ``delta`` met destabilises the system (``gamma`` is then
    ``inf`` and ``delta`` that point). ``threads``: BLAS threads (None: as set).
    """
    n = len(perf.sizes)
    d0 = np.clip(np.asarray(d0, dtype=float), -1, 1)
    memo: dict = {}
    # candidate frequencies of the uncertified evaluations: the start's certified peak
    # (the first one found when that peak is at infinity), then the last one found
    peaks: list[float] = []

    def fun(d):
        key = d.tobytes()
        if key not in memo:
            memo.clear()
            # (uncertified: the local maxima from the poles and the peaks met so far;
            # the Hamiltonian test, 40 % of an evaluation at 106 states, only at the end)
            memo[key] = perf.gain(d, tol_h, certify=False, hint=peaks)
            w = memo[key][1]
            if np.isfinite(w) and len(peaks) > 1:
                peaks[1] = w
            elif np.isfinite(w):
                peaks.append(w)
        g, _, grad = memo[key]
        if not np.isfinite(g):
            raise _Unstable(d.copy())
        return -g, -grad

    with blas_threads(threads):
        try:
            g0, w0, _ = perf.gain(d0, tol_h)
            if not np.isfinite(g0):
                return np.inf, d0, w0, True
            if np.isfinite(w0):
                peaks.append(w0)
            # (maxfun: a start whose line searches stall on the switching peaks, e.g.
            # 239 evaluations for 30 iterations at 1.8175 on spacecraft A's loop where
            # the best start needs 31, stops at 3 evaluations per iteration allowed)
            res = minimize(fun, d0, jac=True, method="L-BFGS-B", bounds=[(-1, 1)] * n,
                           options={"maxiter": maxiter, "maxfun": 3 * maxiter,
                                    "ftol": 1e-10, "gtol": 1e-10})
            d = np.clip(res.x, -1, 1)
        except _Unstable as exc:
            return np.inf, exc.delta, np.nan, True
        g, w, _ = perf.gain(d, tol_h)
    if not np.isfinite(g):
        return np.inf, d, w, True
    return (g, d, w, False) if g > g0 else (g0, d0, w0, False)


def _search(perf: _Perf, starts: list[np.ndarray], tol_h: float, maxiter: int = 30,
            client=None):
    """Maximise the norm over the box from each start; ``(gamma, delta, omega)`` best.

    The starts are independent: with a Dask ``client`` they run as its tasks, and the
    outcome is the serial one (the best in the order of the starts, ties to the first;
    the first destabilising start in that order if any).
    """
    best = (-1.0, np.zeros(len(perf.sizes)), np.nan)
    if client is None:
        outs = (_search_one(perf, d0, tol_h, maxiter) for d0 in starts)
    else:
        from flexsat.tuning._parallel import map_ordered

        outs = map_ordered(_search_one, [(perf, d0, tol_h, maxiter, 1) for d0 in starts],
                           client=client)
    for g, d, w, unstable in outs:
        if unstable:
            return np.inf, d, w
        if g > best[0]:
            best = (g, d, w)
    return best


class _Unstable(Exception):
    def __init__(self, delta):
        super().__init__("destabilising delta")
        self.delta = delta


def _vertex_starts(perf: _Perf, rng, restarts: int, tol_h: float) -> list[np.ndarray]:
    n = len(perf.sizes)
    starts = [np.zeros(n)]
    # gradient-sign vertex ascent from the nominal system (a few rounds)
    d = np.zeros(n)
    for _ in range(4):
        g, _, grad = perf.gain(d, tol_h)
        if grad is None or not np.isfinite(g):
            break
        dn = np.sign(grad) + (grad == 0)
        if np.array_equal(dn, d):
            break
        d = dn
        starts.append(d.copy())
    starts += [np.sign(rng.standard_normal(n)) for _ in range(restarts)]
    if n <= 8:
        starts += [s * np.eye(n)[i] for i in range(n) for s in (-1.0, 1.0)]
    return starts


def _mu_start(perf: _Perf, w: float, beta: float, seed: int) -> np.ndarray | None:
    """Return the real part of the mu lower-bound perturbation of ``S_beta M(jw)``, in the box."""
    if not np.isfinite(w) or not np.isfinite(beta) or beta <= 0:
        return None
    mw = _scaled(perf.resp(w)[0], perf.nd, beta)
    res = mussv(mw, perf.blocks, upper=False, seed=seed, restarts=2, threads=None)
    if res.delta is None or res.lower <= 0:
        return None
    diag = np.real(np.diag(res.delta))[:perf.nd]
    first = np.concatenate([[0], np.cumsum(perf.sizes)[:-1]])
    d = diag[first]
    big = np.max(np.abs(d))
    return None if big == 0 else np.clip(d / big, -1, 1)


def _wcgain(perf: _Perf, names, source, omega, tol, gap, seed, restarts, npts, max_points,
            maxiter, branch=0, client=None, first_engine=None,
            nbands: int = 1) -> WcgainResult:
    import time as _time

    t0 = _time.perf_counter()
    n_par = len(perf.sizes)
    tol_h = 1e-7
    nominal, w_nom, _ = perf.gain(np.zeros(n_par), tol_h)
    zero = dict.fromkeys(names, 0.0)
    if not np.isfinite(nominal):
        curve = GainCurve(np.zeros(0), np.zeros(0), np.zeros(0))
        return WcgainResult(np.inf, np.inf, zero, _physical(source, zero), float(w_nom),
                            np.inf, curve, True, [], "nominal system is unstable: gain inf")
    rng = np.random.default_rng(seed)
    starts = _vertex_starts(perf, rng, restarts, tol_h)
    with ExitStack() as stack:
        first = stack.enter_context(first_engine() if first_engine is not None else
                                    nullcontext(client))
        lower, delta, w_crit = _search(perf, starts, tol_h, client=first)
        if nbands == 1:  # the engine serves the bands too, else it is closed here
            stack.close()
            first = client
        return _upper(perf, names=names, source=source, omega=omega, tol=tol, gap=gap,
                      seed=seed, npts=npts, max_points=max_points, maxiter=maxiter,
                      branch=branch, client=client, nbands=nbands, sweeper=first,
                      stack=stack, t0=t0, nominal=nominal, lower=lower, delta=delta,
                      w_crit=w_crit, tol_h=tol_h)


def _upper(perf: _Perf, *, names, source, omega, tol, gap, seed, npts, max_points, maxiter,
           branch, client, nbands, sweeper, stack, t0, nominal, lower, delta, w_crit,
           tol_h) -> WcgainResult:
    """Bound the gain from above, search again from below and build the result.

    ``sweeper``: the Dask client the bands run on (None: in this process); ``stack``
    holds the engine of the lower bound's search, closed once the bands are done.
    """
    import time as _time

    t_low = _time.perf_counter()
    if not np.isfinite(lower):  # a delta of the box destabilises: nothing to bound
        normalized = {nm: float(v) for nm, v in zip(names, delta, strict=True)}
        curve = GainCurve(np.zeros(0), np.zeros(0), np.zeros(0))
        return WcgainResult(
            np.inf, np.inf, normalized, _physical(source, normalized), float(w_crit),
            float(nominal), curve, True, [],
            f"worst-case gain infinite (nominal {nominal:.6g}): a parameter set of the box "
            "destabilises the system (worst_case)",
            info={"verified_abscissa": _abscissa(perf, delta), "time_lower_s": t_low - t0,
                  "time_s": _time.perf_counter() - t0})
    grid = _grid(perf, omega, npts)
    if np.isfinite(w_crit) and w_crit > 0:
        grid = np.union1d(grid, [w_crit])
    opts = (tol, gap, maxiter, branch)
    main = Sweep(perf, max((1.0 + gap) * lower, 1e-300), *opts)
    poles = np.abs(np.linalg.eigvals(perf.a)) if perf.a.size else np.zeros(0)
    dc_band = _DC_BAND * float(np.min(poles[poles > 0], initial=1.0))
    b_dc = main.dc_point()
    # the initial grid, band by band (each band from a cold start at the level of the
    # moment; on the cluster when there is one), then the gaps between the certificates
    split = _bands(grid, nbands)
    t_bands0 = _time.perf_counter()
    # (one band: the gaps are closed after the merge, as by a single sweep)
    tasks = [(perf, pts, main.beta, *opts,
              None if len(split) == 1 else (b_dc, dc_band, max_points, seg))
             for pts, seg in split]
    if sweeper is None or len(tasks) == 1:
        parts = [sweep_band(*t) for t in tasks]
    else:
        from flexsat.tuning._parallel import map_ordered

        # the bands nearest the worst case's peak first: the level is tightest there and
        # their points cost the most (spacecraft A: the band of 58-116 rad/s, peak at
        # 98 rad/s, took 28-44 s of the 67 s of 6 bands); the order changes only when
        # each band runs, not its result (merged in band order)
        order = sorted(range(len(tasks)), key=lambda k: _log_distance(split[k][1], w_crit))
        done = map_ordered(sweep_band, [(*tasks[k], 1) for k in order], client=sweeper)
        parts = [None] * len(tasks)
        for k, part in zip(order, done, strict=True):
            parts[k] = part
    merge(main, parts)
    t_bands = _time.perf_counter()
    main.close_gaps(b_dc, dc_band, max_points)
    rounds = main.rounds
    evals, intervals, branched = main.evals, main.intervals, main.branched
    t_up = _time.perf_counter()
    ws = np.array(sorted(evals))
    ups = np.array([evals[w][0][1] for w in ws])
    gaps = main.gaps(b_dc, dc_band)
    ws, ups = np.concatenate([[0.0], ws]), np.concatenate([[b_dc], ups])
    certified = (not main.unbounded) and not gaps
    upper = main.beta if certified else np.inf
    # a second lower-bound search from the mu perturbation at the top frequencies
    if np.isfinite(lower) and ws.size:
        starts = [delta]
        for k in np.argsort(-ups)[:2]:
            s = _mu_start(perf, float(ws[k]), float(min(ups[k], 1e12)), seed)
            if s is not None:
                starts.append(s)
        # and from the centres of the sub-boxes with the largest bounds (branch and bound)
        for w in sorted(branched, key=lambda w: -evals[w][0][1])[:2]:
            top = max(branched[w], key=lambda lf: -np.inf if lf.beta is None else lf.beta)
            if np.any(top.centre != 0):
                starts.append(top.centre.copy())
        # (its starts are independent: on the bands' engine when there is one, as the
        # first search; the outcome is the serial one)
        g2, d2, w2 = _search(perf, starts, tol_h, client=sweeper)
        if g2 > lower:
            lower, delta, w_crit = g2, d2, w2
    stack.close()  # (the embedded cluster, if any: the rest runs in this process)
    if upper < lower:  # the level was set before the second search improved the lower
        upper = np.inf
        certified = False
    normalized = {nm: float(v) for nm, v in zip(names, delta, strict=True)}
    verified = _verify(source, perf, normalized, delta)
    lower_curve = np.zeros_like(ws)
    if np.isfinite(lower):
        sys_wc = perf.closed(delta)
        if sys_wc is not None and ws.size:
            from flexsat.lti.norms import sigma_max

            lower_curve = np.asarray(sigma_max(sys_wc, ws), dtype=float)
    merged: list[list[float]] = []
    for lo, hi in sorted((lo, hi) for lo, hi, _ in intervals.values() if hi > lo):
        if merged and lo <= merged[-1][1]:
            merged[-1][1] = max(merged[-1][1], hi)
        else:
            merged.append([lo, hi])
    msg = [f"worst-case gain in [{lower:.6g}, {upper:.6g}] (nominal {nominal:.6g}"
           f"{'' if not np.isfinite(w_crit) else f', worst case peaks at {w_crit:.6g} rad/s'})"]
    if not np.isfinite(lower):
        msg.append("a parameter set of the box destabilises the system: the worst-case gain "
                   "is infinite")
    elif main.unbounded:
        msg.append("no finite level certified (mu of the Delta part reaches 1: robust "
                   "stability not proven on the box)")
    elif not certified:
        msg.append(f"upper bound NOT certified on {len(gaps)} frequency gap(s)")
    return WcgainResult(
        lower=float(lower), upper=float(upper), worst_case=normalized,
        worst_case_physical=_physical(source, normalized), critical_frequency=float(w_crit),
        nominal=float(nominal), curves=GainCurve(ws, ups, lower_curve),
        certified=bool(certified), certified_intervals=[tuple(x) for x in merged],
        message="; ".join(msg),
        info={"n_frequencies": len(evals), "rounds": rounds, "points": main.points,
              "split_solves": len(main.split_proved), "cold_full_solves": len(main.anchors),
              "bands": [part.band for part in parts],
              "intervals": {w: v[:2] for w, v in intervals.items()}, "verified_gain": verified,
              "branched": {w: len(v) for w, v in branched.items()},
              "uncovered": gaps, "time_lower_s": t_low - t0, "time_upper_s": t_up - t_low,
              "time_bands_s": t_bands - t_bands0, "time_certify_s": main.time_certify,
              "gap_points": main.gap_points,
              "time_s": _time.perf_counter() - t0})


def _log_distance(segment: tuple[float, float], w: float) -> float:
    """Distance in ``log`` frequency from ``w`` to ``segment`` (0 inside; inf if no ``w``)."""
    lo, hi = segment
    if not (np.isfinite(w) and w > 0):
        return np.inf
    if lo <= w <= hi:
        return 0.0
    edge = lo if w < lo else hi
    return abs(np.log(w / edge)) if edge > 0 else np.inf


def _abscissa(perf: _Perf, delta: np.ndarray) -> float:
    """Spectral abscissa of the system closed with ``delta`` (``inf`` if ill-posed)."""
    sys = perf.closed(delta)
    if sys is None:
        return np.inf
    return float(np.max(np.linalg.eigvals(sys.A).real)) if sys.nstates else -np.inf


def _verify(source, perf: _Perf, normalized: dict, delta: np.ndarray) -> float:
    """Return the norm recomputed on the perturbed system (substituted when possible)."""
    sys = None
    sub = getattr(source, "substitute_normalized", None)
    if callable(sub) and perf.nz == source.nominal.noutputs and perf.nw == \
            source.nominal.ninputs:
        try:
            sys = sub(normalized)
        except Exception:  # pragma: no cover - depends on the other module
            sys = None
    if sys is None:
        sys = perf.closed(delta)
    if sys is None:
        return np.inf
    return float(hinfnorm(sys, tol=1e-9).gamma)
