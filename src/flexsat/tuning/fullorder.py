"""Full-order H-infinity synthesis (the reference optimum for structured designs).

Wraps SLICOT SB10AD (through slycot, as python-control's ``hinfsyn`` does), which
implements the Glover-Doyle (1988) Riccati formulas with gamma iteration (bisection then
scan) for the plant

    dx = A x + B1 w + B2 u,   z = C1 x + D11 w + D12 u,   y = C2 x + D21 w + D22 u.

SB10AD (bisection on gamma, ``job=1``) needs (A1) ``(A, B2)`` stabilisable and
``(C2, A)`` detectable, (A2) ``D12`` of full column rank and ``D21`` of full row rank,
(A3)-(A4) no invariant zeros of ``(A, B2, C1, D12)`` and ``(A, B1, C2, D21)`` on the
imaginary axis. (A2) is checked here before the call; the others are reported from
SB10AD's error codes. Many COMPleib plants violate (A2) (e.g. ``D21 = 0``); the LMI
formulation (Gahinet and Apkarian 1994) has no such condition but is not implemented
here.
"""

from __future__ import annotations

from typing import NamedTuple

import control
import numpy as np

from flexsat.lti._threads import blas_threads
from flexsat.lti.convert import as_statespace
from flexsat.lti.norms import hinfnorm

__all__ = ["hinfsyn", "HinfsynResult", "HinfsynError"]


class HinfsynError(ValueError):
    """Full-order synthesis is not possible: a rank condition fails or SB10AD fails."""


class HinfsynResult(NamedTuple):
    """Result of :func:`hinfsyn`.

    Attributes
    ----------
    controller : control.StateSpace
        The full-order controller (``nmeas`` inputs, ``ncon`` outputs).
    closed_loop : control.StateSpace
        The closed loop from ``w`` to ``z``.
    gamma : float
        H-infinity norm of the closed loop, recomputed by :func:`flexsat.hinfnorm`.
    gamma_estimate : float
        SB10AD's estimate of the optimal gamma (the level it synthesised at).
    rcond : numpy.ndarray
        SB10AD's reciprocal condition estimates (control and measurement
        transformations, X and Y Riccati equations).
    success : bool
        Whether the closed loop is stable with a norm at most SB10AD's level
        ``gamma_estimate`` (within ``1e-6`` relative): the Riccati solutions were
        accurate. (Failures of SB10AD itself raise :class:`HinfsynError`.)
    message : str
        A sentence saying how the synthesis ended.
    """

    controller: control.StateSpace
    closed_loop: control.StateSpace
    gamma: float
    gamma_estimate: float
    rcond: np.ndarray
    success: bool = True
    message: str = ""

    def __repr__(self) -> str:
        return (f"HinfsynResult(gamma={self.gamma:.6g}, gamma_estimate="
                f"{self.gamma_estimate:.6g}, success={self.success}, controller states="
                f"{self.controller.nstates})")


_SB10AD_INFO = {
    1: "the matrix [A - j w I, B2; C1, D12] has not full column rank (A3): invariant "
       "zero of (A, B2, C1, D12) on the imaginary axis",
    2: "the matrix [A - j w I, B1; C2, D21] has not full row rank (A4): invariant zero of "
       "(A, B1, C2, D21) on the imaginary axis",
    3: "D12 is not of full column rank (A2)",
    4: "D21 is not of full row rank (A2)",
    5: "the SVD algorithm did not converge",
    6: "the controller is not admissible (gamma too small)",
    7: "the X-Riccati equation was not solved successfully (stabilisability (A1)?)",
    8: "the Y-Riccati equation was not solved successfully (detectability (A1)?)",
    9: "the determinant of I + D22 Dk is zero",
    10: "the closed-loop system is unstable for every gamma tried",
}


