"""Worst-case search on the closed loop: a destabilising real ``delta`` (METHOD.md s.4).

The smallest crossing scale along a ray is found by bisection on the spectral abscissa,
and the ray is optimised by SLSQP on ``min t`` s.t. ``|delta_i| <= t``,
``Re lambda_max(A_cl(delta)) >= 0`` with eigenvalue derivatives; the starts are
power-iteration sign patterns, seeded random vertices and pole-following vertices near
the mu peaks. A crossing is polished by the real-mu local search at its frequency.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import minimize

from ._loop import _Loop
from ._lower import _Param, power_iteration
from ._tasks import Mapper, serial_map
from .ssv import mussv

__all__ = ["_ill_posed_worst", "_local_maxima", "_polish_worst", "_pole_starts",
           "_search_starts", "_shrink_at", "_worst_case"]


def _search_starts(loop: _Loop, st, ws, ups, rng, restarts: int) -> list[np.ndarray]:
    """Directions of the worst-case search.

    Power-iteration sign patterns at the three largest bounds, seeded random vertices,
    and the axes when there are few parameters.
    """
    par = _Param(st)
    starts = []
    for k in np.argsort(-np.asarray(ups))[:3]:
        mw = loop.freqresp(np.array([ws[k]]))[0]
        scale = max(np.abs(mw).max(), 1e-300)
        q = power_iteration(mw / scale, st, par, rng)
        starts.append(np.sign(q) + (q == 0))
    n = len(loop.sizes)
    starts += [np.sign(rng.standard_normal(n)) for _ in range(restarts)]
    starts += [np.eye(n)[i] for i in range(n) if n <= 8]
    return starts


def _local_maxima(ups: np.ndarray) -> list[int]:
    """Return the indices of the local maxima of a curve sampled in order (ends included)."""
    n = len(ups)
    return [k for k in range(n) if ups[k] >= ups[max(k - 1, 0)]
            and ups[k] >= ups[min(k + 1, n - 1)]]


def _pole_starts(loop: _Loop, ws, ups, rho: float, nfreq: int = 6, per_freq: int = 2,
                 iters: int = 8) -> list[np.ndarray]:
    """Box vertices that push closed-loop poles near the mu peaks to the right.

    At each of the ``nfreq`` largest distinct local maxima of the upper bound, the
    ``per_freq`` nominal poles nearest ``j w`` are followed: the sign vertex of the
    gradient of ``Re lambda`` over the parameters (``Re(y^H B~ E_i C~ x) / y^H x``,
    ``E_i`` the channels of parameter ``i``) is recomputed at ``rho`` times the current
    vertex, tracking the pole, until it repeats (a first-order vertex ascent). These
    directions come from the closed loop itself; the matrix power iteration at the same
    frequencies is weak on purely real structures.
    """
    if loop.nx == 0 or loop.nd == 0:
        return []
    ws = np.asarray(ws, dtype=float)
    ups = np.asarray(ups, dtype=float)
    ok = np.isfinite(ups) & (ws > 0)
    ws, ups = ws[ok], ups[ok]
    peaks = _local_maxima(ups)
    freqs: list[float] = []
    for k in sorted(peaks, key=lambda k: -ups[k]):
        if all(abs(np.log(ws[k] / f)) > 0.05 for f in freqs):
            freqs.append(float(ws[k]))
        if len(freqs) >= nfreq:
            break
    poles = np.linalg.eigvals(loop.a)
    poles = poles[poles.imag >= 0]
    n = len(loop.sizes)
    out, seen = [], set()
    for w in freqs:
        for p0 in poles[np.argsort(np.abs(poles.imag - w))[:per_freq]]:
            d, target = np.zeros(n), p0
            for it in range(iters + 1):
                res = loop.pole_grad(rho * d, target)
                if res is None:
                    break
                target, g = res
                dn = np.sign(g) + (g == 0)
                if it and np.array_equal(dn, d):
                    break
                d = dn
            if d.any() and d.tobytes() not in seen:
                seen.add(d.tobytes())
                out.append(d)
    return out


def _ill_posed_worst(loop: _Loop, delta: np.ndarray):
    """Check that ``delta`` destabilises through infinity; ``(poles, residual)`` or None.

    ``I - D11 Delta`` must be singular to round-off (``M(j inf) = D11``: mu there is at
    least ``1 / |delta|_inf``) and the loop just beyond must be unstable or ill-posed; the
    poles returned are those just before, where the loop is still well posed.
    """
    dv = delta[loop.rep]
    lhs = np.eye(loop.nd) - loop.d * dv[None, :]
    resid = float(np.linalg.svd(lhs, compute_uv=False)[-1])
    if resid > 1e-9 * max(1.0, float(np.linalg.norm(loop.d * dv[None, :], 2))):
        return None
    if loop.abscissa((1.0 + 1e-6) * delta) <= 0:
        return None
    before = loop.state_matrix((1.0 - 1e-6) * delta)
    poles = (np.linalg.eigvals(before) if before is not None and loop.nx
             else np.zeros(0, dtype=complex))
    return poles, resid


# worst-case search on the closed loop
def _ray_crossing(loop: _Loop, direction: np.ndarray, rho_max: float,
                  rho_min: float = 0.0) -> float | None:
    """First ``rho`` in ``(rho_min, rho_max]`` with ``alpha(rho d) >= 0`` (scan, bisection).

    ``rho_min`` is a proven stability radius (no crossing below it), so the scan starts
    there and its resolution is spent where the crossing can be.
    """
    if rho_min > 0 and loop.abscissa(rho_min * direction) >= 0:
        rho_min = 0.0
    grid = np.linspace(rho_min, rho_max, 41)[1:]
    prev = rho_min
    for rho in grid:
        if loop.abscissa(rho * direction) >= 0:
            lo, hi = prev, rho
            for _ in range(60):
                mid = 0.5 * (lo + hi)
                if loop.abscissa(mid * direction) >= 0:
                    hi = mid
                else:
                    lo = mid
                if hi - lo <= 1e-13 * hi:
                    break
            return hi
        prev = rho
    return None


def _slsqp_shrink(loop: _Loop, delta: np.ndarray, maxiter: int = 60) -> np.ndarray:
    m = delta.size
    t0 = float(np.max(np.abs(delta)))

    memo: dict = {}

    def grad_at(z):  # SLSQP asks for the value and the Jacobian at the same points
        key = z[:m].tobytes()
        if key not in memo:
            memo.clear()
            memo[key] = loop.abscissa_grad(z[:m])
        return memo[key]

    def cons(z):
        out = grad_at(z)
        return np.array([out[0] if out is not None else 1.0])

    def cons_jac(z):
        out = grad_at(z)
        g = out[1] if out is not None else np.zeros(m)
        return np.concatenate([g, [0.0]])[None, :]

    a_ineq = np.vstack([np.hstack([-np.eye(m), np.ones((m, 1))]),
                        np.hstack([np.eye(m), np.ones((m, 1))])])
    res = minimize(lambda z: z[-1], np.concatenate([delta, [t0]]),
                   jac=lambda z: np.eye(m + 1)[-1], method="SLSQP",
                   constraints=[{"type": "ineq", "fun": cons, "jac": cons_jac},
                                {"type": "ineq", "fun": lambda z: a_ineq @ z,
                                 "jac": lambda z: a_ineq}],
                   options={"maxiter": maxiter, "ftol": 1e-12})
    return res.x[:m]


def _worst_case(loop: _Loop, starts: list[np.ndarray], rho_max: float, rho_min: float = 0.0,
                mapper: Mapper = serial_map):
    """Smallest closed-loop crossing ``(rho, d)`` along the starts' rays, or None."""
    found = _crossings(loop, starts, rho_max, rho_min, mapper)
    return found[0] if found else None


