"""Mixed-mu lower bound with a verified, exactly singularising perturbation.

Theory (Young, Newlin, Doyle 1995, "Computing bounds for the mixed mu problem", Int. J.
Robust Nonlinear Control 5; Young, Doyle 1997, IEEE TAC 42(1) 123-128):
``mu(M) = max_{Q in Q} rho_R(Q M)`` over structured ``Q`` (real blocks in ``[-1, 1]``,
complex blocks unitary), ``rho_R`` the largest absolute real eigenvalue. Any structured ``Delta``
with ``det(I - M Delta) = 0`` gives ``mu(M) >= 1 / ||Delta||``.

Steps implemented here:

1. Power iteration (Packard, Doyle 1993 for complex blocks; Young, Doyle 1997 for the mixed
   case) on the alignment conditions ``M b = beta a``, ``M^H z = beta w``, ``b = Q a``,
   ``z = Q^H w`` with ``Q`` aligned to ``(a, w)`` block by block: full blocks
   ``Q_i = w_i a_i^H / (|w_i| |a_i|)``, repeated complex ``q_i = a_i^H w_i / |a_i^H w_i|``,
   repeated real ``q_i = sign Re(w_i^H a_i)``.
2. Candidates: eigenvalues ``lambda`` of ``M Q``; ``Delta_0 = Q / lambda`` projected on the
   structure.
3. Refinement (what real mu needs, as its lower bound is discontinuous): Gauss-Newton with
   minimum-norm steps on ``lambda(M Delta(p)) = 1`` (2 real equations) over the real
   parameters ``p`` of the structure, from eigenvalue derivatives
   ``d lambda = y^H M dDelta x / (y^H x)``: it converges quadratically to an exactly
   singular ``Delta`` near the candidate. For purely real structures, seeded random vertex
   restarts feed candidates, and a local search (:mod:`flexsat.robust._ascent`: the
   largest real eigenvalue of ``M D`` over the unit box, by feasible sequential linear
   programming) shrinks ``||Delta||``.
4. Verification: a perturbation is returned only if it belongs to the structure and
   ``sigma_min(I - M Delta)`` is at round-off level.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from ._structure import COMPLEX, FULL, REAL, Structure


@dataclass
class LowerResult:
    """Internal lower-bound result."""

    lower: float
    delta: np.ndarray | None
    residual: float
    method: str


class _Param:
    """Real parametrisation ``p -> Delta(p)`` of the structure (linear)."""

    def __init__(self, st: Structure):
        self.st = st
        self.offsets = []
        pos = 0
        for i in range(st.nblocks):
            if st.kind[i] == REAL:
                size = 1
            elif st.kind[i] == COMPLEX:
                size = 2
            else:
                size = 2 * st.p[i] * st.q[i]
            self.offsets.append((pos, size))
            pos += size
        self.size = pos
        self.real_only = all(k == REAL for k in st.kind)
        # element pairs of the repeated blocks: Delta[pp, qq] = value of block rep_block
        pp, qq, bb = [], [], []
        for i in range(st.nblocks):
            if st.kind[i] != FULL:
                pp.append(st.cols(i))
                qq.append(st.rows(i))
                bb.append(np.full(st.p[i], i))
        self.pp = np.concatenate(pp) if pp else np.zeros(0, int)
        self.qq = np.concatenate(qq) if qq else np.zeros(0, int)
        self.bb = np.concatenate(bb) if bb else np.zeros(0, int)
        # Delta is diagonal when every block is a repeated scalar on the same channels
        self.diagonal = (all(k != FULL for k in st.kind) and st.n_p == st.n_q
                         and self.pp.size == st.n_p and np.array_equal(self.pp, self.qq)
                         and np.array_equal(np.sort(self.pp), np.arange(st.n_p)))

    def scalars(self, p: np.ndarray) -> np.ndarray:
        """Complex value of each repeated block (0 for full blocks)."""
        val = np.zeros(self.st.nblocks, dtype=complex)
        for i in range(self.st.nblocks):
            o, _ = self.offsets[i]
            if self.st.kind[i] == REAL:
                val[i] = p[o]
            elif self.st.kind[i] == COMPLEX:
                val[i] = p[o] + 1j * p[o + 1]
        return val

    def times(self, m: np.ndarray, p: np.ndarray) -> np.ndarray:
        """Return ``M @ Delta(p)``, by column scaling when ``Delta`` is diagonal.

        Diagonal: square repeated scalar blocks only; the values equal the product's.
        """
        if self.diagonal:
            diag = np.empty(self.st.n_p, dtype=complex)
            diag[self.pp] = self.scalars(p)[self.bb]
            return m * diag[None, :]
        return m @ self.delta(p)

    def delta(self, p: np.ndarray) -> np.ndarray:
        st = self.st
        d = np.zeros((st.n_p, st.n_q), dtype=complex)
        val = self.scalars(p)
        d[self.pp, self.qq] = val[self.bb]
        for i in range(st.nblocks):
            if st.kind[i] == FULL:
                o, s = self.offsets[i]
                h = s // 2
                blk = (p[o:o + h] + 1j * p[o + h:o + s]).reshape(st.p[i], st.q[i])
                d[np.ix_(st.cols(i), st.rows(i))] = blk
        return d

    def from_delta(self, d: np.ndarray) -> np.ndarray:
        """Parameters of the structured part of ``d`` (real blocks: real part)."""
        st = self.st
        p = np.zeros(self.size)
        for i in range(st.nblocks):
            o, s = self.offsets[i]
            c, r = st.cols(i), st.rows(i)
            if st.kind[i] == REAL:
                p[o] = np.real(np.trace(d[np.ix_(c, r)])) / st.p[i]
            elif st.kind[i] == COMPLEX:
                v = np.trace(d[np.ix_(c, r)]) / st.p[i]
                p[o], p[o + 1] = v.real, v.imag
            else:
                blk = d[np.ix_(c, r)].ravel()
                p[o:o + s // 2], p[o + s // 2:o + s] = blk.real, blk.imag
        return p

    def jacobian(self, u: np.ndarray, x: np.ndarray) -> np.ndarray:
        """Complex derivative of ``u^H Delta(p) x`` with respect to each parameter."""
        st = self.st
        jac = np.zeros(self.size, dtype=complex)
        per = _per_block(self, st, u, x)
        for i in range(st.nblocks):
            o, s = self.offsets[i]
            if st.kind[i] == REAL:
                jac[o] = per[i]
            elif st.kind[i] == COMPLEX:
                jac[o], jac[o + 1] = per[i], 1j * per[i]
            else:
                blk = np.outer(np.conj(u[st.cols(i)]), x[st.rows(i)]).ravel()
                jac[o:o + s // 2] = blk
                jac[o + s // 2:o + s] = 1j * blk
        return jac

    def norm(self, p: np.ndarray) -> float:
        st = self.st
        out = 0.0
        for i in range(st.nblocks):
            o, s = self.offsets[i]
            if st.kind[i] == REAL:
                out = max(out, abs(p[o]))
            elif st.kind[i] == COMPLEX:
                out = max(out, float(np.hypot(p[o], p[o + 1])))
            else:
                blk = (p[o:o + s // 2] + 1j * p[o + s // 2:o + s]).reshape(st.p[i], st.q[i])
                out = max(out, float(np.linalg.norm(blk, 2)))
        return out


def _eig_near_one(e: np.ndarray, prev=None, loose: bool = False):
    """Eigenvalue of ``e`` nearest 1 with its left and right vectors ``(lam, y, x)``.

    With ``prev`` (the triple of a nearby matrix, as in a Newton iteration) the triple is
    continued by two-sided inverse iteration with shift 1 (one LU factorisation, a few
    triangular solves) and accepted when both residuals are at round-off level; otherwise,
    or without ``prev``, from the eigenvalues (the one nearest 1) and inverse iteration
    shifted at it (:func:`_shifted_vectors`), and from the full eigendecomposition where
    that does not converge (a multiple eigenvalue). ``loose``: residuals up to
    ``1e-6 |lambda - 1|`` relative are accepted too (far from the solution of a Newton
    iteration an accurate triple is not needed; near it the test is the round-off one).
    """
    if prev is not None:
        out = _inverse_iteration(e, prev[1], prev[2], steps=8 if loose else 4, loose=loose)
        if out is not None:
            return out
    # the eigenvalues alone (half the cost of both eigenvector sets: 11 against 23 ms at
    # 152 complex channels), then the two vectors of the one nearest 1 by inverse
    # iteration shifted at it (converged in a step or two: the shift is an eigenvalue to
    # round-off); the full decomposition only where that does not converge
    lam = sla.eigvals(e, check_finite=False)
    k = int(np.argmin(np.abs(lam - 1.0)))
    out = _shifted_vectors(e, lam[k])
    if out is not None:
        return out
    lam, yl, xr = sla.eig(e, left=True, right=True)
    k = int(np.argmin(np.abs(lam - 1.0)))
    return lam[k], yl[:, k], xr[:, k]


def _shifted_vectors(e: np.ndarray, lam: complex, steps: int = 3):
    """Left and right eigenvectors of ``e`` for its eigenvalue ``lam``: ``(lam, y, x)``.

    Two-sided inverse iteration on ``e - lam I`` (nearly singular: one step from a fixed
    start usually converges) accepted at round-off residuals, as in
    :func:`_inverse_iteration`; None otherwise.
    """
    n = e.shape[0]
    a = np.asarray(e, dtype=complex) - lam * np.eye(n)
    getrf, getrs = sla.lapack.get_lapack_funcs(("getrf", "getrs"), (a,))
    lu, piv, info = getrf(a)
    if info < 0:
        return None
    if info > 0:  # an exactly zero pivot: perturb it by round-off (the shift's error)
        k = info - 1
        lu[k, k] = np.finfo(float).eps * max(float(np.abs(e).sum(axis=0).max()), 1e-300)
    ones = np.ones(n, dtype=complex)
    return _two_sided(e, getrs, lu, piv, ones, ones, steps)


def _inverse_iteration(e: np.ndarray, y: np.ndarray, x: np.ndarray, steps: int = 4,
                       loose: bool = False):
    """Two-sided inverse iteration on ``e - I`` from ``(y, x)``; None if not converged."""
    n = e.shape[0]
    a = np.array(e, dtype=complex)  # e - I formed in place (same values as e - eye(n))
    a.flat[::n + 1] -= 1.0
    getrf, getrs = sla.lapack.get_lapack_funcs(("getrf", "getrs"), (a,))
    lu, piv, info = getrf(a, overwrite_a=1)
    if info != 0:  # e - I exactly singular: let the full decomposition say so
        return None
    return _two_sided(e, getrs, lu, piv, y, x, steps, loose)


def _two_sided(e: np.ndarray, getrs, lu, piv, y: np.ndarray, x: np.ndarray, steps: int,
               loose: bool = False):
    """Iterate two-sided inverse iteration on the LU factors of ``e - s I`` from ``(y, x)``.

    Each step solves with the factors for ``x`` and with their conjugate transpose for
    ``y``; the Rayleigh quotient ``lam`` is accepted when both residuals are at round-off
    level (``loose``: up to ``1e-6 |lam - 1|`` relative too). None if not converged.
    """
    tol = 1e-12 * max(float(np.abs(e).sum(axis=0).max()), 1e-300)
    x = x.astype(complex)
    y = y.astype(complex)
    eh = e.conj().T  # formed once for the left residuals of every step
    for _ in range(steps):
        x, i1 = getrs(lu, piv, x)
        y, i2 = getrs(lu, piv, y, trans=2)
        nx, ny = np.linalg.norm(x), np.linalg.norm(y)
        if i1 or i2 or not (np.isfinite(nx) and np.isfinite(ny)) or nx == 0 or ny == 0:
            return None
        x, y = x / nx, y / ny
        ex = e @ x
        yx = np.vdot(y, x)
        if yx == 0:
            return None
        lam = np.vdot(y, ex) / yx
        t = tol * (1.0 + 1e6 * abs(lam - 1.0)) if loose else tol
        if (np.linalg.norm(ex - lam * x) <= t
                and np.linalg.norm(eh @ y - np.conj(lam) * y) <= t):
            return lam, y, x
    return None


def residual(m: np.ndarray, delta: np.ndarray) -> float:
    """Smallest singular value of ``I - M Delta`` (0 for an exactly singularising Delta)."""
    n = m.shape[0]
    return float(np.linalg.svd(np.eye(n) - m @ delta, compute_uv=False)[-1])


def make_singular(m: np.ndarray, par: _Param, p0: np.ndarray, maxit: int = 30,
                  trip0=None, return_trip: bool = False, loose: bool = False,
                  damped: bool = False):
    """Gauss-Newton, minimum-norm steps, on ``lambda(M Delta(p)) = 1``; None if it fails.

    ``trip0``: an eigen-triple ``(lambda, y, x)`` of a nearby matrix (e.g. the solution at
    a neighbouring frequency) continued by inverse iteration instead of a full
    eigendecomposition; with ``return_trip`` the final triple is returned too. ``loose``:
    see :func:`_eig_near_one`. ``damped``: each step is cut to half the current
    ``|delta|_inf`` and a growing residual does not stop the iteration (a start where the
    eigenvalue is insensitive, e.g. a worst case continued to a frequency off its narrow
    peak, asks for a first step several times the perturbation itself).
    """
    p = p0.copy()
    fprev = np.inf
    trip = trip0
    for _ in range(maxit):
        trip = _eig_near_one(par.times(m, p), trip, loose)
        lam, y, x = trip
        f = lam - 1.0
        af = abs(f)
        if af < 1e-15:
            break
        if af > 10 * fprev and af > 1e-3 and not damped:
            return None
        fprev = af
        yx = np.vdot(y, x)
        if yx == 0:
            return None
        u = m.conj().T @ y / np.conj(yx)
        jac = par.jacobian(u, x)
        jr = np.vstack([jac.real, jac.imag])
        rhs = -np.array([f.real, f.imag])
        step, *_ = np.linalg.lstsq(jr, rhs, rcond=1e-12)
        if not np.all(np.isfinite(step)):
            return None
        if damped:
            big = float(np.abs(step).max())
            lim = 0.5 * max(par.norm(p), 1e-300)
            if big > lim:
                step = step * (lim / big)
        p = p + step
        if af < 1e-13:
            # one more step has been taken; final check below
            continue
    d = par.delta(p)
    return (p, d, trip) if return_trip else (p, d)


def _per_block(par: _Param, st: Structure, left: np.ndarray, right: np.ndarray) -> np.ndarray:
    """Per block, the sum of ``conj(left_p) right_q`` over the block's scalar entries."""
    prod = np.conj(left[par.pp]) * right[par.qq]
    return np.bincount(par.bb, weights=prod.real, minlength=st.nblocks) + 1j * np.bincount(
        par.bb, weights=prod.imag, minlength=st.nblocks)