@blas_threads()
def hinfsyn(plant: control.StateSpace, nmeas: int, ncon: int, *,
            gtol: float = 1e-8) -> HinfsynResult:
    """Optimal full-order H-infinity controller of a partitioned plant (SLICOT SB10AD).

    Parameters
    ----------
    plant : control.StateSpace
        Continuous-time plant; the last ``nmeas`` outputs are measurements and the last
        ``ncon`` inputs controls.
    nmeas, ncon : int
        Numbers of measurements and controls.
    gtol : float, optional
        Relative accuracy of SB10AD's gamma iteration.

    Returns
    -------
    HinfsynResult
        Controller, closed loop, its norm and SB10AD's diagnostics.

    Raises
    ------
    TypeError
        If ``plant`` is not a ``control.StateSpace``.
    ValueError
        On bad dimensions.
    HinfsynError
        If a rank condition of SB10AD fails (checked first for (A2)) or SB10AD fails.
    """
    plant = as_statespace(plant, "plant")  # a TransferFunction is realised
    if not isinstance(plant, control.StateSpace):
        raise TypeError(f"plant must be a control.StateSpace, got {type(plant).__name__}")
    if plant.dt not in (0, None):
        raise ValueError("plant must be continuous time")
    for label, val in (("nmeas", nmeas), ("ncon", ncon)):
        if isinstance(val, bool) or not isinstance(val, int | np.integer) or val < 1:
            raise ValueError(f"{label} must be a positive integer, got {val!r}")
    A, B, C, D = (np.asarray(M, dtype=float) for M in (plant.A, plant.B, plant.C, plant.D))
    n, m, p = A.shape[0], B.shape[1], C.shape[0]
    nw, nz = m - ncon, p - nmeas
    if nw < 1 or nz < 1:
        raise ValueError(f"plant has {m} inputs and {p} outputs: it needs more than "
                         f"ncon={ncon} inputs and nmeas={nmeas} outputs")
    if nz < ncon:
        raise HinfsynError(f"SB10AD rank condition (A2) fails: D12 ({nz} x {ncon}) cannot "
                           f"have full column rank with fewer performance outputs ({nz}) "
                           f"than controls ({ncon})")
    if nw < nmeas:
        raise HinfsynError(f"SB10AD rank condition (A2) fails: D21 ({nmeas} x {nw}) cannot "
                           f"have full row rank with fewer performance inputs ({nw}) than "
                           f"measurements ({nmeas})")
    D12 = D[:nz, nw:]
    D21 = D[nz:, :nw]
    tol = max(D.shape) * np.finfo(float).eps * max(1.0, float(np.linalg.norm(D, 2)))
    r12 = int(np.sum(np.linalg.svd(D12, compute_uv=False) > 1e3 * tol))
    r21 = int(np.sum(np.linalg.svd(D21, compute_uv=False) > 1e3 * tol))
    if r12 < ncon:
        raise HinfsynError(f"SB10AD rank condition (A2) fails: D12 has rank {r12} < "
                           f"ncon = {ncon} (not full column rank)")
    if r21 < nmeas:
        raise HinfsynError(f"SB10AD rank condition (A2) fails: D21 has rank {r21} < "
                           f"nmeas = {nmeas} (not full row rank)")
    try:
        from slycot import sb10ad
        from slycot.exceptions import SlycotError
    except ImportError as exc:  # pragma: no cover - slycot is a dependency
        raise HinfsynError("slycot (SLICOT SB10AD) is not available") from exc
    # SB10AD bisects from the initial gamma; a huge start (python-control uses 1e100)
    # costs seconds of ill-conditioned Riccati solves, so start from moderate upper
    # bounds and enlarge them while SB10AD reports that gamma is too small.
    scale = max(1.0, float(np.linalg.norm(D, 2)))
    out, last = None, None
    for gamma0 in (1e3 * scale, 1e6 * scale, 1e10 * scale, 1e100):
        try:
            # job=1: bisection only (the scan of job=3, python-control's default, can
            # loop for a very long time on plants such as COMPleib REA4)
            out = sb10ad(n, m, p, ncon, nmeas, gamma0, A, B, C, D, job=1, gtol=gtol)
            break
        except SlycotError as exc:
            last = exc
            if getattr(exc, "info", None) in (1, 2, 3, 4, 5, 9):
                break
    if out is None:
        info = getattr(last, "info", None)
        why = _SB10AD_INFO.get(info, str(last))
        raise HinfsynError(f"SB10AD failed (info = {info}): {why}") from last
    gam_est, Ak, Bk, Ck, Dk, Ac, Bc, Cc, Dc, rcond = out
    K = control.ss(Ak, Bk, Ck, Dk, name="K")
    CL = control.ss(Ac, Bc, Cc, Dc, name="CL")
    gamma = hinfnorm(CL).gamma
    if not np.isfinite(gamma):
        raise HinfsynError("SB10AD returned a controller whose closed loop is not stable")
    success = bool(gamma <= gam_est * (1 + 1e-6))
    if success:
        message = (f"SB10AD: optimal level {gam_est:.6g} (bisection, gtol {gtol:g}); "
                   f"closed-loop norm {gamma:.6g}")
    else:
        message = (f"SB10AD's controller gives a closed-loop norm {gamma:.6g} above its "
                   f"level {gam_est:.6g}: inaccurate Riccati solutions (rcond "
                   f"{np.min(rcond):.2g}); try a smaller gtol or a regularised plant")
    return HinfsynResult(K, CL, float(gamma), float(gam_est), np.asarray(rcond), success,
                         message)
