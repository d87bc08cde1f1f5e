"""Typed results of the design study: what each design was tuned and checked against.

The report (`flexsat.report`) and the figures (`flexsat.plots`) draw from these objects
only: every curve and number they show was computed by the study and is carried here,
so that the report cannot silently fork from the study's choices.

- `RolloffTemplate`: the roll-off template of one axis (paper eq. 22), the very object
  from which the study built the roll-off channels of the synthesis.
- `AxisLoop`: the SISO loop of one axis with its margins (Fig. 12, 14).
- `TimeResponse`: the time-domain check of a design (Fig. 13, 18) and its figures of merit.
- `DesignResult`: one synthesis, its standard problems, closed loops, checks.
- `WorstCase`, `RobustnessAnalysis`, `RobustnessStep`: the worst-case loop (Fig. 10).
- `StudyResult`: the whole study.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import ClassVar

import control
import numpy as np

from flexsat.aocs.margins import LoopMargins
from flexsat.aocs.problems import StandardProblem
from flexsat.aocs.weights import AxisSpec

__all__ = [
    "RolloffTemplate",
    "AxisLoop",
    "AxisController",
    "TimeResponse",
    "DesignResult",
    "WorstCaseParameter",
    "WorstCase",
    "MuCurves",
    "RobustnessAnalysis",
    "RobustnessStep",
    "StudyResult",
]


@dataclass(frozen=True)
class RolloffTemplate:
    """Roll-off templates of one axis controller, input by input (paper eq. 22).

    ``Wu_j(s) = sqrt(2) K_I,j (s / (100 w_cut) + 1) / (s / w_cut + 1)`` for the attitude
    (``j = 0``) and rate (``j = 1``) inputs; the synthesis bounds ``|K_j / Wu_j|``.

    Parameters
    ----------
    axis : str
        ``"x"``, ``"y"`` or ``"z"``.
    w_cut : float
        Roll-off frequency (rad/s).
    static_gains : tuple of float
        ``(K_I,theta, K_I,omega)`` in N m/rad and N m s/rad.
    gain_sources : tuple of str
        Where each ``K_I`` comes from (``"PD gain"`` or ``"low-order design"``).
    """

    axis: str
    w_cut: float
    static_gains: tuple[float, float]
    gain_sources: tuple[str, str] = ("PD gain", "PD gain")
    formula: ClassVar[str] = "Wu(s) = sqrt(2) K_I (s / (100 w_cut) + 1) / (s / w_cut + 1)"

    def response(self, omega: np.ndarray) -> np.ndarray:
        """Return ``Wu_j(j omega)``, shape ``(2, len(omega))`` (attitude, rate input).

        Parameters
        ----------
        omega : ndarray
            Frequencies (rad/s).

        Returns
        -------
        ndarray
            Complex template values.
        """
        s = 1j * np.asarray(omega, dtype=float)
        shape = (s / (100.0 * self.w_cut) + 1.0) / (s / self.w_cut + 1.0)
        return np.sqrt(2.0) * np.asarray(self.static_gains)[:, None] * shape[None, :]

    def to_dict(self) -> dict:
        """Plain data: the formula, ``w_cut`` and ``K_I`` per input."""
        return {"axis": self.axis, "formula": self.formula, "w_cut_rad_s": self.w_cut,
                "K_I": {"theta": self.static_gains[0], "omega": self.static_gains[1]},
                "K_I_source": {"theta": self.gain_sources[0], "omega": self.gain_sources[1]}}


@dataclass(frozen=True)
class AxisLoop:
    """The open loop of one axis, broken at its control torque, and its margins.

    Parameters
    ----------
    axis : str
        ``"x"``, ``"y"`` or ``"z"``.
    loop : control.StateSpace
        SISO loop ``L_i`` (negative-feedback convention), other axes closed.
    margins : LoopMargins
        Gain, phase and delay margins with their crossovers.
    crossover_modes : tuple of float
        Natural frequencies (rad/s) of lightly damped loop poles (damping < 0.1) within
        10 % of a gain crossover: the loop crosses 0 dB on a flexible mode there.
    """

    axis: str
    loop: control.StateSpace
    margins: LoopMargins
    crossover_modes: tuple[float, ...] = ()


@dataclass(frozen=True)
class AxisController:
    """One axis controller ``[K_theta, K_omega]`` as transfer functions (gain, zeros, poles).

    Parameters
    ----------
    axis : str
        ``"x"``, ``"y"`` or ``"z"``.
    inputs : tuple of str
        ``("theta", "omega")``.
    gains, zeros, poles : tuple
        Per input: the high-frequency gain of the zero-pole-gain form, its zeros and the
        common poles (rad/s).
    static_gains : tuple of float
        ``K_j(0)`` per input.
    realization : tuple of ndarray
        ``(A, B, C, D)`` of the axis block, balanced by a diagonal similarity
        (`scipy.linalg.matrix_balance`).
    """

    axis: str
    inputs: tuple[str, str]
    gains: tuple[float, float]
    zeros: tuple[tuple[complex, ...], tuple[complex, ...]]
    poles: tuple[complex, ...]
    static_gains: tuple[float, float]
    realization: tuple = ()


@dataclass(frozen=True)
class TimeResponse:
    """The time-domain check of a design (paper Fig. 13, 18) with its figures of merit.

    Parameters
    ----------
    data : control.TimeResponseData
        Outputs ``theta_x, theta_y, theta_z`` (deg) and ``u_x, u_y, u_z`` (N m).
    wheel_momentum : ndarray
        ``h_i(t) = -int_0^t u_i dt`` (N m s), shape ``(3, nt)``: the momentum the reaction
        wheels take to apply the control torque.
    peak_initial_deg : ndarray
        Largest ``|theta_i|`` before the torque pulse, per axis.
    peak_after_pulse_deg : ndarray
        Largest ``|theta_i|`` from the pulse on, per axis.
    settling_time_s : ndarray
        Time after which ``|theta_i|`` stays below ``settling_band`` times the initial error
        until the pulse (``inf`` if never), per axis.
    settling_band : float
        Relative band of the settling time (0.05: 5 %).
    final_deg : ndarray
        ``theta_i`` at the last time point.
    torque_start_s : float
        Start of the torque pulse.
    """

    data: control.TimeResponseData
    wheel_momentum: np.ndarray
    peak_initial_deg: np.ndarray
    peak_after_pulse_deg: np.ndarray
    settling_time_s: np.ndarray
    settling_band: float
    final_deg: np.ndarray
    torque_start_s: float

    def to_dict(self) -> dict:
        """Plain data of the figures of merit (not the samples)."""
        return {"peak_initial_deg": self.peak_initial_deg.tolist(),
                "peak_after_pulse_deg": self.peak_after_pulse_deg.tolist(),
                "settling_time_s": [_num(x) for x in self.settling_time_s],
                "settling_band": self.settling_band,
                "final_deg": self.final_deg.tolist(),
                "peak_torque_nm": np.abs(self.data.outputs[3:6]).max(axis=1).tolist(),
                "peak_wheel_momentum_nms": np.abs(self.wheel_momentum).max(axis=1).tolist()}


@dataclass
class DesignResult:
    """One synthesis with everything it was designed and checked against.

    Parameters
    ----------
    name : str
        Which design (``"nominal"``, ``"challenging"``, ...).
    role : str
        ``"full-order reference"``, ``"nominal"``, ``"challenging low order"``,
        ``"challenging"`` or ``"worst-case redesign"``.
    method : str
        ``"hinfstruct"`` or ``"hinfsyn"``.
    order_per_axis : int or None
        Controller order per axis (None for full order).
    specs : list of AxisSpec
        Bandwidth (rad/s), damping and inertia per axis.
    problems : list of StandardProblem
        The standard problems the design was tuned against (their ``name`` labels the
        channels: ``performance``, ``rolloff``, ``worst case k``).
    templates : list of RolloffTemplate or None
        The roll-off templates of the ``rolloff`` problem, per axis.
    gamma : float
        Objective reported by the solver.
    gamma_check : float
        Largest channel norm recomputed with `flexsat.hinfnorm` on the closed loops.
    channel_norms : dict
        Recomputed norm per channel label (``problem`` or ``problem[channel]``).
    time_s : float
        Synthesis wall-clock time.
    controller : control.StateSpace or None
        The controller (3 x 6), None when the synthesis failed.
    stable : bool
        Every closed loop stable (poles recomputed).
    controller_stable : bool
        The controller's own poles in the open left half-plane.
    stable_controller_required : bool
        Whether the synthesis constrained the controller to be stable.
    closed_loops : dict
        Problem name to closed loop ``F_l(P, K)`` (all exogenous inputs and performance
        outputs).
    axis_loops : list of AxisLoop
        The axis loops of the first (performance) problem.
    controllers : list of AxisController
        The controller per axis as transfer functions.
    untuned_norms : dict
        Norms on templates the design was not tuned for (channel label to value).
    response : TimeResponse or None
        Time-domain check on the full-order model.
    upper_bound : bool
        The reported gamma bounds the problem's optimum from above only (full-order
        design of a regularised plant).
    worst_case_gains : dict
        Channel label to its worst case over the box (`flexsat.aocs.worst_case_gains.
        worst_case_channel_gains`: ``nominal``, ``lower``, ``upper``, ``certified``,
        ``critical_frequency``, ``worst_case_values``, ...), when the study asked for it.
    note : str
        Stop reason, or why it failed.
    success : bool
        The synthesis returned a controller that stabilises every design model.
    message : str
        Outcome in words.
    """

    name: str
    role: str
    method: str
    order_per_axis: int | None
    specs: list[AxisSpec]
    problems: list[StandardProblem]
    templates: list[RolloffTemplate] | None
    gamma: float
    gamma_check: float
    channel_norms: dict
    time_s: float
    controller: control.StateSpace | None
    stable: bool
    controller_stable: bool
    stable_controller_required: bool = False
    closed_loops: dict = field(default_factory=dict)
    axis_loops: list[AxisLoop] = field(default_factory=list)
    controllers: list[AxisController] = field(default_factory=list)
    untuned_norms: dict = field(default_factory=dict)
    response: TimeResponse | None = None
    upper_bound: bool = False
    worst_case_gains: dict = field(default_factory=dict)
    note: str = ""
    success: bool = True
    message: str = ""

    @property
    def margins(self) -> list[dict]:
        """Per axis: gain, phase and delay margins and crossovers (plain data)."""
        return [_margin_dict(a) for a in self.axis_loops]

    @property
    def meets_specification(self) -> bool:
        """``gamma_check <= 1``: every channel within its template."""
        return bool(self.gamma_check <= 1.0)

    def __repr__(self) -> str:
        return (f"DesignResult({self.name!r}, gamma={self.gamma_check:.4g}, "
                f"stable={self.stable}, order_per_axis={self.order_per_axis})")


@dataclass(frozen=True)
class WorstCaseParameter:
    """One parameter of a worst-case perturbation.

    Parameters
    ----------
    name : str
        Parameter address (e.g. ``main_body.inertia[0,0]``).
    nominal : float
        Nominal value.
    value : float
        Worst-case value.
    delta : float
        Normalised deviation (``|delta| <= 1`` inside the box).
    """

    name: str
    nominal: float
    value: float
    delta: float

    @property
    def change_percent(self) -> float:
        """Change from the nominal value in % (nan for a zero nominal)."""
        return 100.0 * (self.value - self.nominal) / self.nominal if self.nominal else math.nan


@dataclass(frozen=True)
class WorstCase:
    """A verified destabilising perturbation of the uncertainty box.

    Parameters
    ----------
    scale : float
        ``max |delta|``: the box scale at which the perturbation destabilises the loop
        (the margin's upper bound). Above 1 it lies outside the box.
    frequency : float
        Frequency (rad/s) of the closed-loop pole it puts on the imaginary axis (``inf``
        when the loop becomes ill-posed).
    parameters : list of WorstCaseParameter
        Sorted by decreasing ``|delta|``.
    edge : list of WorstCaseParameter
        The same direction scaled to the box edge (``max |delta| = 1``).
    """

    scale: float
    frequency: float
    parameters: list[WorstCaseParameter]
    edge: list[WorstCaseParameter]

    @property
    def inside_box(self) -> bool:
        """Whether the perturbation lies inside the box (``scale <= 1``)."""
        return bool(self.scale <= 1.0)

    def values(self) -> dict[str, float]:
        """Parameter values by name."""
        return {p.name: p.value for p in self.parameters}

    def edge_values(self) -> dict[str, float]:
        """Parameter values by name of the direction scaled to the box edge."""
        return {p.name: p.value for p in self.edge}


@dataclass(frozen=True)
class MuCurves:
    """Bounds of mu over frequency (paper Fig. 19, 20).

    Parameters
    ----------
    omega : ndarray
        Frequencies (rad/s).
    lower, upper : ndarray
        Lower (verified perturbations; 0 where none was found) and upper bounds.
    upper_converged : ndarray of bool, optional
        Per point, whether ``upper`` is the converged D, G bound or only a certificate
        (a solve stopped at the level the analysis needed: mu may lie far below it);
        `flexsat.robust.MuCurve`. None: not recorded (all drawn as bounds).
    """

    omega: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    upper_converged: np.ndarray | None = None

    @property
    def peak_frequency(self) -> float:
        """Frequency of the largest upper bound (rad/s)."""
        if self.omega.size == 0:
            return math.nan
        return float(self.omega[int(np.argmax(self.upper))])


@dataclass(frozen=True)
class RobustnessAnalysis:
    """Robust stability of one design on the uncertainty box (`flexsat.robstab`).

    Parameters
    ----------
    label : str
        Name of the analysis.
    design : str
        Name of the design analysed.
    margin_lower, margin_upper : float
        Bounds of the robust stability margin (box scale at which stability is lost).
    certified : bool
        The frequency axis is covered by certified intervals (the lower bound is proven).
    margin_goal : float or None
        The goal given to `flexsat.robstab`: bounds are refined only as far as proving
        (or disproving) it, so a proven lower bound sits near the goal, not at the
        design's margin. None: tightest bounds.
    worst_case : WorstCase or None
        The destabilising perturbation found.
    mu : MuCurves
        Bounds over frequency.
    delta_size : int
        Size of the Delta block.
    time_s : float
        Analysis time.
    message : str
        `flexsat.robstab`'s summary.
    box_scale : float
        Scale of the uncertainty box analysed (1: the description's box).
    """

    label: str
    design: str
    margin_lower: float
    margin_upper: float
    certified: bool
    margin_goal: float | None
    worst_case: WorstCase | None
    mu: MuCurves
    delta_size: int
    time_s: float
    message: str
    box_scale: float = 1.0

    @property
    def robustly_stable(self) -> bool:
        """Proven robustly stable on the box (certified lower bound above 1)."""
        return bool(self.margin_lower > 1.0 and self.certified)

    @property
    def lower_bound_is_goal_limited(self) -> bool:
        """The lower bound is where the proof of ``margin_goal`` stopped, not the margin."""
        return bool(self.margin_goal is not None and self.margin_lower >= self.margin_goal)

    @property
    def lower_bound_is_unrefined(self) -> bool:
        """The goal was disproved: the lower bound is valid but was not refined.

        The study's analyses call `flexsat.robstab` with ``refine_disproved=False``: once a
        verified perturbation smaller than ``margin_goal`` is found, the decision is
        taken, and the mu upper bounds are solved only as far as a valid bound needs.
        """
        return bool(self.margin_goal is not None and self.margin_upper < self.margin_goal)

    @property
    def critical_frequency(self) -> float:
        """Frequency of the worst case's pole on the imaginary axis (nan without one)."""
        return self.worst_case.frequency if self.worst_case is not None else math.nan


@dataclass(frozen=True)
class RobustnessStep:
    """One pass of the worst-case loop (Fig. 10): analysis, decision, redesign.

    Parameters
    ----------
    analysis : RobustnessAnalysis
        The analysis of the current design.
    decision : str
        What the loop decided from it.
    redesign : str or None
        Name of the design produced against the worst case (a key of
        ``StudyResult.designs``), None when the loop stopped.
    """

    analysis: RobustnessAnalysis
    decision: str
    redesign: str | None = None


@dataclass
class StudyResult:
    """Everything the report shows (see `flexsat.report`).

    Parameters
    ----------
    config : StudyConfig
        The study that was run.
    spacecraft : Spacecraft
        The (possibly mode-truncated) description.
    model : control.StateSpace
        Angular model.
    summary : dict
        `flexsat.spacecraft.summary.summarize` of the spacecraft (masses, inertias, modes,
        uncertainty box).
    designs : dict
        Name to `DesignResult`, in the order they were computed.
    robustness : list of RobustnessStep
        The worst-case loop, in order.
    final : str
        Name of the design the study concludes on.
    timings : dict
        Step name to seconds.
    conclusion : str
        Plain statement of the outcome.
    success : bool
        Every design step returned a stabilising controller.
    message : str
        Short outcome.
    """

    config: object
    spacecraft: object
    model: control.StateSpace
    summary: dict
    designs: dict[str, DesignResult] = field(default_factory=dict)
    robustness: list[RobustnessStep] = field(default_factory=list)
    final: str = "nominal"
    timings: dict = field(default_factory=dict)
    conclusion: str = ""
    success: bool = True
    message: str = ""

    @property
    def specs(self) -> dict[str, list[AxisSpec]]:
        """Specifications by design role (``nominal``, ``challenging``), rad/s."""
        out: dict[str, list[AxisSpec]] = {}
        for d in self.designs.values():
            if d.role == "worst-case redesign":  # the specs of the design it redesigns
                continue
            key = "nominal" if d.role in ("nominal", "full-order reference") else "challenging"
            out.setdefault(key, d.specs)
        return out

    @property
    def widened_analyses(self) -> list[RobustnessAnalysis]:
        """The analyses on a box other than the first analysis's (``robustness.widen_box``)."""
        if not self.robustness:
            return []
        first = self.robustness[0].analysis.box_scale
        return [s.analysis for s in self.robustness if s.analysis.box_scale != first]

    def design(self, name: str | None = None) -> DesignResult:
        """Return a design with a controller (default: the final one).

        Parameters
        ----------
        name : str, optional
            A key of ``designs``; default ``final``.

        Returns
        -------
        DesignResult
            The design.

        Raises
        ------
        ValueError
            If there is no such design or its synthesis gave no controller.
        """
        name = self.final if name is None else name
        if name not in self.designs:
            raise ValueError(f"design: {name!r} is not a design of the study "
                             f"(known: {list(self.designs)})")
        d = self.designs[name]
        if d.controller is None:
            raise ValueError(f"design: {name!r} has no controller (its synthesis failed)")
        return d

    @property
    def responses(self) -> dict[str, control.TimeResponseData]:
        """Design name to its time response data."""
        return {n: d.response.data for n, d in self.designs.items() if d.response is not None}

    def __repr__(self) -> str:
        return (f"StudyResult({getattr(self.config, 'name', '')!r}, final={self.final!r}, "
                f"designs={list(self.designs)}, success={self.success})")


def _num(x):
    """Return a JSON-ready float (``inf``/``nan`` as strings)."""
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else ("inf" if x > 0 else ("-inf" if x < 0 else "nan"))


def _margin_dict(a: AxisLoop) -> dict:
    m = a.margins
    return {"axis": a.axis, "gain_margin_db": m.gain_margin_db,
            "phase_margin_deg": m.phase_margin_deg, "delay_margin_s": m.delay_margin,
            "gain_crossover_rad_s": m.gain_crossover,
            "phase_crossover_rad_s": m.phase_crossover,
            "gain_crossovers_rad_s": list(m.gain_crossovers),
            "phase_crossovers_rad_s": list(m.phase_crossovers),
            "crossover_on_flexible_mode_rad_s": list(a.crossover_modes)}
