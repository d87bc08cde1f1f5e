"""The closed loop of robust stability analysis: ``M11`` and its closure by ``Delta``.

``M11 = (A, B1, C1, D11)`` evaluated over frequency (the package's one kernel,
`flexsat.lti.freqresp.FrequencyEvaluator`; ``w = 0`` by a real LU so that ``M11(0)`` is
exactly real, as the bounds there assume), and the closed-loop
state matrix ``A + B1 Delta (I - D11 Delta)^-1 C1`` with its spectral abscissa and the
gradient of a pole over the parameters (used by :mod:`flexsat.robust._worstcase`).
"""

from __future__ import annotations

import control
import numpy as np
import scipy.linalg as sla

from flexsat.lti.freqresp import FrequencyEvaluator

__all__ = ["_Loop"]


class _Loop:
    """``M11 = (A, B1, C1, D11)`` and its closure by ``Delta = diag(delta_i I_ri)``."""

    def __init__(self, m: control.StateSpace, sizes: np.ndarray):
        nd = int(sizes.sum())
        self.a = np.asarray(m.A, dtype=float)
        self.b = np.asarray(m.B, dtype=float)[:, :nd]
        self.c = np.asarray(m.C, dtype=float)[:nd, :]
        self.d = np.asarray(m.D, dtype=float)[:nd, :nd]
        self.sizes = sizes
        self.rep = np.repeat(np.arange(len(sizes)), sizes)
        self.first = np.concatenate([[0], np.cumsum(sizes)[:-1]])  # first channel of each
        self.nd = nd
        self.nx = self.a.shape[0]
        self._evaluator = None
        self._groups = None

    def __getstate__(self) -> dict:
        # the frequency evaluator is a cache (rebuilt on demand), not shipped to workers
        state = dict(self.__dict__)
        state["_evaluator"] = None
        return state

    def block_groups(self) -> dict:
        """Channels of the repeated blocks grouped by size, and the off-block mask."""
        if self._groups is None:
            by_size = [self.first[self.sizes == k][:, None] + np.arange(k)[None, :]
                       for k in np.unique(self.sizes)]
            mask = self.rep[:, None] != self.rep[None, :]
            self._groups = {"by_size": by_size, "off_block": mask}
        return self._groups

    def freqresp(self, omega: np.ndarray) -> np.ndarray:
        """``M11(j omega_k)``, shape ``(len(omega), nd, nd)``; ``D11`` at ``inf``."""
        omega = np.atleast_1d(np.asarray(omega, dtype=float))
        if self.nx == 0:
            return np.broadcast_to(self.d, (omega.size, self.nd, self.nd)).astype(complex)
        if self._evaluator is None:
            self._evaluator = FrequencyEvaluator(abcd=(self.a, self.b, self.c, self.d))
        out = np.empty((omega.size, self.nd, self.nd), dtype=complex)
        at_inf = np.isinf(omega)  # M11(j inf) = D11
        out[at_inf] = self.d
        dc = omega == 0
        if np.any(dc):  # exactly real: a real LU solve
            out[dc] = self.c @ np.linalg.solve(-self.a, self.b) + self.d
        rest = ~dc & ~at_inf
        if np.any(rest):
            out[rest] = self._evaluator(omega[rest])
        return out

    def closed(self, delta: np.ndarray):
        """Closed-loop state matrix, ``B~``, ``C~``; None if ``I - D11 Delta`` is singular."""
        out = self._closure(delta)
        if out is None:
            return None
        acl, ct, lu, bd = out
        # B (I - Delta D)^-1 = B + B Delta (I - D Delta)^-1 D
        bt = self.b + bd @ sla.lu_solve(lu, self.d, check_finite=False)
        return acl, bt, ct

    def state_matrix(self, delta: np.ndarray) -> np.ndarray | None:
        """Return the closed-loop state matrix of `closed` alone (None if ill-posed).

        The stability tests need only it: ``B~`` costs one more ``nd x nd`` solve and
        product (152 channels: about as much as the state matrix itself).
        """
        out = self._closure(delta)
        return None if out is None else out[0]

    def _closure(self, delta: np.ndarray):
        """Return ``(A~, C~, LU of I - D11 Delta, B Delta)``, or None if ill-posed."""
        dvec = delta[self.rep]
        lhs = np.eye(self.nd) - self.d * dvec[None, :]
        try:
            lu = sla.lu_factor(lhs, check_finite=False)
        except (ValueError, sla.LinAlgError):
            return None
        if np.min(np.abs(np.diag(lu[0]))) < 1e-13 * max(1.0, np.abs(lhs).max()):
            return None
        ct = sla.lu_solve(lu, self.c, check_finite=False)  # (I - D Delta)^-1 C
        bd = self.b * dvec[None, :]
        return self.a + bd @ ct, ct, lu, bd

    def abscissa(self, delta: np.ndarray) -> float:
        """Spectral abscissa of the closed loop (``inf`` if ill-posed)."""
        acl = self.state_matrix(delta)
        if acl is None:
            return np.inf
        if self.nx == 0:
            return -np.inf
        return float(np.max(np.linalg.eigvals(acl).real))

    def abscissa_grad(self, delta: np.ndarray):
        """Spectral abscissa of the closed loop and its gradient over the parameters."""
        out = self.pole_grad(delta)
        return None if out is None else (float(out[0].real), out[1])

    def pole_grad(self, delta: np.ndarray, target: complex | None = None):
        """Return a closed-loop pole and the gradient of its real part over the parameters.

        The pole is the rightmost one, or the one nearest ``target`` (to follow a pole);
        ``d Re(lambda) / d delta_i = Re(y^H B~ E_i C~ x) / y^H x`` with ``E_i`` the
        channels of parameter ``i``. None if the loop is ill-posed or has no state.
        """
        out = self.closed(delta)
        if out is None or self.nx == 0:
            return None
        acl, bt, ct = out
        lam, yl, xr = sla.eig(acl, left=True, right=True)
        k = int(np.argmax(lam.real) if target is None else np.argmin(np.abs(lam - target)))
        y, x = yl[:, k], xr[:, k]
        yx = np.vdot(y, x)
        if yx == 0:
            return None
        per = (y.conj() @ bt) * (ct @ x) / yx
        grad = np.bincount(self.rep, weights=per.real, minlength=len(self.sizes))
        return lam[k], grad
