"""One design step of the method: synthesis and its independent checks (METHOD.md s.3).

Shared by the study (`flexsat.aocs.study`) and the worst-case loop
(`flexsat.aocs.worst_case`), so that neither imports the other:

- `initial_controller`, `pick_start`, `warm_start`: the tunable controller and its
  initial value;
- `rolloff_templates`: the templates ``Wu`` of eq. 22 per axis and input, from which the
  roll-off channels of the synthesis are built (`rolloff_problem_of`);
- `structured_design` (`flexsat.hinfstruct`) and `full_order_design` (SB10AD), each
  returning a `DesignResult` that carries what the design was tuned and checked against:
  its standard problems, templates, closed loops, axis loops with margins and the
  controller per axis as transfer functions. Every number is recomputed independently
  of the optimiser (`flexsat.hinfnorm` on the closed loops, poles for stability).
"""

from __future__ import annotations

import contextlib
import math
import time
import warnings

import control
import numpy as np
import scipy.linalg as sla

from flexsat.aocs.analysis import attitude_response, axis_loop, closed_loop, response_summary
from flexsat.aocs.margins import loop_margins
from flexsat.aocs.problems import AXES, StandardProblem, rolloff_problem
from flexsat.aocs.results import AxisController, AxisLoop, DesignResult, RolloffTemplate
from flexsat.aocs.weights import AxisSpec, pd_gains
from flexsat.lti._threads import blas_threads

__all__ = [
    "initial_controller",
    "pick_start",
    "warm_start",
    "rolloff_templates",
    "rolloff_problem_of",
    "channel_norms",
    "check_design",
    "structured_design",
    "full_order_design",
    "regularized_plant",
    "evaluate_on_templates",
    "design_response",
]


def initial_controller(specs: list[AxisSpec], order: int, filter_frequency: list[float] | None
                       = None):
    """Return the tunable controller, one ``order``-state 1 x 2 block per axis.

    The initial value is the PD law of `pd_gains` on the attitude and rate measurements
    (exact on the rigid body). With ``filter_frequency`` (and ``order >= 2``) it is
    filtered by a second-order low-pass at that frequency (a roll-off start); otherwise
    the states start decoupled and stable, weakly coupled so that the optimiser sees a
    gradient on them. A low-pass near the first flexible modes destabilises them (the
    rate loop is collocated and loses its passivity with the filter's phase lag), so
    `pick_start` picks the filter frequency among candidates by the closed-loop norm.

    Parameters
    ----------
    specs : list of AxisSpec
        Per axis.
    order : int
        States per axis.
    filter_frequency : list of float, optional
        Low-pass frequency per axis (rad/s).

    Returns
    -------
    flexsat.tunable.Diagonal
        ``diag(K_x, K_y, K_z)``.
    """
    from flexsat.tunable import Diagonal
    from flexsat.tunable import StateSpace as TunableSS

    blocks = []
    for i, s in enumerate(specs):
        kp, kd = pd_gains(s)
        a = np.zeros((order, order))
        b = np.zeros((order, 2))
        c = np.zeros((1, order))
        d = np.zeros((1, 2))
        if order >= 2 and filter_frequency is not None:
            wr = filter_frequency[i]
            filt = control.ss(control.tf([wr**2], [1.0, 1.4 * wr, wr**2]))
            k = filt * control.ss([], [], [], np.array([[-kp, -kd]]))
            a[:2, :2], b[:2], c[:, :2] = k.A, k.B, k.C
            first = 2
        else:
            d[:] = [-kp, -kd]
            first = 0
        w0 = 10.0 * s.bandwidth
        for j in range(first, order):
            a[j, j] = -w0 * (1.0 + 0.5 * j)
            b[j] = 1e-3
            c[0, j] = 1e-3 * kp
        blocks.append(TunableSS(f"K_{AXES[i]}", order, 1, 2, value=(a, b, c, d)))
    return Diagonal(blocks)


