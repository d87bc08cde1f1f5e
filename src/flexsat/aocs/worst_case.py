"""The worst-case loop of the method (paper Fig. 10, section IV.C).

The closed loop of the final design is analysed on the LFR of the uncertain spacecraft:
`flexsat.robstab` bounds the robust stability margin over the whole parameter box
(optionally widened by ``box_scale``: the LFR's Delta channels are scaled, so that the
analysed parameter box is ``nominal +- box_scale * radius``). While the margin is not
proven above 1, the destabilising perturbation found by the worst-case search gives a
worst-case spacecraft: its physical parameter values when it lies inside the box (mu
lower bound above 1), or, when the margin bounds bracket 1 (inconclusive), the same
direction scaled to the box edge (the most nearly destabilising corner of the search, as
in the paper's use of the mu lower-bound perturbation). Its standard problem joins the
design models (multi-model `flexsat.hinfstruct`, warm-started from the current
controller) and the new closed loop is analysed again. The loop stops when robust
stability is proven, when the bound on redesigns is reached, or when the margin stops
improving, and says which. With ``robustness.widen_box``, a design proven robustly
stable on the box is first carried to the box widened past its verified destabilising
perturbation (`widened_analysis`: exact, ``mu(c M) = c mu(M)``), where the loop runs.
`robustness_loop` returns the steps and the new designs; it changes nothing in place.
"""

from __future__ import annotations

import time
import warnings

import control
import numpy as np

from flexsat.aocs.analysis import closed_loop
from flexsat.aocs.design import initial_controller, structured_design, warm_start
from flexsat.aocs.problems import disturbance_rejection_problem
from flexsat.aocs.results import (
    DesignResult,
    MuCurves,
    RobustnessAnalysis,
    RobustnessStep,
    WorstCase,
    WorstCaseParameter,
)

__all__ = ["robustness_loop", "analyse", "uncertain_closed_loop", "widened_analysis"]


def uncertain_closed_loop(spacecraft, controller, specs, avionics, box_scale: float = 1.0):
    """Build the closed loop ``(M, blocks)`` that `flexsat.robstab` analyses for a design.

    The uncertain angular inverse dynamics in LFR form, the disturbance-rejection plant
    with its Delta channels first, closed by ``controller``.

    Parameters
    ----------
    spacecraft : Spacecraft
        Description with its uncertainty set.
    controller : control.StateSpace
        The design (3 x 6).
    specs : list of AxisSpec
        Specifications used to build the plant.
    avionics : Avionics
        Actuator and sensor filters.
    box_scale : float, optional
        Scale of the parameter box: the Delta inputs are multiplied by it, so that
        ``|delta| <= 1`` covers ``nominal +- box_scale * radius``.

    Returns
    -------
    tuple
        ``control.StateSpace`` (Delta channels first) and the ``(name, repetitions)``
        blocks.
    """
    from flexsat.spacecraft.uncertain_model import uncertain_inverse_dynamics

    if not (np.isfinite(box_scale) and box_scale > 0):
        raise ValueError(f"box_scale must be a positive finite number, got {box_scale!r}")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        unc = uncertain_inverse_dynamics(spacecraft, angular=True)
    m_lft, blocks = unc.lft_form()
    nd = sum(r for _, r in blocks)
    prob = disturbance_rejection_problem(m_lft, specs, avionics, delta_channels=nd)
    cl = closed_loop(prob, controller)
    if box_scale != 1.0:
        b, d = np.array(cl.B, dtype=float), np.array(cl.D, dtype=float)
        b[:, :nd] *= box_scale
        d[:, :nd] *= box_scale
        cl = control.ss(cl.A, b, cl.C, d, inputs=cl.input_labels, outputs=cl.output_labels,
                        states=cl.state_labels, name=cl.name)
    return cl, blocks


