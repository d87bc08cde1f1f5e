"""Structured singular value bounds ``mussv`` (METHOD.md s.4, AIAA 2012-4845 s.IV.C).

Upper bound: Fan-Tits-Doyle (1991) mixed-mu D,G scalings with full Hermitian D and G blocks
for repeated scalars, in the Young-Newlin-Doyle (1995) singular value form, from Osborne
balancing refined by a structure-exploiting quasi-Newton solver (see ``_upper``).
Lower bound: Young-Doyle (1997) mixed power iteration, seeded restarts, a Gauss-Newton
refinement that makes the perturbation exactly singularising and, for purely real
structures, a local search on the determinant condition (see ``_lower``). A lower bound
is only reported with a verified perturbation.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ._blas import blas_threads
from ._lower import lower_bound
from ._structure import Structure, parse_blocks
from ._upper import ftd_lmi, upper_bound, ynd_matrix

__all__ = ["MussvResult", "MussvBatchResult", "mussv", "parse_blocks"]


@dataclass
class MussvResult:
    """Bounds on ``mu_Delta(M)`` with their certificates.

    Attributes
    ----------
    upper : float
        Upper bound: ``M^H D_l M + j (G M - M^H G^H) - upper^2 D_r <= 0`` (Fan-Tits-Doyle
        1991), equivalently ``sigma_max`` of the YND matrix is ``<= 1``.
    lower : float
        Lower bound ``1 / ||delta||``, or 0 when no perturbation was verified.
    delta : ndarray or None
        Structured perturbation with ``det(I - M delta) = 0``, ``norm(delta, 2) = 1/lower``.
    D, G : ndarray
        FTD scalings (``D = D_r``, on the rows of ``Delta``; ``G`` is ``n_p x n_q``).
    Dl, Dr : ndarray
        Left (``n_q x n_q``) and right (``n_p x n_p``) D scalings; equal for square blocks.
    Dhat, Ghat : ndarray or None
        Young-Newlin-Doyle form (square structures): ``sigma_max((I + Ghat^2)^-1/4
        (Dhat M Dhat^-1 / upper - j Ghat) (I + Ghat^2)^-1/4) <= 1``.
    residual : float
        ``sigma_min(I - M delta)`` of the returned perturbation.
    success : bool
        False when the upper-bound iterations ran out (``maxiter``) before the solver
        converged: the upper bound is still a valid certificate, but may be loose.
    message : str
        The bounds and how the solve ended, in words.
    info : dict
        Solver details (evaluations, timings, how the perturbation was found), and why
        the upper-bound iterations ended: ``budget_exhausted`` (``maxiter`` ran out) or
        ``stopped_at_atol`` (the bound reached ``atol``: as tight as asked, not the
        optimum of the scalings).
    """

    upper: float
    lower: float
    delta: np.ndarray | None
    D: np.ndarray
    G: np.ndarray
    Dl: np.ndarray
    Dr: np.ndarray
    Dhat: np.ndarray | None
    Ghat: np.ndarray | None
    residual: float
    blocks: np.ndarray
    info: dict = field(default_factory=dict)
    success: bool = True
    message: str = ""

    def __repr__(self) -> str:
        return (f"MussvResult(lower={self.lower:.6g}, upper={self.upper:.6g}, "
                f"success={self.success}, message={self.message!r})")

    @property
    def bounds(self) -> tuple[float, float]:
        """``(lower, upper)``."""
        return (self.lower, self.upper)

    def lmi(self, m: np.ndarray, beta: float | None = None) -> np.ndarray:
        """FTD matrix ``M^H D_l M + j (G M - M^H G^H) - beta^2 D_r`` (``beta = upper``)."""
        return ftd_lmi(np.asarray(m, dtype=complex), self.Dl, self.Dr, self.G,
                       self.upper if beta is None else beta)

    def ynd(self, m: np.ndarray) -> np.ndarray | None:
        """YND singular value test matrix (its norm is ``<= 1``); None if not square."""
        if self.Dhat is None or self.upper == 0:
            return None
        return ynd_matrix(np.asarray(m, dtype=complex), self.Dhat, self.Ghat * self.upper,
                          self.upper)


@dataclass
class MussvBatchResult:
    """Bounds over a batch (frequency grid) of matrices."""

    upper: np.ndarray
    lower: np.ndarray
    results: list[MussvResult]

    def __len__(self) -> int:
        return len(self.results)

    def __repr__(self) -> str:
        return (f"MussvBatchResult({len(self.results)} matrices, max upper="
                f"{float(np.max(self.upper, initial=0.0)):.6g}, max lower="
                f"{float(np.max(self.lower, initial=0.0)):.6g}, success={self.success})")

    @property
    def success(self) -> bool:
        """Whether every solve converged within its iterations."""
        return all(r.success for r in self.results)

    def __getitem__(self, k: int) -> MussvResult:
        return self.results[k]


def _check_matrix(m) -> np.ndarray:
    arr = np.asarray(m)
    if arr.dtype == object or not (np.issubdtype(arr.dtype, np.number)):
        raise TypeError("M: expected a numeric array")
    if arr.ndim not in (2, 3):
        raise ValueError(f"M: expected a 2-D matrix or a 3-D batch, got {arr.ndim} dimensions")
    if not np.all(np.isfinite(arr)):
        raise ValueError("M: contains NaN or infinite entries")
    return arr.astype(complex)


def _one(m: np.ndarray, st: Structure, *, tol: float, maxiter: int, lower: bool, seed: int,
         restarts: int, local_search: bool, delta0, warm, upper: bool,
         atol: float = 0.0) -> MussvResult:
    t0 = time.perf_counter()
    low = None
    if lower:
        low = lower_bound(m, st, seed=seed, restarts=restarts, local_search=local_search,
                          delta0=delta0)
    t1 = time.perf_counter()
    step = 1 if tol >= 1e-4 else 2
    smoothing = tuple(10.0 ** -k for k in range(2, 12, step) if 10.0 ** -k >= 0.01 * tol)
    x0 = None if warm is None else warm.info.get("x")
    ratio0 = None if warm is None else warm.info.get("g_ratio")
    if upper:
        up = upper_bound(m, st, x0=x0, tol=tol, maxiter=maxiter,
                         target=max(atol, low.lower if low is not None else 0.0),
                         smoothing=smoothing, ratio0=ratio0)
    else:
        up = upper_bound(m, st, x0=x0, maxiter=0)
    t2 = time.perf_counter()
    ubound = up.upper
    if low is not None and low.lower > ubound:
        # a verified perturbation proves mu >= lower; an upper bound below it can only be
        # round-off at the 1e-12 level (the certificate is exact otherwise)
        ubound = max(ubound, low.lower)
    ghat = None
    dhat = None
    if st.square:
        dhat = up.dhat_r
        ghat = up.gtilde / ubound if ubound > 0 else up.gtilde
    if up.exhausted:
        message = (f"mu in [{0.0 if low is None else low.lower:.6g}, {ubound:.6g}]; the "
                   f"upper-bound iterations ran out (maxiter={maxiter}) before convergence: "
                   "a valid but possibly loose bound (raise maxiter or warm-start)")
    else:
        message = (f"mu in [{0.0 if low is None else low.lower:.6g}, {ubound:.6g}]"
                   + ("" if low is None or low.lower > 0 else
                      "; no singularising perturbation verified (lower bound 0)"))
    info = {"x": up.x, "nfev_upper": up.nfev, "nfev_upper_start": up.nfev_start,
            "g_ratio": up.ratio,
            "stages": up.stages,
            "budget_exhausted": up.exhausted,
            # the bound reached ``atol`` (above any lower bound) and the solver stopped
            # there: a valid bound, as tight as the caller asked, not the optimum
            "stopped_at_atol": bool(upper and atol > 0 and ubound <= atol * (1 + tol)
                                    and (low is None or low.lower < atol)),
            "time_lower_s": t1 - t0, "time_upper_s": t2 - t1,
            "lower_method": None if low is None else low.method}
    return MussvResult(
        upper=float(ubound), lower=0.0 if low is None else float(low.lower),
        delta=None if low is None else low.delta, D=up.dr, G=up.g, Dl=up.dl, Dr=up.dr,
        Dhat=dhat, Ghat=ghat, residual=np.inf if low is None else low.residual,
        blocks=st.raw, info=info, success=not up.exhausted, message=message)


def mussv(M: np.ndarray, blocks, *, tol: float | None = None, maxiter: int = 3000,
          lower: bool = True, upper: bool = True, seed: int = 0, restarts: int = 4,
          local_search: bool = True, delta0: np.ndarray | None = None,
          warm: MussvResult | None = None, atol: float = 0.0,
          threads: int | None = 1) -> MussvResult | MussvBatchResult:
    """Upper and lower bounds of the mixed structured singular value.

    Parameters
    ----------
    M : array_like, shape (n_q, n_p) or (nw, n_q, n_p)
        Complex matrix, or a batch (e.g. a frequency response) solved in order with warm
        starts.
    blocks : array_like of int, shape (m, 2)
        MATLAB ``mussv`` structure: ``[-k, 0]`` repeated real scalar, ``[k, 0]`` repeated
        complex scalar, ``[p, q]`` full complex ``p x q`` block.
    tol : float, optional
        Relative accuracy sought on the upper bound (sets the smoothing continuation).
        Default: 1e-9 up to 64 x 64, 1e-3 above (about 1 s at 168 x 168 from a warm start).
    maxiter : int
        Quasi-Newton iterations allowed for the upper bound (per matrix).
    lower, upper : bool
        Compute the lower / upper bound (the upper bound's Osborne start is always formed).
    seed : int
        Seed of ``numpy.random.default_rng`` for the power-iteration starts and restarts.
    restarts : int
        Number of restarts of the lower-bound search.
    local_search : bool
        Shrink real perturbations by local search on the determinant condition.
    delta0 : ndarray, optional
        A guess of a singularising perturbation (e.g. from a robust stability search),
        refined and verified like the other candidates.
    warm : MussvResult, optional
        A result on a nearby matrix whose scalings start the upper-bound solver.
    atol : float
        Stop refining the upper bound once it is below ``atol`` (useful when only
        ``mu <= atol`` matters, e.g. far below the peak in a frequency sweep).
    threads : int or None
        OpenBLAS threads used during the computation (None leaves the setting alone).

    Returns
    -------
    MussvResult or MussvBatchResult
        Bounds, worst-case perturbation and scalings (see :class:`MussvResult`).

    Raises
    ------
    TypeError
        If ``M`` is not numeric.
    ValueError
        If ``M`` or ``blocks`` are malformed or incompatible, or options are out of range.

    Notes
    -----
    Exact cases: a single full block gives ``sigma_max(M)``, a repeated complex scalar the
    spectral radius, a repeated real scalar the largest absolute real eigenvalue.
    References: Fan, Tits, Doyle, IEEE TAC 36(1), 1991; Young, Newlin, Doyle, Int. J. Robust
    Nonlinear Control 5, 1995; Young, Doyle, IEEE TAC 42(1), 1997; Packard, Doyle,
    Automatica 29(1), 1993.
    """
    arr = _check_matrix(M)
    st = parse_blocks(blocks, arr.shape)
    if tol is None:
        tol = 1e-9 if max(st.n_p, st.n_q) <= 64 else 1e-3
    if not (0 < tol < 1):
        raise ValueError(f"tol: must lie in (0, 1), got {tol}")
    if maxiter < 0 or restarts < 0 or atol < 0:
        raise ValueError("maxiter, restarts, atol: must be non-negative")
    with blas_threads(threads):
        if arr.ndim == 2:
            return _one(arr, st, tol=tol, maxiter=maxiter, lower=lower, seed=seed,
                        restarts=restarts, local_search=local_search, delta0=delta0,
                        warm=warm, upper=upper, atol=atol)
        results = []
        prev = warm
        for k in range(arr.shape[0]):
            d0 = delta0[k] if (delta0 is not None and np.ndim(delta0) == 3) else delta0
            res = _one(arr[k], st, tol=tol, maxiter=maxiter, lower=lower, seed=seed + k,
                       restarts=restarts, local_search=local_search, delta0=d0, warm=prev,
                       upper=upper, atol=atol)
            results.append(res)
            prev = res
    return MussvBatchResult(np.array([r.upper for r in results]),
                            np.array([r.lower for r in results]), results)