def _crossings(loop: _Loop, starts: list[np.ndarray], rho_max: float,
               rho_min: float = 0.0, mapper: Mapper = serial_map
               ) -> list[tuple[float, np.ndarray]]:
    """Closed-loop crossings ``(rho, d)`` of the starts' rays, smallest first.

    Each start's ray is scanned for its first crossing (:func:`_ray_crossing`), which the
    SLSQP shrink then tries to move closer (:func:`_slsqp_shrink`); ``d`` is normalised
    to ``max |d_i| = 1``. The rays are independent: ``mapper``
    (:func:`flexsat.robust._tasks.task_mapper`) may run them on a Dask cluster, with the
    same result.
    """
    outs = mapper(_ray_search, [(loop, d, rho_max, rho_min) for d in starts])
    found = [out for out in outs if out is not None]
    found.sort(key=lambda c: c[0])  # stable: the first start wins a tie, as before
    return found


def _ray_search(loop: _Loop, d: np.ndarray, rho_max: float,
                rho_min: float) -> tuple[float, np.ndarray] | None:
    """Return the crossing ``(rho, d)`` of one start's ray, shrunk by SLSQP (None: none)."""
    d = d / np.max(np.abs(d))
    rho = _ray_crossing(loop, d, rho_max, rho_min)
    if rho is None:
        return None
    cand = rho * d
    if loop.nd and len(loop.sizes) > 1:
        shrunk = _slsqp_shrink(loop, cand)
        if np.max(np.abs(shrunk)) > 0:
            d2 = shrunk / np.max(np.abs(shrunk))
            rho2 = _ray_crossing(loop, d2, min(rho_max, 1.5 * rho), rho_min)
            if rho2 is not None and rho2 < rho:
                rho, d = rho2, d2
    return rho, d


