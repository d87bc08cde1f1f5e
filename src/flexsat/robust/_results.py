"""Result types of :func:`flexsat.robstab`."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

__all__ = ["Margin", "MuCurve", "RobstabResult"]


class Margin(NamedTuple):
    """Bounds of the robust stability margin (1 / peak mu, in units of the box)."""

    lower: float
    upper: float


@dataclass
class MuCurve:
    """mu bounds over frequency.

    ``upper`` is the certified upper bound at each grid point (with a margin goal only as
    tight as proving the goal needs); ``lower`` the verified real-mu lower bound there
    (a perturbation with ``det(I - M11(jw) Delta) = 0`` was found and checked), 0 where
    none was found. ``1 / max(lower)`` bounds the margin from above.

    ``upper_converged`` says, per point, whether ``upper`` is the solver's converged
    value (the best D, G scalings found at its tolerance: close to mu where the D, G
    bound is tight) or only a certificate: a solve stopped once the bound was below what
    the analysis needed (the goal's level, or a fraction of the peak), or a short
    rough-pass solve. There the value of mu may lie far below ``upper`` (on spacecraft
    A's nominal loop at 11.6 rad/s: ``upper`` 0.886 stopped at the goal's level, 0.110
    from a 3000-iteration cold solve, lower bound 0.100).
    """

    omega: np.ndarray
    upper: np.ndarray
    lower: np.ndarray
    upper_converged: np.ndarray | None = None


@dataclass
class RobstabResult:
    """Result of :func:`robstab`.

    Attributes
    ----------
    margin : Margin
        ``(lower, upper)``; ``lower > 1`` proves robust stability on the whole box.
    critical_frequency : float
        Frequency (rad/s) of the destabilising pole of ``worst_case`` (or of the mu peak);
        ``inf`` when the worst case makes the loop ill-posed.
    worst_case : dict or None
        ``normalized`` (delta by name, scaled to the margin), ``physical`` (values when the
        system gives them), ``poles`` (closed-loop poles with it), ``pole`` (the one on the
        imaginary axis), ``residual`` (``sigma_min(I - M11(j w_c) Delta)``). When
        ``I - D11 Delta`` is singular at the margin (a pole through infinity),
        ``ill_posed`` is True, ``pole`` is ``inf`` and ``poles`` are those just before.
    mu : MuCurve
        Bounds over frequency, for plotting.
    nominal_stable : bool
        Whether the nominal loop is stable (if not, the margin is 0).
    certified : bool
        True when the certified intervals cover ``[0, inf]`` (then ``margin.lower`` is proven).
    certified_intervals : list of tuple
        Frequency intervals on which ``mu <= certified_level`` is proven.
    certified_level : float
        The mu level certified on those intervals.
    message : str
        Summary in words.
    success : bool
        True when the margin's lower bound is proven (``certified``) and the nominal loop
        is stable; the message says what is missing otherwise.
    """

    margin: Margin
    critical_frequency: float
    worst_case: dict | None
    mu: MuCurve
    nominal_stable: bool
    certified: bool
    certified_intervals: list
    certified_level: float
    message: str
    info: dict = field(default_factory=dict)
    success: bool = False

    def __repr__(self) -> str:
        return (f"RobstabResult(margin=[{self.margin.lower:.6g}, {self.margin.upper:.6g}], "
                f"critical_frequency={self.critical_frequency:.6g}, certified="
                f"{self.certified}, success={self.success}, message={self.message!r})")