def _align(par: _Param, st: Structure, a: np.ndarray, w: np.ndarray):
    """Structured ``Q`` aligned with ``(a, w)`` as parameters (Young, Doyle 1997)."""
    q = np.zeros(par.size)
    ip = _per_block(par, st, w, a)
    for i in range(st.nblocks):
        o, s = par.offsets[i]
        if st.kind[i] == REAL:
            q[o] = 1.0 if ip[i].real >= 0 else -1.0
        elif st.kind[i] == COMPLEX:
            v = np.conj(ip[i])
            v = v / abs(v) if abs(v) > 0 else 1.0
            q[o], q[o + 1] = np.real(v), np.imag(v)
        else:
            wi, ai = w[st.cols(i)], a[st.rows(i)]
            nw, na = np.linalg.norm(wi), np.linalg.norm(ai)
            if nw == 0 or na == 0:
                blk = np.zeros((st.p[i], st.q[i]), dtype=complex)
                blk[0, 0] = 1.0
            else:
                blk = np.outer(wi, np.conj(ai)) / (nw * na)
            q[o:o + s // 2], q[o + s // 2:o + s] = blk.real.ravel(), blk.imag.ravel()
    return q


def power_iteration(m: np.ndarray, st: Structure, par: _Param, rng, maxit: int = 200):
    """Mixed-mu power iteration; returns the aligned structured ``Q`` (parameters)."""
    n_q, n_p = m.shape
    b = rng.standard_normal(n_p) + 1j * rng.standard_normal(n_p)
    w = rng.standard_normal(n_p) + 1j * rng.standard_normal(n_p)
    w /= np.linalg.norm(w)
    a = m @ b
    a /= max(np.linalg.norm(a), 1e-300)
    beta_old = 0.0
    mh = m.conj().T
    for _ in range(maxit):
        q = _align(par, st, a, w)
        z = par.delta(q).conj().T @ w
        w = mh @ z
        w /= max(np.linalg.norm(w), 1e-300)
        q = _align(par, st, a, w)
        b = par.delta(q) @ a
        a = m @ b
        nb = np.linalg.norm(b)
        beta = np.linalg.norm(a) / max(nb, 1e-300)
        a /= max(np.linalg.norm(a), 1e-300)
        if abs(beta - beta_old) <= 1e-10 * max(beta, 1e-300):
            break
        beta_old = beta
    return _align(par, st, a, w)


def _candidates(m, par: _Param, q: np.ndarray, ncand: int):
    """Build starting perturbations ``Q / lambda`` from the eigenvalues of ``M Q``."""
    st = par.st
    lam = np.linalg.eigvals(m @ par.delta(q))
    order = np.argsort(-np.abs(lam))
    out = []
    big = np.abs(lam).max(initial=0.0)
    for k in order:
        lk = lam[k]
        if abs(lk) <= 1e-10 * big or abs(lk) == 0:
            continue
        inv = 1.0 / lk
        p = q.copy()
        for i in range(st.nblocks):
            o, s = par.offsets[i]
            if st.kind[i] == REAL:
                p[o] = q[o] * inv.real
            else:
                v = (q[o:o + s // 2] + 1j * q[o + s // 2:o + s]) * inv
                p[o:o + s // 2], p[o + s // 2:o + s] = v.real, v.imag
        out.append(p)
        if len(out) >= ncand:
            break
    return out


def lower_bound(m: np.ndarray, st: Structure, *, seed: int = 0, restarts: int = 4,
                local_search: bool = True, delta0: np.ndarray | None = None,
                ncand: int = 3, budget: int | None = None) -> LowerResult:
    """Best verified lower bound from power iteration, restarts and refinement.

    ``budget``: on purely real structures, the number of local searches
    (:func:`flexsat.robust._ascent.ascend_real`, about 0.2-1 s each at 152 x 152): the
    most promising Gauss-Newton solutions and the starts made real from the power
    iteration's and the restarts' box points; default ``restarts + 2``.
    """
    budget = restarts + 2 if budget is None else budget
    par = _Param(st)
    rng = np.random.default_rng(seed)
    scale = float(np.max(np.abs(m))) if m.size else 0.0
    if scale == 0.0:
        return LowerResult(0.0, None, np.inf, "zero matrix")
    mn = m / scale
    starts: list[tuple[np.ndarray, str]] = []
    boxes: list[tuple[np.ndarray, str]] = []  # box points (real starts of the local search)
    if delta0 is not None:
        starts.append((par.from_delta(np.asarray(delta0, dtype=complex)) * scale, "delta0"))
    for r in range(max(1, restarts if not par.real_only else 1)):
        q = power_iteration(mn, st, par, rng)
        boxes.append((q, f"power iteration {r}"))
        starts += [(p, f"power iteration {r}") for p in _candidates(mn, par, q, ncand)]
    if par.real_only:
        # seeded random vertices of the real box (YND 1995: restarts for real mu)
        for r in range(restarts):
            q = np.sign(rng.standard_normal(par.size))
            boxes.append((q, f"vertex restart {r}"))
            starts += [(p, f"vertex restart {r}") for p in _candidates(mn, par, q, ncand)]
    tol = 1e-11
    found: list[tuple[float, np.ndarray, str, tuple | None]] = []
    for p0, how in starts:
        # damped steps on real structures: more starts converge (the local search
        # decides their value, not their Gauss-Newton norm)
        out = (make_singular(mn, par, p0, maxit=60, return_trip=True, damped=True, loose=True)
               if par.real_only else make_singular(mn, par, p0, return_trip=True))
        if out is None or abs(out[2][0] - 1.0) > 1e-10:
            continue
        p, d, trip = out
        nrm = par.norm(p)
        if nrm == 0 or not np.all(np.isfinite(p)) or residual(mn, d) > tol:
            continue
        found.append((nrm, p, how, trip))
    if local_search and par.real_only and par.size > 1:
        found += _local_searches(mn, par, found, boxes, budget)
    best = LowerResult(0.0, None, np.inf, "none verified")
    for nrm, p, how, _ in sorted(found, key=lambda c: c[0]):
        d = par.delta(p)
        if residual(mn, d) <= tol:
            best = LowerResult(scale / nrm, d / scale, residual(m, d / scale), how)
            break
    return best


def _local_searches(mn: np.ndarray, par: _Param, found: list, boxes: list,
                    budget: int) -> list:
    """Run ``budget`` local searches; return the verified solutions ``(norm, p, how, None)``.

    Half from the best Gauss-Newton solutions, the rest from the box points made real
    (:func:`flexsat.robust._ascent.real_start`: near-real matrices, e.g. at low
    frequency, where Gauss-Newton rarely converges), then from more solutions.
    """
    from ._ascent import ascend_real, real_start, to_box  # _ascent imports this module

    runs: list[tuple[np.ndarray, tuple, str]] = []
    ranked = sorted(found, key=lambda c: c[0])
    for _, p, how, trip in ranked[:max(1, budget // 2)]:
        d, tr = to_box(par, p, trip)
        if abs(tr[0].imag) <= 1e-12 * abs(tr[0]):
            runs.append((d, tr, how))
    for q, how in boxes:
        if len(runs) >= budget:
            break
        runs += [(d, tr, how) for d, tr in real_start(mn, par, q, ncand=1)]
    for _, p, how, trip in ranked[max(1, budget // 2):]:
        if len(runs) >= budget:
            break
        d, tr = to_box(par, p, trip)
        if abs(tr[0].imag) <= 1e-12 * abs(tr[0]):
            runs.append((d, tr, how))
    out = []
    for d, tr, how in runs[:budget]:
        p, trip, _ = ascend_real(mn, par, d, tr, maxiter=100)
        got = make_singular(mn, par, p, maxit=8, trip0=trip)
        if got is None or not np.all(np.isfinite(got[0])):
            continue
        nrm = par.norm(got[0])
        if nrm > 0 and residual(mn, got[1]) <= 1e-11:
            out.append((nrm, got[0], how + " + local search", None))
    return out