def _polish_worst(loop: _Loop, blocks, rho: float, d: np.ndarray,
                  rounds: int = 3) -> tuple[float, np.ndarray]:
    """Shrink a destabilising ``rho d`` at its crossing frequency (matrix local search).

    At the frequency ``w`` of the crossing pole, ``I - M(jw) Delta(rho d)`` is singular;
    the real-mu local search of :func:`flexsat.mussv` (linear programming steps on
    ``lambda(M Delta) = 1``, minimum ``|delta|_inf``) finds a smaller singularising
    perturbation there, whose ray is then searched again on the closed loop (its crossing
    can come earlier, at another frequency). Every candidate is accepted only from a
    closed-loop crossing.
    """
    for _ in range(rounds):
        out = loop.state_matrix(rho * d)
        if out is None:
            break
        pl = np.linalg.eigvals(out)
        wc = float(abs(pl[int(np.argmax(pl.real))].imag))
        got = _shrink_at(loop, blocks, loop.freqresp(np.array([wc]))[0], rho, d)
        if got is None:
            break
        rho, d = got
    return rho, d


def _shrink_at(loop: _Loop, blocks, m: np.ndarray, rho: float, d: np.ndarray, *,
               restarts: int = 0, seed: int = 0, rtol: float = 1e-9):
    """Return a closed-loop crossing ``(r2, d2)`` with ``r2 < rho``, from ``m``; or None.

    ``m`` is ``M(jw)`` (or ``D M(jw) D^-1``: the same singularising ``Delta``). The
    real-mu lower bound of :func:`flexsat.mussv` (its local search, ``restarts``
    power-iteration restarts) from ``rho d`` must find a perturbation smaller than
    ``rho / (1 + rtol)``; its ray is then scanned on the closed loop up to its size (the
    first crossing may come at another frequency, earlier). ``d2`` has ``max |d2_i| = 1``.
    """
    dmat = np.diag((rho * d)[loop.rep]).astype(complex)
    res = mussv(m, blocks, delta0=dmat, restarts=restarts, local_search=True, upper=False,
                seed=seed, threads=None)
    if res.delta is None or not res.lower > (1.0 + rtol) / rho:
        return None
    new = np.real(np.diag(res.delta))[loop.first]
    nrm = float(np.max(np.abs(new)))
    if not 0 < nrm < rho:
        return None
    r2 = _ray_crossing(loop, new / nrm, nrm * (1.0 + 1e-6))
    if r2 is None or r2 >= rho:
        return None
    return r2, new / nrm
