"""The worst-case loop of the method (paper Fig. 10, section IV.C).

The closed loop of the final design is analysed on the LFR of the uncertain spacecraft:
`flexsat.robstab` bounds the robust stability margin over the whole parameter box. While
the margin is not proven above 1, the destabilising perturbation found by the worst-case
search gives a worst-case spacecraft: its physical parameter values when it lies inside
the box (mu lower bound above 1), or, when the margin bounds bracket 1 (inconclusive), the
same direction scaled to the box edge (the most nearly destabilising corner of the
search, as in the paper's use of the mu lower-bound perturbation). Its standard problem
joins the design models (multi-model
`flexsat.hinfstruct`, warm-started from the current controller) and the new closed loop is
analysed again. The loop stops when robust stability is proven, when the bound on
redesigns is reached, or when the margin stops improving, and says which.
"""

from __future__ import annotations

import warnings

import numpy as np

from flexsat.aocs.analysis import closed_loop
from flexsat.aocs.problems import StandardProblem, disturbance_rejection_problem

__all__ = ["robustness_loop", "analyse", "uncertain_closed_loop"]


def _bounds(margin) -> tuple[float, float]:
    lo, hi = margin
    return float(lo), float(hi)


def _worst_deltas(worst) -> dict[str, float] | None:
    """Normalised deltas by name of `flexsat.robstab`'s ``worst_case``."""
    if worst is None:
        return None
    normalized = worst.get("normalized") if isinstance(worst, dict) else getattr(
        worst, "normalized", None)
    if normalized is None:
        return None
    return {k: float(v) for k, v in normalized.items()}