def _worst_case(res, params: dict, box_scale: float) -> WorstCase | None:
    """Return the typed worst case of a `flexsat.robstab` result (analysed box units)."""
    worst = res.worst_case
    normalized = worst.get("normalized") if isinstance(worst, dict) else None
    if not normalized:
        return None
    deltas = {k: float(v) for k, v in normalized.items()}
    big = max(abs(d) for d in deltas.values())

    def entries(scale: float) -> list[WorstCaseParameter]:
        out = [WorstCaseParameter(n, params[n].nominal,
                                  params[n].value(box_scale * d * scale), d * scale)
               for n, d in deltas.items()]
        return sorted(out, key=lambda p: -abs(p.delta))

    return WorstCase(float(big), float(res.critical_frequency), entries(1.0),
                     entries(1.0 / big) if big > 0 else [])


def analyse(spacecraft, controller, specs, avionics, label: str, *, design: str = "",
            npts: int = 60, max_points: int = 400, box_scale: float = 1.0,
            margin_goal: float | None = 1.0, client=None) -> RobustnessAnalysis:
    """Robust stability of a controller on the uncertain spacecraft.

    Parameters
    ----------
    spacecraft : Spacecraft
        Description with its uncertainty set.
    controller : control.StateSpace
        The design (3 x 6).
    specs : list of AxisSpec
        Specifications used to build the plant (the Delta channels do not depend on them).
    avionics : Avionics
        Actuator and sensor filters.
    label : str
        Name of the analysis in the report.
    design : str, optional
        Name of the design analysed.
    npts, max_points : int, optional
        Grid settings of `flexsat.robstab`.
    box_scale : float, optional
        Scale of the parameter box analysed.
    margin_goal : float or None, optional
        Passed to `flexsat.robstab`.
    client : dask.distributed.Client, optional
        Passed to `flexsat.robstab`: its independent pieces run on that cluster (the
        study's), with the serial result.

    Returns
    -------
    RobustnessAnalysis
        Margin bounds, the typed worst case (physical values), mu curves, time.
    """
    from flexsat import robstab
    from flexsat.spacecraft.uncertainty import uncertain_parameters

    t0 = time.perf_counter()
    cl, blocks = uncertain_closed_loop(spacecraft, controller, specs, avionics, box_scale)
    # a goal disproved by the first search needs no tightest bounds here: the verified
    # worst case inside the box decides the redesign (refine_disproved=False)
    res = robstab((cl, blocks), npts=npts, max_points=max_points, margin_goal=margin_goal,
                  refine_disproved=False, client=client)
    lo, hi = (float(x) for x in res.margin)
    params = {p.name: p for p in uncertain_parameters(spacecraft)}
    conv = res.mu.upper_converged
    mu = MuCurves(*(np.asarray(getattr(res.mu, key), dtype=float)
                    for key in ("omega", "lower", "upper")),
                  None if conv is None else np.asarray(conv, dtype=bool))
    return RobustnessAnalysis(label, design, lo, hi, bool(res.certified), margin_goal,
                              _worst_case(res, params, box_scale), mu,
                              sum(r for _, r in blocks), round(time.perf_counter() - t0, 3),
                              res.message, float(box_scale))