def warm_start(blocks, controller: control.StateSpace) -> None:
    """Set a Diagonal of per-axis blocks from a block-diagonal controller (3 x 6)."""
    order = blocks.order // 3
    for i, blk in enumerate(blocks.blocks):
        sl = slice(i * order, (i + 1) * order)
        blk.set_value((controller.A[sl, sl], controller.B[sl, 2 * i: 2 * i + 2],
                       controller.C[i: i + 1, sl], controller.D[i: i + 1, 2 * i: 2 * i + 2]))


def rolloff_templates(specs: list[AxisSpec], w_cut: list[float],
                      low_order: control.StateSpace | None = None) -> list[RolloffTemplate]:
    """Return the roll-off templates of eq. 22, per axis, with their ``K_I``.

    ``K_I`` of eq. 22 is "the static gain needed for each coordinate to satisfy the
    disturbance rejection". The PD gains are a rigid-body estimate; on the flexible model
    the low-order design (no roll-off) may need a rate gain far above ``K_d`` (about
    20 ``K_d`` on X for spacecraft A), which a template at the PD gain forbids. So ``K_I``
    is, per input, the larger of the PD gain and ``|K(0)|`` of the low-order design.

    Parameters
    ----------
    specs : list of AxisSpec
        Per axis.
    w_cut : list of float
        Roll-off frequency per axis (rad/s).
    low_order : control.StateSpace, optional
        The low-order design (3 x 6, block diagonal).

    Returns
    -------
    list of RolloffTemplate
        One per axis.
    """
    g0 = None
    if low_order is not None:
        g0 = np.abs(np.asarray(low_order.dcgain(), dtype=float))
    out = []
    for i, s in enumerate(specs):
        pd = pd_gains(s)
        gains, sources = [], []
        for j in range(2):
            if g0 is not None and g0[i, 2 * i + j] > pd[j]:
                gains.append(float(g0[i, 2 * i + j]))
                sources.append("low-order design")
            else:
                gains.append(float(pd[j]))
                sources.append("PD gain")
        out.append(RolloffTemplate(AXES[i], float(w_cut[i]), (gains[0], gains[1]),
                                   (sources[0], sources[1])))
    return out


def rolloff_problem_of(specs: list[AxisSpec], templates: list[RolloffTemplate]
                       ) -> StandardProblem:
    """Build the roll-off channels (Fig. 9) from exactly these templates."""
    return rolloff_problem(specs, [t.w_cut for t in templates],
                           [t.static_gains for t in templates])


def channel_norms(prob: StandardProblem, controller: control.StateSpace):
    """Return the closed loop of ``prob`` with ``controller`` and its channel norms.

    One H-infinity norm per ``prob.channels`` entry, in that order (``inf`` for an
    unstable closed loop: `flexsat.hinfnorm` returns ``inf`` then).
    """
    from flexsat import hinfnorm

    cl = closed_loop(prob, controller)
    norms = [float(hinfnorm(control.ss(cl.A, cl.B[:, ins], cl.C[outs],
                                       cl.D[np.ix_(outs, ins)]))[0])
             for ins, outs in prob.channels]
    return cl, norms


def _worst_norm(problems: list[StandardProblem], tunable) -> float:
    """Return the largest channel norm of a tunable controller's value over the problems."""
    k = tunable.value
    return max((v for prob in problems for v in channel_norms(prob, k)[1]), default=0.0)


