"""Dense BFGS of the D,G upper-bound solver (`flexsat.robust._upper`).

The inverse Hessian is kept as a base (diagonal, or dense with its upper triangle valid)
plus the rank-two BFGS corrections of the last iterations, stored as two ``p x k`` arrays
(the compact representation of Byrd, Nocedal, Schnabel 1994, "Representations of quasi-
Newton matrices and their use in limited memory methods", Math. Prog. 63, here without
dropping any pair). A product with it costs a base product and four ``p x k``
matrix-vector products; when ``k`` reaches ``p / 8`` (where those cost about as much as
one dense product) the corrections are folded into the dense base by one BLAS-3 rank-2k
update (``?syr2k``). Same iterates as updating a dense matrix each iteration (``?syr2``)
up to rounding, without its two passes over ``p^2`` numbers per iteration (at 1424
parameters, 168 channels: 1.2 ms of each 7 ms iteration).
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla


class InvHessian:
    """BFGS inverse Hessian ``H = B + sum_i (s_i u_i^T + u_i s_i^T)``.

    Parameters
    ----------
    diag : ndarray
        Diagonal of the initial ``B`` (positive, one per parameter).
    """

    def __init__(self, diag: np.ndarray):
        self.p = diag.size
        self.cap = max(8, self.p // 8)
        self.s = np.zeros((self.p, self.cap), order="F")
        self.u = np.zeros((self.p, self.cap), order="F")
        self.reset(diag)

    def reset(self, diag: np.ndarray) -> None:
        """Start again from ``B = diag(diag)`` without corrections."""
        self.diag = np.array(diag, dtype=float)
        self.dense = None
        self.k = 0

    def matvec(self, g: np.ndarray) -> np.ndarray:
        """Return ``H g``."""
        y = self.diag * g if self.dense is None else sla.blas.dsymv(1.0, self.dense, g)
        if self.k:
            s, u = self.s[:, :self.k], self.u[:, :self.k]
            y += s @ (u.T @ g) + u @ (s.T @ g)
        return y

    def update(self, s: np.ndarray, u: np.ndarray) -> None:
        """``H <- H + s u^T + u s^T``."""
        if self.k == self.cap:
            self.fold()
        self.s[:, self.k] = s
        self.u[:, self.k] = u
        self.k += 1

    def fold(self) -> None:
        """Fold the pending corrections into a dense base (upper triangle)."""
        if self.dense is None:
            self.dense = np.zeros((self.p, self.p), order="F")
            self.dense[np.arange(self.p), np.arange(self.p)] = self.diag
        if self.k:
            self.dense = sla.blas.dsyr2k(1.0, self.s[:, :self.k], self.u[:, :self.k],
                                         beta=1.0, c=self.dense, trans=0, lower=0,
                                         overwrite_c=1)
        self.k = 0

    def scaled(self, c: float) -> InvHessian:
        """Return a copy of ``c H``."""
        out = InvHessian.__new__(InvHessian)
        out.p, out.cap, out.k = self.p, self.cap, self.k
        out.diag = c * self.diag
        out.dense = None if self.dense is None else np.asfortranarray(c * self.dense)
        out.s = self.s.copy(order="F")
        out.u = np.asfortranarray(c * self.u)
        return out

    def full(self) -> np.ndarray:
        """Return ``H`` as a dense symmetric matrix (for tests)."""
        h = np.diag(self.diag) if self.dense is None else np.triu(self.dense)
        if self.dense is not None:
            h = h + np.triu(h, 1).T
        s, u = self.s[:, :self.k], self.u[:, :self.k]
        return h + s @ u.T + u @ s.T


def bfgs(fun, x: np.ndarray, maxiter: int, stop=None, ftol: float = 1e-15,
         fdec: float = 0.0, window: int = 8, metric: np.ndarray | None = None,
         h0: InvHessian | None = None, out: dict | None = None):
    """Dense BFGS with O(p^2) inverse-Hessian updates and a weak Wolfe line search.

    The bisection-expansion line search of Lewis and Overton (2013, "Nonsmooth optimization
    via quasi-Newton methods", Math. Prog. 141) keeps BFGS well defined on the nearly
    nonsmooth smoothed eigenvalue function. ``metric`` (positive, one per parameter) is the
    diagonal of the initial inverse Hessian (before the usual ``s'y / y'Hy`` scaling of the
    first step); None is the identity. ``h0`` continues from a previous inverse Hessian
    instead (an :class:`InvHessian`, updated in place; no first-step scaling), and
    ``out["h"]`` receives the final one (a retempered stage continues with it). Returns
    the last iterate and iteration count.
    """
    f, g = fun(x)
    p = x.size
    hd = np.ones(p) if metric is None else metric
    if h0 is not None:  # continue with a previous inverse Hessian
        h = h0
        hg = h.matvec(g)
    else:
        h = InvHessian(hd)
        hg = hd * g  # H g, kept up to date so that each iteration needs one product with H
    nit = 0
    hist = [f]
    c1, c2 = 1e-4, 0.9
    while nit < maxiter:
        nit += 1
        d = -hg
        gd = float(g @ d)
        if not gd < 0:
            h.reset(hd)
            d = -hd * g
            gd = -float(g @ (hd * g))
            if gd == 0:
                break
        lo, hi, step = 0.0, np.inf, 1.0
        ok = False
        for _ in range(50):
            xn = x + step * d
            fn, gn = fun(xn)
            if not np.isfinite(fn) or fn > f + c1 * step * gd:
                hi = step
            elif float(gn @ d) < c2 * gd:
                lo = step
            else:
                ok = True
                break
            step = 2.0 * lo if hi == np.inf else 0.5 * (lo + hi)
        if not ok:
            if np.isfinite(fn) and fn < f:
                x, f, g = xn, fn, gn
            break
        s_vec = xn - x
        y_vec = gn - g
        sy = float(s_vec @ y_vec)
        f_old = f
        x, f, g = xn, fn, gn
        if sy > 1e-14 * np.linalg.norm(s_vec) * np.linalg.norm(y_vec):
            if nit == 1 and h0 is None:  # H is still diag(hd): scale it (Shanno-Phua)
                hs = hd * (sy / float(y_vec @ (hd * y_vec)))
                h.reset(hs)
                hgn = hs * gn
                hy = hs * y_vec
            else:
                hgn = h.matvec(gn)
                hy = hgn + d  # H gn - H g, with H g = -d of this iteration
            rho = 1.0 / sy
            # H+ = H + s u^T + u s^T, u = (rho^2 y'Hy + rho)/2 s - rho H y
            u = 0.5 * (rho * rho * float(y_vec @ hy) + rho) * s_vec - rho * hy
            h.update(s_vec, u)
            hg = hgn + s_vec * float(u @ gn) + u * float(s_vec @ gn)
        else:
            hg = h.matvec(g)
        if stop is not None and stop():
            break
        if abs(f_old - f) <= ftol * max(abs(f), 1e-300):
            break
        hist.append(f)
        if fdec > 0 and len(hist) > window and hist[-1 - window] - f < fdec:
            break
    if out is not None:
        out["h"] = h
    return x, nit