def widened_analysis(entry: RobustnessAnalysis, box_scale: float, spacecraft,
                     label: str) -> RobustnessAnalysis:
    """Derive the analysis on the box widened from ``entry.box_scale`` to ``box_scale``.

    Widening the box ``c = box_scale / entry.box_scale`` times multiplies the Delta
    channels of the closed loop by ``c`` (`uncertain_closed_loop`), and
    ``mu(c M) = c mu(M)`` at every frequency: the mu curves scale by ``c`` and the margin
    bounds by ``1 / c``, exactly, with the same certificate. The verified destabilising
    perturbation is the same physical spacecraft; its normalised deviations shrink by
    ``1 / c`` and its box-edge direction is recomputed on the wider box. Nothing is
    re-analysed.

    Parameters
    ----------
    entry : RobustnessAnalysis
        An analysis on the box ``entry.box_scale``.
    box_scale : float
        The wider box, ``> entry.box_scale``.
    spacecraft : Spacecraft
        The description (its uncertain parameters give the edge values).
    label : str
        Name of the derived analysis.

    Returns
    -------
    RobustnessAnalysis
        The analysis on the wider box (``time_s = 0``: derived, not computed).
    """
    from flexsat.spacecraft.uncertainty import uncertain_parameters

    if not (np.isfinite(box_scale) and box_scale > entry.box_scale):
        raise ValueError(f"box_scale must exceed the analysed {entry.box_scale:g}, "
                         f"got {box_scale!r}")
    c = box_scale / entry.box_scale
    wc = entry.worst_case
    if wc is not None:
        params = {p.name: p for p in uncertain_parameters(spacecraft)}
        inner = [WorstCaseParameter(q.name, q.nominal, q.value, q.delta / c)
                 for q in wc.parameters]
        edge = [WorstCaseParameter(q.name, q.nominal,
                                   params[q.name].value(box_scale * q.delta), q.delta)
                for q in wc.edge]
        wc = WorstCase(wc.scale / c, wc.frequency, inner, edge)
    # mu(c M) = c mu(M), and the optimal scalings of M are those of c M: converged bounds
    # stay converged
    mu = MuCurves(entry.mu.omega.copy(), c * entry.mu.lower, c * entry.mu.upper,
                  entry.mu.upper_converged)
    goal = None if entry.margin_goal is None else entry.margin_goal / c
    message = (f"derived from '{entry.label}' (box {entry.box_scale:g}) by mu(c M) = c mu(M)"
               f" with c = {c:.6g}: {entry.message}")
    return RobustnessAnalysis(label, entry.design, entry.margin_lower / c,
                              entry.margin_upper / c, entry.certified, goal, wc, mu,
                              entry.delta_size, 0.0, message, float(box_scale))


def _widen(entry: RobustnessAnalysis, spacecraft, factor: float,
           name: str) -> RobustnessAnalysis | str:
    """Return the analysis on the box where the design fails, or why it cannot be."""
    from flexsat.spacecraft.uncertainty import scaled_box

    if entry.worst_case is None or not np.isfinite(entry.margin_upper):
        return ("robustly stable, and no destabilising perturbation was found to widen "
                "the box to (robustness.widen_box): stop")
    target = factor * entry.margin_upper * entry.box_scale
    try:
        with warnings.catch_warnings():  # the description's warnings were given at load
            warnings.simplefilter("ignore", UserWarning)
            scaled_box(spacecraft, target)
    except ValueError as exc:
        return (f"robustly stable; the box cannot be widened to {target:.4g}, where the "
                f"verified destabilising perturbation lies inside, as it is not physical "
                f"there ({exc}): stop")
    return widened_analysis(entry, target, spacecraft,
                            f"{name} design, box widened to {target:.3g}")


def _stable_decision(a: RobustnessAnalysis) -> str:
    """Decision text of an analysis whose margin lower bound is above 1."""
    return "robustly stable (mu upper bound" + (
        "): stop" if a.certified else ", not certified on every frequency): stop")