def pick_start(problems: list[StandardProblem], specs: list[AxisSpec], order: int,
               rolloff: list[float] | None, low_order: control.StateSpace | None = None):
    """Pick the initial controller of a design.

    Without roll-off: the PD start of `initial_controller`. With roll-off: the filter
    frequency of lowest worst channel norm among ``(1, 2, 4, 8) w_cut``; and, given the
    low-order design, that design per axis rolled off by a first-order low-pass at
    ``(1, 2, 4) w_cut`` plus weakly coupled extra states, kept when its worst channel
    norm is lower.

    Parameters
    ----------
    problems : list of StandardProblem
        The design models.
    specs : list of AxisSpec
        Per axis.
    order : int
        States per axis.
    rolloff : list of float or None
        Roll-off frequency per axis (rad/s).
    low_order : control.StateSpace, optional
        A stabilising low-order design (block diagonal), for the warm start.

    Returns
    -------
    flexsat.tunable.Diagonal
        The tunable controller at its initial value.
    """
    if rolloff is None or order < 2:
        return initial_controller(specs, order)
    cands = [initial_controller(specs, order, [f * r for r in rolloff])
             for f in (1.0, 2.0, 4.0, 8.0)]
    tunable = min(cands, key=lambda c: _worst_norm(problems, c))
    lo = low_order.nstates // 3 if low_order is not None else 0
    if low_order is None or order < lo + 1:
        return tunable
    best = (_worst_norm(problems, tunable), tunable)
    for factor in (1.0, 2.0, 4.0):
        cand = initial_controller(specs, order)
        for i, blk in enumerate(cand.blocks):
            sl = slice(i * lo, (i + 1) * lo)
            wf = factor * rolloff[i]
            k = control.ss(control.tf([wf], [1.0, wf])) * control.ss(
                low_order.A[sl, sl], low_order.B[sl, 2 * i:2 * i + 2],
                low_order.C[i:i + 1, sl], low_order.D[i:i + 1, 2 * i:2 * i + 2])
            a, b, c, d = (np.array(m, dtype=float) for m in blk.matrices())
            m = k.nstates
            a[:m, :] = 0.0
            a[:, :m] = 0.0
            a[:m, :m], b[:m], c[:, :m], d[:] = k.A, k.B, k.C, k.D
            try:
                blk.set_value((a, b, c, d))
            except ValueError:  # a defective start: keep the PD start
                break
        else:
            w = _worst_norm(problems, cand)
            if w < best[0]:
                best = (w, cand)
    return best[1]


def _crossover_modes(loop: control.StateSpace, crossovers) -> tuple[float, ...]:
    """Natural frequencies of lightly damped loop poles within 10 % of a gain crossover."""
    if not loop.nstates or not crossovers:
        return ()
    p = np.linalg.eigvals(loop.A)
    p = p[p.imag > 0]
    wn = np.abs(p)
    xi = -p.real / np.maximum(wn, 1e-300)
    light = wn[xi < 0.1]
    hits = {float(m) for w in crossovers for m in light if abs(m / w - 1.0) < 0.1}
    return tuple(sorted(hits))


def axis_controllers(controller: control.StateSpace, order_per_axis: int | None
                     ) -> list[AxisController]:
    """Return the controller per axis as transfer functions (block-diagonal realisation).

    Parameters
    ----------
    controller : control.StateSpace
        ``diag(K_x, K_y, K_z)`` (3 x 6), states grouped by axis.
    order_per_axis : int or None
        States per axis; None (a full-order controller, not block diagonal): empty list.

    Returns
    -------
    list of AxisController
        Zeros, poles and gain per input; a balanced realisation per axis.
    """
    if order_per_axis is None:
        return []
    out = []
    n = order_per_axis
    for i, ax in enumerate(AXES):
        sl = slice(i * n, (i + 1) * n)
        a = np.asarray(controller.A, float)[sl, sl]
        b = np.asarray(controller.B, float)[sl, 2 * i:2 * i + 2]
        c = np.asarray(controller.C, float)[i:i + 1, sl]
        d = np.asarray(controller.D, float)[i:i + 1, 2 * i:2 * i + 2]
        if n:
            _, (t, _) = sla.matrix_balance(a, permute=False, separate=True)
            a, b, c = a / t[:, None] * t[None, :], b / t[:, None], c * t[None, :]
        poles = tuple(np.linalg.eigvals(a)) if n else ()
        gains, zeros, statics = [], [], []
        for j in range(2):
            if n:
                tf = control.ss2tf(a, b[:, j:j + 1], c, d[:, j:j + 1])
                num = np.atleast_1d(np.asarray(tf.num[0][0], float))
                den = np.atleast_1d(np.asarray(tf.den[0][0], float))
                scale = np.abs(num).max() if num.size else 0.0
                nz = np.nonzero(np.abs(num) > 1e-10 * scale)[0] if scale > 0 else []
                num = num[nz[0]:] if len(nz) else np.zeros(1)
                gains.append(float(num[0] / den[0]))
                zeros.append(tuple(np.roots(num)) if num.size > 1 else ())
                statics.append(float(np.real(num[-1] / den[-1])) if den[-1] != 0
                               else math.inf)
            else:
                gains.append(float(d[0, j]))
                zeros.append(())
                statics.append(float(d[0, j]))
        out.append(AxisController(ax, ("theta", "omega"), (gains[0], gains[1]),
                                  (zeros[0], zeros[1]), poles, (statics[0], statics[1]),
                                  (a, b, c, d)))
    return out