def uncertain_closed_loop(spacecraft, controller, specs, avionics):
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

    Returns
    -------
    tuple
        ``control.StateSpace`` (Delta channels first) and the ``(name, repetitions)``
        blocks.
    """
    from flexsat.spacecraft.uncertain_model import uncertain_inverse_dynamics

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        unc = uncertain_inverse_dynamics(spacecraft, angular=True)
    m_lft, blocks = unc.lft_form()
    nd = sum(r for _, r in blocks)
    prob = disturbance_rejection_problem(m_lft, specs, avionics, delta_channels=nd)
    return closed_loop(prob, controller), blocks


def analyse(spacecraft, controller, specs, avionics, label: str, *, npts: int = 60,
            max_points: int = 400) -> dict:
    """Robust stability of a controller on the uncertain spacecraft; one report entry.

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
    npts, max_points : int, optional
        Grid settings of `flexsat.robstab`.

    Returns
    -------
    dict
        ``margin_lower``, ``margin_upper``, ``critical_frequency``, ``worst_case``
        (normalised deltas) and ``worst_case_values`` (physical), ``mu`` curves, time.
    """
    import time

    from flexsat import robstab
    from flexsat.spacecraft.uncertainty import uncertain_parameters

    t0 = time.perf_counter()
    cl, blocks = uncertain_closed_loop(spacecraft, controller, specs, avionics)
    res = robstab((cl, blocks), npts=npts, max_points=max_points)
    lo, hi = _bounds(res.margin)
    deltas = _worst_deltas(res.worst_case)
    params = {p.name: p for p in uncertain_parameters(spacecraft)}
    values = edge = None
    if deltas is not None:
        values = {name: params[name].value(d) for name, d in deltas.items()}
        big = max(abs(d) for d in deltas.values())
        if big > 0:  # the same direction on the box edge, |delta|_inf = 1
            edge = {name: params[name].value(d / big) for name, d in deltas.items()}
    curves = {key: np.asarray(getattr(res.mu, key), dtype=float).tolist()
              for key in ("omega", "lower", "upper")}
    return {
        "label": label,
        "margin_lower": lo,
        "margin_upper": hi,
        "critical_frequency": float(res.critical_frequency),
        "certified": bool(res.certified),
        "message": res.message,
        "worst_case": deltas,
        "worst_case_values": values,
        "worst_case_edge_values": edge,
        "mu": curves,
        "delta_size": sum(r for _, r in blocks),
        "time_s": round(time.perf_counter() - t0, 3),
    }


def robustness_loop(result, final: str, problems: list[tuple[str, StandardProblem]],
                    specs, avionics, config) -> None:
    """Analyse the final design and redesign against worst cases (module docstring).

    Parameters
    ----------
    result : StudyResult
        Filled in place: ``robustness`` entries and, when redesigned, the design
        ``"<final> worst case"``.
    final : str
        Name of the design analysed.
    problems : list of (name, StandardProblem)
        The design models of that design.
    specs : list of AxisSpec
        Its specifications.
    avionics : Avionics
        Filters.
    config : StudyConfig
        Study settings.
    """
    from flexsat import angular_model
    from flexsat.aocs.study import _structured, initial_controller
    from flexsat.spacecraft.uncertainty import perturbed_spacecraft
    from flexsat.tuning.hinfstruct import StabilizationError

    sc = result.spacecraft
    design = result.designs[final]
    grid = {"npts": config.robustness.frequency_points,
            "max_points": config.robustness.max_points}
    entry = analyse(sc, design.controller, specs, avionics, f"{final} design", **grid)
    result.robustness.append(entry)
    problems = list(problems)
    best_lower = entry["margin_lower"]
    for k in range(config.robustness.max_redesigns):
        if entry["margin_lower"] > 1.0:
            entry["decision"] = _stable_decision(entry)
            return
        if entry["worst_case_values"] is None:
            entry["decision"] = ("no destabilising perturbation was found and the margin is "
                                 "not proven above 1: stop")
            return
        inside = entry["margin_upper"] < 1.0
        values = entry["worst_case_values"] if inside else entry["worst_case_edge_values"]
        if values is None:
            entry["decision"] = "the worst case has no direction (all deltas zero): stop"
            return
        g_wc = angular_model(perturbed_spacecraft(sc, values, validate=False))
        problems.append((f"worst case {k + 1}",
                         disturbance_rejection_problem(g_wc, specs, avionics)))
        blocks = initial_controller(specs, config.challenging.order if config.challenging
                                    else config.nominal.order)
        _warm_start(blocks, result.designs[final].controller)
        try:
            redesign = _structured(f"{final} worst case", problems, blocks, config,
                                   any(n == "rolloff" for n, _ in problems))
        except StabilizationError as exc:
            entry["decision"] = (
                "redesign against the worst case failed: no controller of this structure "
                "stabilises every design model (best spectral abscissa "
                f"{exc.best_abscissa:.3g}; the worst-case plant may be unstabilisable, "
                "e.g. a mode driven to zero frequency): stop")
            return
        result.designs[f"{final} worst case"] = redesign
        entry["decision"] = (
            f"worst case added to the design models (redesign {k + 1})" if inside else
            f"inconclusive (margin in [{entry['margin_lower']:.3g}, "
            f"{entry['margin_upper']:.3g}]): the worst-case direction scaled to the box "
            f"edge added to the design models (redesign {k + 1})")
        entry = analyse(sc, redesign.controller, specs, avionics,
                        f"{final} design with {k + 1} worst case(s)", **grid)
        result.robustness.append(entry)
        if entry["margin_lower"] <= best_lower and entry["margin_lower"] <= 1.0:
            entry["decision"] = "the margin stopped improving: stop"
            return
        best_lower = max(best_lower, entry["margin_lower"])
    if entry["margin_lower"] > 1.0:
        entry["decision"] = _stable_decision(entry)
    else:
        entry["decision"] = "bound on redesigns reached: stop"


def _stable_decision(entry: dict) -> str:
    """Decision text of an analysis whose margin lower bound is above 1."""
    return "robustly stable (mu upper bound" + (
        "): stop" if entry["certified"] else ", not certified on every frequency): stop")


def _warm_start(blocks, controller) -> None:
    """Set a Diagonal of per-axis blocks from a block-diagonal controller."""
    order = blocks.order // 3
    for i, blk in enumerate(blocks.blocks):
        sl = slice(i * order, (i + 1) * order)
        a = controller.A[sl, sl]
        b = controller.B[sl, 2 * i: 2 * i + 2]
        c = controller.C[i: i + 1, sl]
        d = controller.D[i: i + 1, 2 * i: 2 * i + 2]
        blk.set_value((a, b, c, d))