def robustness_loop(design: DesignResult, spacecraft, avionics, config, client=None
                    ) -> tuple[list[RobustnessStep], list[DesignResult]]:
    """Analyse a design and redesign against worst cases (module docstring).

    Parameters
    ----------
    design : DesignResult
        The final design of the study, with its design models and specifications.
    spacecraft : Spacecraft
        Description with its uncertainty set.
    avionics : Avionics
        Filters.
    config : StudyConfig
        Study settings (``robustness``, ``synthesis``).
    client : dask.distributed.Client, optional
        The study's cluster for the redesigns' starts (else the engine that
        ``config.synthesis`` names).

    Returns
    -------
    steps : list of RobustnessStep
        One per analysis, with the decision taken from it.
    redesigns : list of DesignResult
        The worst-case redesigns, in order (named ``"<design> worst case k"``).
    """
    from flexsat import angular_model
    from flexsat.spacecraft.uncertainty import perturbed_spacecraft
    from flexsat.tuning.hinfstruct import StabilizationError

    rob = config.robustness
    scale = rob.box_scale
    grid = {"npts": rob.frequency_points, "max_points": rob.max_points, "box_scale": scale}
    steps: list[RobustnessStep] = []
    redesigns: list[DesignResult] = []
    current = design
    problems = list(design.problems)
    specs = design.specs
    entry = analyse(spacecraft, current.controller, specs, avionics, f"{current.name} design",
                    design=current.name, client=client, **grid)
    if rob.widen_box and entry.margin_lower > 1.0:
        widened = _widen(entry, spacecraft, rob.widen_factor, current.name)
        if isinstance(widened, str):
            steps.append(RobustnessStep(entry, widened))
            return steps, redesigns
        steps.append(RobustnessStep(entry, (
            f"robustly stable on the box {scale:g} (margin in [{entry.margin_lower:.3g}, "
            f"{entry.margin_upper:.3g}]): the box is widened to {widened.box_scale:.4g} "
            f"(robustness.widen_factor {rob.widen_factor:g} x the scale of the verified "
            "destabilising perturbation), where the design fails (Fig. 10)")))
        entry = widened
        scale = widened.box_scale
        grid["box_scale"] = scale
    best_lower, best_upper = entry.margin_lower, entry.margin_upper
    for k in range(rob.max_redesigns):
        if entry.margin_lower > 1.0:
            steps.append(RobustnessStep(entry, _stable_decision(entry)))
            return steps, redesigns
        wc = entry.worst_case
        if wc is None:
            steps.append(RobustnessStep(entry, "no destabilising perturbation was found and "
                                        "the margin is not proven above 1: stop"))
            return steps, redesigns
        inside = entry.margin_upper < 1.0
        values = wc.values() if inside else wc.edge_values()
        if not values or not wc.edge:
            steps.append(RobustnessStep(entry, "the worst case has no direction (all deltas "
                                        "zero): stop"))
            return steps, redesigns
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            g_wc = angular_model(perturbed_spacecraft(spacecraft, values, validate=False))
        problems.append(disturbance_rejection_problem(g_wc, specs, avionics)
                        .renamed(f"worst case {k + 1}"))
        tunable = initial_controller(specs, design.order_per_axis)
        warm_start(tunable, current.controller)
        name = f"{design.name} worst case" + (f" {k + 1}" if k else "")
        try:
            redesign = structured_design(name, "worst-case redesign", problems, specs,
                                         design.templates, tunable, config.synthesis,
                                         design.stable_controller_required, client=client)
        except StabilizationError as exc:
            steps.append(RobustnessStep(entry, (
                "redesign against the worst case failed: no controller of this structure "
                "stabilises every design model (best spectral abscissa "
                f"{exc.best_abscissa:.3g}; the worst-case plant may be unstabilisable, "
                "e.g. a mode driven to zero frequency): stop")))
            return steps, redesigns
        redesigns.append(redesign)
        steps.append(RobustnessStep(entry, (
            f"worst case added to the design models (redesign {k + 1})" if inside else
            f"inconclusive (margin in [{entry.margin_lower:.3g}, {entry.margin_upper:.3g}]):"
            " the worst-case direction scaled to the box edge added to the design models "
            f"(redesign {k + 1})"), redesign=name))
        current = redesign
        entry = analyse(spacecraft, redesign.controller, specs, avionics,
                        f"{design.name} design with {k + 1} worst case(s)", design=name,
                        client=client, **grid)
        # stopped improving: neither end of the margin bracket moved up (a lower end
        # left unrefined once the goal was disproved says nothing about the margin: the
        # verified worst case, the upper end, may still have moved)
        if (entry.margin_lower <= best_lower and entry.margin_upper <= best_upper
                and entry.margin_lower <= 1.0):
            steps.append(RobustnessStep(entry, "the margin stopped improving: stop"))
            return steps, redesigns
        best_lower = max(best_lower, entry.margin_lower)
        best_upper = max(best_upper, entry.margin_upper)
    decision = (_stable_decision(entry) if entry.margin_lower > 1.0
                else "bound on redesigns reached: stop")
    steps.append(RobustnessStep(entry, decision))
    return steps, redesigns