def check_design(name: str, role: str, method: str, order: int | None,
                 specs: list[AxisSpec], problems: list[StandardProblem],
                 templates: list[RolloffTemplate] | None, gamma: float, time_s: float,
                 controller: control.StateSpace, note: str, *,
                 stable_controller_required: bool = False,
                 upper_bound: bool = False) -> DesignResult:
    """Recompute norms, stability, margins of a design, independently of the solver.

    Parameters
    ----------
    name, role, method : str
        Labels of the design (see `DesignResult`).
    order : int or None
        States per axis.
    specs : list of AxisSpec
        Per axis.
    problems : list of StandardProblem
        Design models (the first is the performance problem of the axis loops).
    templates : list of RolloffTemplate or None
        Roll-off templates of the ``rolloff`` problem.
    gamma : float
        The solver's objective.
    time_s : float
        Synthesis time.
    controller : control.StateSpace
        The design.
    note : str
        Solver's stop reason.
    stable_controller_required : bool, optional
        The synthesis constrained the controller's poles.
    upper_bound : bool, optional
        ``gamma`` bounds the optimum from above only.

    Returns
    -------
    DesignResult
        With closed loops, axis loops and the controller per axis.
    """
    norms: dict[str, float] = {}
    loops: dict[str, control.StateSpace] = {}
    stable = True
    for prob in problems:
        cl, values = channel_norms(prob, controller)
        loops[prob.name] = cl
        if cl.nstates and np.linalg.eigvals(cl.A).real.max() >= 0:
            stable = False
        for k, value in enumerate(values):
            label = prob.name if len(prob.channels) == 1 else f"{prob.name}[{prob.channel_name(k)}]"
            norms[label] = value
    kpoles = np.linalg.eigvals(controller.A) if controller.nstates else np.array([])
    axes = []
    for i, ax in enumerate(AXES):
        loop = axis_loop(problems[0], controller, i)
        m = loop_margins(loop)
        axes.append(AxisLoop(ax, loop, m, _crossover_modes(loop, m.gain_crossovers)))
    worst = max(norms.values())
    message = (f"gamma {worst:.4g}: specification {'met' if worst <= 1 else 'MISSED'}"
               f"{'' if stable else '; closed loop UNSTABLE'}")
    return DesignResult(name, role, method, order, list(specs), list(problems), templates,
                        float(gamma), worst, norms, time_s, controller, stable,
                        bool(np.all(kpoles.real < 0)), stable_controller_required, loops,
                        axes, axis_controllers(controller, order), upper_bound=upper_bound,
                        note=note, success=stable, message=message)


def synthesis_engine(synthesis):
    """Return the Dask engine context of the ``[synthesis]`` settings for its syntheses.

    :func:`flexsat.tuning._parallel.engine` of ``workers`` / ``scheduler``; one start
    needs no cluster (``workers`` ignored then). The study opens it once for all its
    syntheses; :func:`structured_design` opens its own when given no client.
    """
    from flexsat.tuning._parallel import engine

    return engine(synthesis.workers if synthesis.starts > 1 else None, synthesis.scheduler)


