"""The design study of the method, end to end (paper section IV, METHOD.md s.3-4).

`run_study` takes a validated `StudyConfig` and runs, in order:

1. the model: angular inverse dynamics with all modes, axis inertias, avionics, and the
   uncertain LFR when the description has an uncertainty set;
2. the nominal design (Table 3): full-order SB10AD reference where its rank conditions
   hold, and the structured design, one ``order``-state controller per axis (Table 4);
3. the challenging design (Table 5): the low order alone, then the higher order with the
   roll-off channels and a stable controller (Fig. 9);
4. robustness (section IV.C, `flexsat.aocs.worst_case`): `flexsat.robstab` of the final
   closed loop on the LFR (on the box widened ``box_scale`` times when asked); while the
   margin is below 1, the worst case is added to the design models, the controller
   redesigned and re-analysed (Fig. 10), at most ``max_redesigns`` times;
5. the time-domain check on the full-order model (Fig. 13, 18), for every design that
   stabilises it.

Each design is a `flexsat.aocs.results.DesignResult` made by `flexsat.aocs.design`: it
carries its standard problems, templates, closed loops, axis loops and time response, so
that the report draws exactly what the study computed. Every number is recomputed
independently of the optimiser: closed-loop norms with `flexsat.hinfnorm`, stability
from the poles.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np

from flexsat.aocs.design import (
    design_response,
    evaluate_on_templates,
    full_order_design,
    initial_controller,
    pick_start,
    regularized_plant,
    rolloff_problem_of,
    rolloff_templates,
    structured_design,
    synthesis_engine,
)
from flexsat.aocs.problems import axis_inertias, disturbance_rejection_problem
from flexsat.aocs.results import DesignResult, StudyResult
from flexsat.aocs.study_config import DesignSpec, StudyConfig
from flexsat.aocs.weights import AxisSpec
from flexsat.lti._threads import blas_threads
from flexsat.spacecraft.description import Spacecraft

__all__ = [
    "run_study",
    "StudyResult",
    "DesignResult",
    "truncate_modes",
    "initial_controller",
    "regularized_plant",
]

Progress = Callable[[str], contextlib.AbstractContextManager]


@contextlib.contextmanager
def _silent(_: str) -> Iterator[None]:
    yield


def truncate_modes(spacecraft: Spacecraft, modes: dict[str, int]) -> Spacecraft:
    """Keep only the first modes of some appendages (a reduced model).

    Parameters
    ----------
    spacecraft : Spacecraft
        The description.
    modes : dict
        Appendage name to number of modes kept.

    Returns
    -------
    Spacecraft
        A validated description; the dropped modes' mass goes to the residual mass and
        uncertain participation entries of dropped modes are removed.
    """
    data = spacecraft.to_dict()
    names = {a["name"]: a for a in data["appendages"]}
    for name, n in modes.items():
        if name not in names:
            raise ValueError(f"model.modes: no appendage named {name!r}")
        app = names[name]
        if n > len(app["frequencies_hz"]):
            raise ValueError(f"model.modes.{name}: {n} modes asked, the appendage has "
                             f"{len(app['frequencies_hz'])}")
        if n == 0 and app["kind"] != "rigid":
            raise ValueError(f"model.modes.{name}: keep at least one mode")
        app["frequencies_hz"] = app["frequencies_hz"][:n]
        app["damping"] = app["damping"][:n]
        app["participation_factors"] = app["participation_factors"][:n]
        if "modal_shape_at_F" in app:
            app["modal_shape_at_F"] = [row[:n] for row in app["modal_shape_at_F"]]
        unc = data.get("uncertainty", {}).get(name)
        if unc and "participation_entries" in unc:
            unc["participation_entries"] = [e for e in unc["participation_entries"] if e[0] < n]
    return Spacecraft.model_validate(data)


def _axis_specs(config: StudyConfig, spec: DesignSpec, inertias: np.ndarray) -> list[AxisSpec]:
    return [AxisSpec(w, xi, j) for w, xi, j in zip(config.to_rad_s(spec.bandwidth),
                                                  spec.damping, inertias, strict=True)]



@blas_threads()
def run_study(config: StudyConfig, base: Path | None = None,
              progress: Progress | None = None) -> StudyResult:
    """Run the design study (module docstring).

    Parameters
    ----------
    config : StudyConfig
        The validated study.
    base : Path, optional
        Folder against which a relative ``spacecraft`` path is resolved.
    progress : callable, optional
        ``progress(step)`` returns a context manager wrapping each step (the CLI shows a
        spinner); default silent.

    Returns
    -------
    StudyResult
        All designs (each with its problems, templates, loops and time response), the
        robustness steps, the conclusion.
    """
    from flexsat import angular_model, load_spacecraft
    from flexsat.examples import benchmark_spacecraft
    from flexsat.spacecraft.summary import summarize
    from flexsat.spacecraft.uncertainty import scaled_box

    step = progress or _silent
    timings: dict[str, float] = {}

    @contextlib.contextmanager
    def timed(label: str) -> Iterator[None]:
        t0 = time.perf_counter()
        with step(label):
            yield
        timings[label] = round(time.perf_counter() - t0, 3)

    with timed("model"):
        if config.spacecraft == "benchmark":
            sc = benchmark_spacecraft()
        else:
            sc = load_spacecraft((base or Path.cwd()) / config.spacecraft)
        if config.model.modes:
            sc = truncate_modes(sc, config.model.modes)
        if config.robustness.enabled and config.robustness.box_scale != 1.0 and sc.uncertainty:
            scaled_box(sc, config.robustness.box_scale)   # a non-physical widened box fails
        model = angular_model(sc)
        inertias = axis_inertias(model)
        avionics = config.avionics.build()
        summary = summarize(sc)
    result = StudyResult(config, sc, model, summary, timings=timings)
    designs = result.designs
    syn = config.synthesis

    with synthesis_engine(syn) as client:
        final = _designs(config, result, model, inertias, avionics, timed, client)
        result.final = final.name
        if config.robustness.enabled and sc.uncertainty and final.controller is not None:
            _robustness(config, result, final, avionics, timed, client)
    with timed("time responses"):
        for design in designs.values():
            if design.controller is not None and design.stable:
                design_response(design, model, avionics, config.time_domain)
    result.success = all(d.success for d in designs.values() if d.role != "full-order reference")
    result.conclusion = _conclusion(result, final)
    result.message = result.conclusion.split(". ")[0]
    return result


def _designs(config: StudyConfig, result: StudyResult, model, inertias, avionics, timed,
             client) -> DesignResult:
    """Run the study's syntheses (steps 2-3 of the module docstring); return the final one.

    ``client`` is the study's Dask client (one cluster for all syntheses) or ``None``.
    """
    designs = result.designs
    syn = config.synthesis
    nominal_specs = _axis_specs(config, config.nominal, inertias)
    nominal = disturbance_rejection_problem(model, nominal_specs, avionics).renamed(
        "performance")
    if syn.full_order:
        with timed("nominal full-order synthesis"):
            designs["nominal full order"] = full_order_design(nominal, nominal_specs)
    with timed("nominal structured synthesis"):
        tunable = initial_controller(nominal_specs, config.nominal.order)
        designs["nominal"] = structured_design("nominal", "nominal", [nominal], nominal_specs,
                                               None, tunable, syn, False, client=client)
    final = designs["nominal"]
    if config.challenging is not None:
        ch = config.challenging
        specs = _axis_specs(config, ch, inertias)
        chal = disturbance_rejection_problem(model, specs, avionics).renamed("performance")
        low = None
        if ch.low_order is not None:
            with timed("challenging low-order synthesis"):
                low = designs["challenging low order"] = structured_design(
                    "challenging low order", "challenging low order", [chal], specs, None,
                    initial_controller(specs, ch.low_order), syn, False, client=client)
        low_k = low.controller if low is not None and low.stable else None
        problems = [chal]
        templates = rolloff = None
        if ch.rolloff_frequency is not None:
            rolloff = config.to_rad_s(ch.rolloff_frequency)
            templates = rolloff_templates(specs, rolloff, low_k)
            problems.append(rolloff_problem_of(specs, templates))
        with timed("challenging synthesis"):
            tunable = pick_start(problems, specs, ch.order, rolloff, low_k)
            final = designs["challenging"] = structured_design(
                "challenging", "challenging", problems, specs, templates, tunable, syn,
                rolloff is not None, client=client)
            if low is not None and low.controller is not None and templates is not None:
                evaluate_on_templates(low, problems[1])
    return final


def _robustness(config: StudyConfig, result: StudyResult, final: DesignResult, avionics,
                timed, client) -> None:
    """Run the robustness analysis, worst-case redesigns and worst-case gains (step 4)."""
    from flexsat.aocs.worst_case import robustness_loop

    sc = result.spacecraft
    with timed("robustness analysis and worst-case redesign"):
        result.robustness, redesigns = robustness_loop(final, sc, avionics, config,
                                                       client=client)
    for d in redesigns:
        result.designs[d.name] = d
    if config.robustness.worst_case_gains:
        from flexsat.aocs.worst_case_gains import study_channel_gains

        with timed("worst-case gains"):
            for d in [final, *redesigns[-1:]]:
                d.worst_case_gains = study_channel_gains(
                    {"spacecraft": sc, "controller": d.controller, "specs": d.specs,
                     "avionics": avionics, "channel_norms": d.channel_norms},
                    d.name, config.robustness, client=client)


def _conclusion(result: StudyResult, final: DesignResult) -> str:
    parts = []
    gamma = final.gamma_check
    if final.controller is not None:
        verdict = ("every channel within its template: specification met" if gamma <= 1.0
                   else f"the specification is MISSED by {100 * (gamma - 1):.3g} % on the "
                   "worst channel (gamma > 1)")
        parts.append(f"The {final.name} design reaches gamma = {gamma:.4g}: {verdict} "
                     f"({'closed loop stable' if final.stable else 'closed loop UNSTABLE'}).")
    if result.robustness:
        analyses = [s.analysis for s in result.robustness]
        scale = analyses[0].box_scale
        box = ("the uncertainty box" if scale == 1.0 else
               f"the uncertainty box widened {scale:g} times (robustness.box_scale)")
        wide = result.widened_analyses
        parts += _robustness_sentences([a for a in analyses if a.box_scale == scale], box)
        if wide:
            parts.append(f"The box was then widened to {wide[0].box_scale:.3g} times "
                         f"(robustness.widen_box), where the {wide[0].design} design fails "
                         f"(a destabilising perturbation at {wide[0].margin_upper:.3g} "
                         "times the widened box), for the worst-case loop (Fig. 10).")
            # what the loop ended with on the widened box: its last design's analysis
            # (the best lower bound among different designs would mix them, and a lower
            # end left unrefined once the goal was disproved would hide the redesign)
            parts += _robustness_sentences(wide[-1:], "the widened box",
                                           name=wide[-1].label if len(wide) > 1 else "")
    return " ".join(parts)


def _robustness_sentences(analyses: list, box: str, name: str = "") -> list[str]:
    """Say what the analyses on one box prove (the best proven margin among them).

    ``name`` labels a single analysis (several are labelled with the best one's).
    """
    out: list[str] = []
    # the analysis with the best proven margin (a redesign need not improve it)
    best = max(analyses, key=lambda a: a.margin_lower)
    lo, hi = best.margin_lower, best.margin_upper
    which = (f" ({best.label}, the best of {len(analyses)} analyses)"
             if len(analyses) > 1 else f" ({name})" if name else "")
    stop = (f"; {lo:.3g} is where the proof of the goal {best.margin_goal:g} stopped, "
            "not the design's margin" if best.lower_bound_is_goal_limited else "")
    wc = best.worst_case
    at = (f", a destabilising perturbation at {hi:.3g} times the box (pole on the "
          f"imaginary axis at {wc.frequency:.4g} rad/s)" if wc is not None else "")
    if lo > 1 and best.certified:
        out.append(f"It is robustly stable over {box}{which}: the stability margin "
                   f"is at least {lo:.3g} (proven by the mu upper bound{stop}) and at "
                   f"most {hi:.3g}{at}.")
    elif lo > 1:
        out.append(f"The mu upper bound stays below 1 on every frequency analysed"
                   f"{which} (margin at least {lo:.3g} there, at most {hi:.3g}), but the"
                   " frequency axis is not fully certified: robust stability over "
                   f"{box} is likely, NOT proven ({best.message}).")
    elif hi > 1:
        out.append(f"Robust stability over {box} is NOT proven{which}: the stability "
                   f"margin is between {lo:.3g} and {hi:.3g} (the mu upper bound peaks "
                   f"above 1, but the smallest destabilising perturbation found is "
                   f"{hi:.3g} times the box).")
    else:
        out.append(f"It is NOT robustly stable over {box}{which}: a perturbation inside "
                   f"the box ({hi:.3g} times its size) destabilises the loop"
                   + (f" at {wc.frequency:.4g} rad/s" if wc is not None else "")
                   + f"; margin between {lo:.3g}"
                   + (" (valid, not refined once the goal was disproved)"
                      if best.lower_bound_is_unrefined else "") + f" and {hi:.3g}.")
    return out