@blas_threads()
def structured_design(name: str, role: str, problems: list[StandardProblem],
                      specs: list[AxisSpec], templates: list[RolloffTemplate] | None,
                      tunable, synthesis, stable_controller: bool, client=None
                      ) -> DesignResult:
    """Tune the per-axis controller with `flexsat.hinfstruct` and check it.

    Parameters
    ----------
    name, role : str
        Labels of the design.
    problems : list of StandardProblem
        Design models (multi-model, multi-channel).
    specs : list of AxisSpec
        Per axis.
    templates : list of RolloffTemplate or None
        Templates of the ``rolloff`` problem, if any.
    tunable : flexsat.tunable.Diagonal
        The structure at its initial value.
    synthesis : SynthesisConfig
        Starts, seed, iteration and time budgets.
    stable_controller : bool
        Constrain the controller's poles (the strong stabilisation of Fig. 9).
    client : dask.distributed.Client, optional
        Run the starts on this client's cluster (the study's, opened once for all its
        syntheses by :func:`flexsat.tuning._parallel.engine`) instead of the engine that
        ``synthesis`` names.

    Returns
    -------
    DesignResult
        The checked design.
    """
    from flexsat import hinfstruct

    t0 = time.perf_counter()
    with contextlib.ExitStack() as stack:
        if client is None:
            client = stack.enter_context(synthesis_engine(synthesis))
        res = hinfstruct([p.plant for p in problems], tunable, nmeas=6, ncon=3,
                         channels=[p.channels for p in problems], starts=synthesis.starts,
                         seed=synthesis.seed, maxit=synthesis.max_iterations,
                         max_time=synthesis.max_time_s, tol_gain=synthesis.tol_gain,
                         stable_controller=stable_controller, client=client)
    elapsed = time.perf_counter() - t0
    return check_design(name, role, "hinfstruct", tunable.order // 3, specs, problems,
                        templates, res.gamma, elapsed, res.controller, res.stop_reason,
                        stable_controller_required=stable_controller)


def regularized_plant(problem: StandardProblem, eps: float,
                      control_scale: np.ndarray) -> control.StateSpace:
    """Return the problem's plant made SB10AD-admissible by a small regularisation.

    SB10AD needs ``D12`` of full column rank and ``D21`` of full row rank (a control
    penalty and a measurement noise). The attitude problem has neither (strictly proper
    actuators and sensors), so ``eps`` times unit noises are added on the measurements
    and ``eps`` times the (scaled) controls join the performance outputs. The optimal
    gamma of the regularised problem bounds the original one from above and tends to it
    as ``eps -> 0``. The controls are scaled by ``control_scale`` (the axis inertias) and
    the state is balanced, which SB10AD needs on these plants.

    Parameters
    ----------
    problem : StandardProblem
        The original problem.
    eps : float
        Regularisation level.
    control_scale : ndarray
        Scale of each control (``u = diag(control_scale) u_scaled``).

    Returns
    -------
    control.StateSpace
        Inputs ``[w; v (nmeas); u_scaled]``, outputs ``[z; eps u_scaled; y + eps v]``.
    """
    nw, nz, nu, ny = problem.nw, problem.nz, problem.ncon, problem.nmeas
    su = np.diag(control_scale)
    blk = problem.split()
    a, b1, c1, c2, d11, d21 = blk.A, blk.B1, blk.C1, blk.C2, blk.D11, blk.D21
    b2, d12, d22 = blk.B2 @ su, blk.D12 @ su, blk.D22 @ su
    _, (t, _) = sla.matrix_balance(a, permute=False, separate=True)
    a = a / t[:, None] * t[None, :]
    b1, b2, c1, c2 = b1 / t[:, None], b2 / t[:, None], c1 * t[None, :], c2 * t[None, :]
    n = a.shape[0]
    b = np.hstack([b1, np.zeros((n, ny)), b2])
    c = np.vstack([c1, np.zeros((nu, n)), c2])
    d = np.block([[d11, np.zeros((nz, ny)), d12],
                  [np.zeros((nu, nw)), np.zeros((nu, ny)), eps * np.eye(nu)],
                  [d21, eps * np.eye(ny), d22]])
    return control.ss(a, b, c, d)


@blas_threads()
def full_order_design(problem: StandardProblem, specs: list[AxisSpec]) -> DesignResult:
    """Design the full-order SB10AD reference (on the plant, or a regularised plant).

    Parameters
    ----------
    problem : StandardProblem
        The nominal performance problem.
    specs : list of AxisSpec
        Per axis (the control scaling of `regularized_plant`).

    Returns
    -------
    DesignResult
        ``upper_bound`` is True when it comes from the regularised plant.
    """
    from flexsat.tuning.fullorder import HinfsynError, hinfsyn

    name, role = "nominal full order", "full-order reference"
    t0 = time.perf_counter()
    try:
        res = hinfsyn(problem.plant, problem.nmeas, problem.ncon)
        return check_design(name, role, "hinfsyn", None, specs, [problem], None, res.gamma,
                            time.perf_counter() - t0, res.controller, "SB10AD")
    except HinfsynError as exc:
        reason = str(exc)
    scale = np.array([s.inertia for s in specs])
    best = None
    for eps in (1e-2, 3e-3):
        try:
            res = hinfsyn(regularized_plant(problem, eps, scale), problem.nmeas, problem.ncon)
        except HinfsynError:
            continue
        k = res.controller
        k = control.ss(k.A, k.B, np.diag(scale) @ k.C, np.diag(scale) @ k.D)
        design = check_design(
            name, role, "hinfsyn", None, specs, [problem], None, res.gamma,
            time.perf_counter() - t0, k,
            f"SB10AD on the plant regularised with eps = {eps:g} (the plant itself fails: "
            f"{reason}); an upper bound on the full-order optimum", upper_bound=True)
        if best is None or design.gamma_check < best.gamma_check:
            best = design
    if best is not None:
        best.time_s = time.perf_counter() - t0
        return best
    return DesignResult(name, role, "hinfsyn", None, list(specs), [problem], None, math.nan,
                        math.nan, {}, time.perf_counter() - t0, None, False, False,
                        note=f"{reason}; the regularised plant fails too", success=False,
                        message="SB10AD failed on the plant and on its regularisations")


def evaluate_on_templates(design: DesignResult, rolloff: StandardProblem) -> None:
    """Evaluate a design on roll-off templates it was not tuned for (Table 5's failure).

    Fills ``design.untuned_norms`` and completes ``design.note`` with the verdict.
    """
    _, values = channel_norms(rolloff, design.controller)
    for k, value in enumerate(values):
        design.untuned_norms[f"{rolloff.name}[{rolloff.channel_name(k)}]"] = value
    worst = max(values, default=0.0)
    verdict = "fails them" if worst > 1.0 else "meets them"
    design.note = (f"{design.note}; on the roll-off templates of the challenging design "
                   f"(not tuned for them): gamma {worst:.3g}, {verdict}")


def design_response(design: DesignResult, model: control.StateSpace, avionics, time_domain
                    ) -> None:
    """Run the time-domain scenario on the full-order model; set ``design.response``.

    Parameters
    ----------
    design : DesignResult
        A design with a controller.
    model : control.StateSpace
        Angular model (all modes kept by the study).
    avionics : Avionics
        Filters.
    time_domain : TimeDomainConfig
        The scenario (initial error, torque pulse, duration, step).
    """
    td = time_domain
    t = np.arange(0.0, td.duration_s + 0.5 * td.step_s, td.step_s)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        data = attitude_response(
            model, design.controller, design.specs, avionics,
            initial_error_deg=td.initial_error_deg, torque_axis=AXES.index(td.torque_axis),
            torque_nm=td.torque_nm, torque_start=td.torque_start_s,
            torque_duration=td.torque_duration_s, timepts=t)
    design.response = response_summary(data, td.initial_error_deg, td.torque_start_s)
