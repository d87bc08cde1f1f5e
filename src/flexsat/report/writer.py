"""Write the design-review report of a study: HTML, JSON and PNG figures, atomically.

The report is a pure function of the `StudyResult`: it draws and tabulates what the study
computed and carried in its typed results (`flexsat.aocs.results`), and rebuilds no
problem, loop or template (it imports none of the study's building blocks).

Everything is written into a temporary folder beside the target, which replaces the
target only once complete: an interrupted run never leaves a half report that looks
complete. ``report.html`` opens offline (figures are files beside it, no script, no
network); ``results.json`` holds every number of the tables, each design's controller and
the standard problems it was tuned against (plants as state-space matrices, channels,
roll-off templates with their formula and ``K_I``), so that every channel norm can be
recomputed from the JSON alone (README, "Reading results.json").
"""

from __future__ import annotations

import html
import json
import math
import shutil
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from flexsat.aocs.results import DesignResult, RobustnessAnalysis, StudyResult, _num
from flexsat.plots import figures

__all__ = ["write_report", "results_dict"]

_SIGNALS_K = {"inputs": [f"{q}_{a}" for a in "xyz" for q in ("theta", "omega")],
              "outputs": ["u_x", "u_y", "u_z"]}


def _ss_dict(sys, inputs=None, outputs=None) -> dict | None:
    if sys is None:
        return None
    return {"A": np.asarray(sys.A).tolist(), "B": np.asarray(sys.B).tolist(),
            "C": np.asarray(sys.C).tolist(), "D": np.asarray(sys.D).tolist(),
            "inputs": list(inputs if inputs is not None else sys.input_labels),
            "outputs": list(outputs if outputs is not None else sys.output_labels)}


def _clean(x):
    """JSON-ready data: floats with inf/nan as strings, complex as [re, im]."""
    if isinstance(x, dict):
        return {str(k): _clean(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_clean(v) for v in x]
    if isinstance(x, np.ndarray):
        return _clean(x.tolist())
    if isinstance(x, complex | np.complexfloating):
        return [_num(x.real), _num(x.imag)]
    if isinstance(x, bool | np.bool_):
        return bool(x)
    if isinstance(x, int | np.integer):
        return int(x)
    if isinstance(x, float | np.floating):
        return _num(x)
    return x


def _unit(result: StudyResult) -> tuple[str, float]:
    """Return the study's frequency unit and its factor to rad/s."""
    unit = result.config.frequency_unit
    return unit, (2 * math.pi if unit == "Hz" else 1.0)


def _design_dict(d: DesignResult, problem_keys: dict[int, str]) -> dict:
    return {
        "role": d.role,
        "method": d.method,
        "order_per_axis": d.order_per_axis,
        "controller_states": None if d.controller is None else d.controller.nstates,
        "gamma": d.gamma,
        "gamma_recomputed": d.gamma_check,
        "gamma_is_upper_bound": d.upper_bound,
        "specification_met": d.meets_specification,
        "channel_norms": d.channel_norms,
        "untuned_channel_norms": d.untuned_norms,
        "synthesis_time_s": d.time_s,
        "closed_loop_stable": d.stable,
        "controller_stable": d.controller_stable,
        "stable_controller_required": d.stable_controller_required,
        "specifications_rad_s": [{"bandwidth": s.bandwidth, "damping": s.damping,
                                  "inertia": s.inertia} for s in d.specs],
        "problems": [problem_keys[id(p)] for p in d.problems],
        "templates": None if d.templates is None else [t.to_dict() for t in d.templates],
        "margins": d.margins,
        "controllers_per_axis": [
            {"axis": c.axis, "gain": list(c.gains), "zeros": [list(z) for z in c.zeros],
             "poles": list(c.poles), "static_gain": list(c.static_gains)}
            for c in d.controllers],
        "time_response": None if d.response is None else d.response.to_dict(),
        "worst_case_gains": d.worst_case_gains,
        "note": d.note,
        "success": d.success,
        "message": d.message,
        "controller": _ss_dict(d.controller, **_SIGNALS_K),
    }


def _analysis_dict(a: RobustnessAnalysis) -> dict:
    wc = a.worst_case
    return {
        "label": a.label, "design": a.design, "box_scale": a.box_scale,
        "margin_lower": a.margin_lower, "margin_upper": a.margin_upper,
        "margin_goal": a.margin_goal, "certified": a.certified,
        "robustly_stable": a.robustly_stable,
        "lower_bound_is_goal_limited": a.lower_bound_is_goal_limited,
        "lower_bound_is_unrefined": a.lower_bound_is_unrefined,
        "critical_frequency_rad_s": a.critical_frequency,
        "mu_peak_frequency_rad_s": a.mu.peak_frequency,
        "mu_peak_upper": float(a.mu.upper.max()) if a.mu.upper.size else None,
        "message": a.message, "delta_size": a.delta_size, "time_s": a.time_s,
        "worst_case": None if wc is None else {
            "scale": wc.scale, "inside_box": wc.inside_box, "frequency_rad_s": wc.frequency,
            "parameters": [{"name": p.name, "nominal": p.nominal, "value": p.value,
                            "change_percent": p.change_percent, "delta": p.delta}
                           for p in wc.parameters],
            "edge_values": wc.edge_values()},
        "mu": {"omega": a.mu.omega, "lower": a.mu.lower, "upper": a.mu.upper,
               # per point: the converged D, G bound (True) or a certificate stopped at
               # the level the analysis needed (False: mu may lie far below "upper")
               "upper_converged": (None if a.mu.upper_converged is None
                                   else [bool(c) for c in a.mu.upper_converged])},
    }


def results_dict(result: StudyResult) -> dict:
    """Return the study's numbers as plain JSON-ready data.

    Parameters
    ----------
    result : StudyResult
        Output of `flexsat.aocs.study.run_study`.

    Returns
    -------
    dict
        Config, spacecraft summary, the standard problems (plants and channels), designs
        (with controllers, templates, margins, time-response figures), robustness steps,
        timings, conclusion.
    """
    cfg = result.config
    problems: dict[str, dict] = {}
    keys: dict[int, str] = {}
    for name, d in result.designs.items():
        for p in d.problems:
            if id(p) not in keys:
                key = f"{name}/{p.name}"
                keys[id(p)] = key
                problems[key] = {
                    "name": p.name, "nmeas": p.nmeas, "ncon": p.ncon,
                    "channels": [{"name": p.channel_name(k) if len(p.channels) > 1 else p.name,
                                  "inputs": list(ins), "outputs": list(outs)}
                                 for k, (ins, outs) in enumerate(p.channels)],
                    "plant": _ss_dict(p.plant)}
    data = {
        "study": cfg.name,
        "frequency_unit": cfg.frequency_unit,
        "config": cfg.model_dump(mode="json"),
        "spacecraft": result.spacecraft.name,
        "spacecraft_summary": result.summary,
        "model": {"states": result.model.nstates, "n_modes": result.spacecraft.n_modes,
                  "axis_inertias_kgm2": [s.inertia for s in result.specs["nominal"]]},
        "specifications_rad_s": {
            k: [{"bandwidth": s.bandwidth, "damping": s.damping} for s in v]
            for k, v in result.specs.items()},
        "final_design": result.final,
        "problems": problems,
        "designs": {n: _design_dict(d, keys) for n, d in result.designs.items()},
        "robustness": [dict(_analysis_dict(s.analysis), decision=s.decision,
                            redesign=s.redesign) for s in result.robustness],
        "time_responses": {n: d.response.to_dict() for n, d in result.designs.items()
                           if d.response is not None},
        "timings_s": result.timings,
        "success": result.success,
        "message": result.message,
        "conclusion": result.conclusion,
    }
    return _clean(data)


def _db(x: float) -> str:
    return f"{20 * math.log10(x):+.2f} dB" if x > 0 and math.isfinite(x) else str(x)


def _figures(result: StudyResult, folder: Path) -> list[tuple[str, str]]:
    out = []

    def save(fig, name: str, caption: str) -> None:
        fig.savefig(folder / name, dpi=110)
        plt.close(fig)
        out.append((name, caption))

    for name, d in result.designs.items():
        if d.controller is None:
            continue
        slug = name.replace(" ", "_")
        flagged = [a.axis.upper() for a in d.axis_loops if a.crossover_modes]
        save(figures.nichols_figure(d, f"Nichols: {name} design"), f"nichols_{slug}.png",
             f"Nichols plots per axis, {name} design (Fig. 12, 14); red crosses: the critical "
             "points -180 + k 360 deg."
             + (f" Gain crossover on a flexible mode on axis {', '.join(flagged)}."
                if flagged else ""))
        if "performance" in d.closed_loops:
            g = d.channel_norms.get("performance", math.nan)
            verdict = ("below 0 dB: specification met" if g <= 1.0 else
                       f"the peak is above 0 dB: specification MISSED by {_db(g)}")
            save(figures.sensitivity_figure(d, f"Weighted acceleration sensitivity: {name}"),
                 f"sensitivity_{slug}.png",
                 f"Weighted acceleration sensitivity |Wq S_a| per axis, {name} design; "
                 f"channel norm {g:.4g} ({_db(g)}): {verdict}.")
    tuned = [d for d in result.designs.values() if d.templates and d.controller is not None]
    if tuned:
        ref = result.designs.get("challenging") if "challenging" in result.designs else tuned[0]
        shown = [d for d in result.designs.values() if d.controller is not None
                 and d.order_per_axis is not None and d.role != "nominal"]
        g = max((v for k, v in ref.channel_norms.items() if k.startswith("rolloff")),
                default=math.nan)
        save(figures.controller_bode_figure(shown, "Controllers with and without roll-off",
                                            templates_of=ref),
             "controllers_bode.png",
             "Frequency responses of the controllers per axis, with and without roll-off "
             f"(Fig. 15-17); dashed: the templates Wu the {ref.name} design was tuned "
             f"against (K_I per input in the templates table); its worst roll-off channel "
             f"norm |K/Wu| is {g:.4g}.")
    with_resp = [d for d in result.designs.values() if d.response is not None]
    if with_resp:
        td = result.config.time_domain
        save(figures.time_response_figure(
            with_resp, "Initial attitude error and torque pulse (full-order model)"),
            "time_responses.png",
            f"Responses to a {td.initial_error_deg:g} deg initial error on every axis and a "
            f"{td.torque_nm:g} N m, {td.torque_duration_s:g} s torque pulse on "
            f"{td.torque_axis.upper()} at {td.torque_start_s:g} s (Fig. 13, 18): attitude, "
            "control torque and reaction-wheel momentum.")
    analyses = [s.analysis for s in result.robustness]
    if analyses:
        redesigned = any(s.redesign for s in result.robustness)
        save(figures.mu_figure(analyses, "mu bounds over frequency"), "mu.png",
             ("Bounds of mu before and after the worst-case redesign (Fig. 19, 20)"
              if redesigned else f"Bounds of mu of the {analyses[0].design} design (no "
              "redesign was needed or possible)")
             + "; robust stability where the upper bound is below 1; the upper bound is "
             "solid where it is the converged D, G bound and dotted where it is only a "
             "certificate (a solve stopped once the bound was below the level the "
             "decision needed: mu may lie far below it there); the lower bound is 0 "
             "where no destabilising perturbation was verified at that frequency"
             + ("; analyses whose goal was disproved by a verified perturbation have their "
                "lower bound only (their upper bounds were not refined)."
                if any(a.lower_bound_is_unrefined for a in analyses) else "."))
        steps = list(result.robustness)
        first = next((k for k, s in enumerate(steps) if s.redesign), None)
        if first is not None:
            before = steps[first].analysis
            after = [s.analysis for s in steps[first + 1:]
                     if s.analysis.design != before.design]
            if after:
                # the peaks the figure marks (positive frequencies)
                peak = [float(np.max(a.mu.lower[a.mu.omega > 0], initial=0.0))
                        for a in (before, after[-1])]
                save(figures.mu_lower_figure(before, after, "mu lower bound, worst-case "
                                             "loop (Fig. 10)"), "mu_lower.png",
                     f"Verified mu lower bound of the {before.design} design (left, Fig. "
                     f"19) and of its worst-case redesign (right, Fig. 20) on the box x"
                     f"{before.box_scale:.3g}: the peak goes from {peak[0]:.3g} to "
                     f"{peak[1]:.3g} (above 1: a destabilising perturbation inside the "
                     "box).")
    return out


def _cell(v) -> str:
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.4g}" if math.isfinite(v) else str(v)
    return html.escape(str(v))


def _table(headers: list[str], rows: list[list]) -> str:
    head = "".join(f"<th>{html.escape(h)}</th>" for h in headers)
    body = "".join("<tr>" + "".join(f"<td>{_cell(v)}</td>" for v in r) + "</tr>" for r in rows)
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def _roots(values) -> str:
    if not len(values):
        return "-"
    return ", ".join(f"{complex(z).real:.4g}" if abs(complex(z).imag) < 1e-9 * max(1, abs(z))
                     else f"{complex(z).real:.4g}{complex(z).imag:+.4g}j" for z in values)


def _spacecraft_html(result: StudyResult) -> list[str]:
    s = result.summary
    parts = ["<h2>Spacecraft</h2>",
             f"<p>{html.escape(str(s['name']))}: total mass {s['total_mass_kg']:.4g} kg "
             f"(main body {s['main_body']['mass_kg']:.4g} kg), centre of gravity (GFF) "
             + ", ".join(f"{x:+.4f}" for x in s["center_of_gravity_gff_m"]) + " m.</p>"]
    inertia = np.asarray(s["inertia_at_cog_kgm2"])
    parts.append(_table(["inertia at the CoG (kg m^2)", "x", "y", "z"],
                        [[a, *row] for a, row in zip("xyz", inertia.tolist(), strict=True)]))
    rows = [[a["name"], a["kind"], a["mass_kg"], a["n_modes"],
             "-" if "frequency_range_hz" not in a else
             f"{a['frequency_range_hz'][0]:.4g} - {a['frequency_range_hz'][1]:.4g}",
             *(a.get("effective_mass_fractions", {}).get(k, "-")
               for k in ("x", "y", "z", "rx", "ry", "rz"))]
            for a in s["appendages"]]
    parts.append(_table(["appendage", "kind", "mass (kg)", "modes kept", "modes (Hz)",
                         "m_eff x", "y", "z", "rx", "ry", "rz"], rows))
    m = s["model"]
    parts.append(f"<p>Angular model {result.model.nstates} states ({m['n_modes']} modes); "
                 "first free-free modes (Hz): "
                 + ", ".join(f"{f:.4g}" for f in m["free_free_frequencies_hz"][:8]) + ".</p>")
    unc = s.get("uncertainty")
    if unc:
        scale = result.config.robustness.box_scale
        parts.append(f"<h3>Uncertainty box</h3><p>{unc['parameters']} real parameters, "
                     f"Delta {unc['delta_size']} x {unc['delta_size']}."
                     + ("" if scale == 1.0 else
                        f" The robustness analysis uses the box widened {scale:g} times "
                        "(robustness.box_scale): each parameter ranges over nominal +- "
                        f"{scale:g} x its radius.") + _widened_note(result) + "</p>")
        rows = [[n, lo, hi] for n, (lo, hi) in unc["intervals"].items()]
        parts.append(_table(["parameter", "min (description's box)", "max"], rows))
        for w in unc.get("warnings", []):
            parts.append(f"<p class='warn'>warning: {html.escape(w)}</p>")
    return parts


def _designs_html(result: StudyResult) -> list[str]:
    unit, k = _unit(result)
    parts = ["<h2>Specifications</h2>"]
    rows = []
    for n, d in result.designs.items():
        for ax, s in zip("xyz", d.specs, strict=True):
            rows.append([n, ax, s.bandwidth / k, s.bandwidth, s.damping, s.inertia])
    parts.append(_table(["design", "axis", f"bandwidth ({unit})", "bandwidth (rad/s)",
                         "damping", "axis inertia (kg m^2)"], rows))
    parts.append("<h2>Synthesis (Table 4)</h2>")
    rows = []
    for n, d in result.designs.items():
        kind = ("upper bound (SB10AD on a regularised plant)" if d.upper_bound
                else "recomputed norm")
        rows.append([n, d.method, "full" if d.order_per_axis is None else d.order_per_axis,
                     d.gamma, d.gamma_check, kind,
                     "met" if d.meets_specification else "MISSED", d.time_s,
                     "yes" if d.stable else "NO", d.controller_stable, d.note])
    parts.append(_table(["design", "method", "order / axis", "gamma (solver)",
                         "gamma (recomputed)", "gamma is", "specification (gamma <= 1)",
                         "time (s)", "closed loop stable", "controller stable", "note"], rows))
    rows = [[n, ch, v, "tuned"] for n, d in result.designs.items()
            for ch, v in d.channel_norms.items()]
    rows += [[n, ch, v, "not tuned for it"] for n, d in result.designs.items()
             for ch, v in d.untuned_norms.items()]
    parts.append("<h3>Channel norms</h3>")
    parts.append(_table(["design", "channel", "H-infinity norm", ""], rows))
    templated = [(n, d) for n, d in result.designs.items() if d.templates]
    if templated:
        parts.append("<h3>Roll-off templates (eq. 22)</h3><p>"
                     + html.escape(templated[0][1].templates[0].formula) + "</p>")
        rows = [[n, t.axis, t.w_cut / k, t.w_cut, t.static_gains[0], t.gain_sources[0],
                 t.static_gains[1], t.gain_sources[1]] for n, d in templated
                for t in d.templates]
        parts.append(_table(["design", "axis", f"w_cut ({unit})", "w_cut (rad/s)",
                             "K_I theta (N m/rad)", "from", "K_I omega (N m s/rad)", "from"],
                            rows))
    parts.append("<h2>Stability margins per axis</h2>")
    rows = []
    for n, d in result.designs.items():
        for a in d.axis_loops:
            m = a.margins
            flag = ("on a flexible mode at " + ", ".join(f"{x:.4g}" for x in a.crossover_modes)
                    + " rad/s" if a.crossover_modes else "no")
            rows.append([n, a.axis, m.gain_margin_db, m.phase_crossover, m.phase_margin_deg,
                         m.gain_crossover, m.delay_margin, len(m.gain_crossovers), flag])
    parts.append(_table(["design", "axis", "gain margin (dB)", "phase crossover (rad/s)",
                         "phase margin (deg)", "gain crossover (rad/s)", "delay margin (s)",
                         "gain crossovers", "crossover on a flexible mode"], rows))
    parts.append("<p>Gain margin: the smallest distance to 0 dB over the phase crossovers, "
                 "negative when the gain may only shrink by that much (a conditionally stable "
                 "loop). Delay margin: the smallest pure delay that destabilises the loop, "
                 "over all gain crossovers.</p>")
    rows = []
    for n, d in result.designs.items():
        for c in d.controllers:
            for j, q in enumerate(c.inputs):
                rows.append([n, c.axis, q, c.static_gains[j], c.gains[j], _roots(c.zeros[j]),
                             _roots(c.poles)])
    if rows:
        parts.append("<h2>Controllers per axis</h2><p>K(s) = k prod(s - z) / prod(s - p); "
                     "balanced realisations are in results.json.</p>")
        parts.append(_table(["design", "axis", "input", "K(0)", "k", "zeros (rad/s)",
                             "poles (rad/s)"], rows))
    rows = []
    for n, d in result.designs.items():
        r = d.response
        if r is None:
            continue
        for i, ax in enumerate("xyz"):
            rows.append([n, ax, r.peak_initial_deg[i], r.settling_time_s[i],
                         r.peak_after_pulse_deg[i], float(np.abs(r.data.outputs[3 + i]).max()),
                         float(np.abs(r.wheel_momentum[i]).max())])
    if rows:
        parts.append("<h2>Time domain (Fig. 13, 18)</h2>")
        parts.append(_table(["design", "axis", "peak before the pulse (deg)",
                             f"settling time to {100 * _settling_band(result):g} % (s)",
                             "peak after the pulse (deg)", "peak torque (N m)",
                             "peak wheel momentum (N m s)"], rows))
    return parts


def _settling_band(result: StudyResult) -> float:
    """Settling band of the study's time responses (relative)."""
    return next((d.response.settling_band for d in result.designs.values()
                 if d.response is not None), 0.05)


def _widened_note(result: StudyResult) -> str:
    """Sentence on the box the worst-case loop widened to (robustness.widen_box), if any."""
    wide = result.widened_analyses
    if not wide:
        return ""
    return (f" The worst-case loop widened the box to {wide[0].box_scale:.4g} times its "
            f"radius (robustness.widen_box), past the verified destabilising perturbation "
            f"of the {wide[0].design} design, whose analysis there is derived exactly "
            "(mu(c M) = c mu(M)).")


def _robustness_html(result: StudyResult) -> list[str]:
    if not result.robustness:
        return []
    parts = ["<h2>Robustness (mu-analysis, Fig. 10)</h2>"]
    rows = []
    for s in result.robustness:
        a = s.analysis
        meaning = ("where the proof of the goal stopped (robstab margin_goal="
                   f"{a.margin_goal:g}), not the design's margin"
                   if a.lower_bound_is_goal_limited else
                   "valid, not refined: the goal was disproved by a verified perturbation"
                   if a.lower_bound_is_unrefined else
                   ("certified bound" if a.certified else "not certified on every frequency"))
        rows.append([a.label, a.box_scale, a.margin_lower, meaning, a.margin_upper,
                     a.critical_frequency, a.mu.peak_frequency, s.decision, a.time_s])
    parts.append(_table(["analysis", "box scale", "margin lower bound", "lower bound is",
                         "margin upper bound (destabilising perturbation)",
                         "worst case: pole on the imaginary axis at (rad/s)",
                         "mu upper bound peaks at (rad/s)", "decision", "time (s)"], rows))
    rows = [[n, ch, e["nominal"], e["lower"], e["upper"], e["certified"],
             e["critical_frequency"],
             ", ".join(f"{k}={e['worst_case_values'][k]:.4g}" for k in sorted(
                 e["worst_case"], key=lambda k: -abs(e["worst_case"][k]))[:4])
             or ("independent of the parameters" if not e["depends_on_parameters"] else "-")]
            for n, d in result.designs.items() for ch, e in d.worst_case_gains.items()]
    if rows:
        parts.append("<h3>Worst-case gains over the box (wcgain)</h3><p>Per channel the "
                     "design was tuned for: nominal norm, verified lower bound (a "
                     "perturbation of the box reaching it), certified upper bound.</p>")
        parts.append(_table(["design", "channel", "nominal", "worst case: lower bound",
                             "upper bound", "certified", "critical frequency (rad/s)",
                             "worst-case parameters (first 4)"], rows))
    for s in result.robustness:
        wc = s.analysis.worst_case
        if wc is None:
            continue
        where = ("inside the analysed box: the design is NOT robustly stable on it"
                 if wc.inside_box else
                 "outside the analysed box (the loop is stable on the whole box along this "
                 "direction)")
        parts.append(f"<h3>Worst case of {html.escape(s.analysis.label)}</h3><p>Found at "
                     f"{wc.scale:.4g} times the analysed box ({where}); closed-loop pole on "
                     f"the imaginary axis at {wc.frequency:.4g} rad/s. Sorted by |delta| "
                     "(normalised to the analysed box).</p>")
        rows = [[p.name, p.nominal, p.value, p.change_percent, p.delta]
                for p in wc.parameters]
        parts.append(_table(["parameter", "nominal", "worst case", "change (%)",
                             "normalised delta"], rows))
    return parts


def _campaign_summary(mc) -> dict:
    """Min, median and max of every metric column of a campaign, and its counts."""
    df = mc.table
    metrics = {}
    for col in df.columns:
        if col.startswith(("norm_", "gain_margin", "phase_margin", "delay_margin",
                           "theta_peak", "torque_peak")):
            v = df[col].to_numpy(dtype=float)
            v = v[np.isfinite(v)]
            if v.size:
                metrics[col] = {"min": float(v.min()), "median": float(np.median(v)),
                                "max": float(v.max())}
    errors = int((df["error"].astype(str) != "").sum()) if "error" in df.columns else 0
    return {"design": mc.design, "samples": mc.samples, "seed": mc.seed,
            "unstable": int(mc.n_unstable), "errors": errors, "metrics": metrics,
            "worst": {k: [int(x) for x in v] for k, v in mc.worst.items()}}


def _campaign_html(mc, summary: dict, folder: Path) -> list[str]:
    from flexsat.plots.campaign import campaign_figures

    parts = [f"<h2>Monte Carlo campaign of the {html.escape(mc.design)} design</h2>",
             f"<p>{mc.samples} spacecraft drawn from the uncertainty box (uniform in each "
             f"normalised parameter, seed {mc.seed}), each rebuilt from its perturbed "
             f"description: {summary['unstable']} unstable, {summary['errors']} could not "
             "be evaluated.</p>"]
    parts.append(_table(["quantity", "min", "median", "max"],
                        [[k, v["min"], v["median"], v["max"]]
                         for k, v in summary["metrics"].items()]))
    captions = {"margins": "Margins over the samples, per axis.",
                "envelope": "Envelope of the time responses over the samples (min, max) "
                            "and the nominal response.",
                "worst": "Time responses of the worst samples."}
    for key, fig in campaign_figures(mc).items():
        name = f"montecarlo_{key}.png"
        fig.savefig(folder / name, dpi=110)
        plt.close(fig)
        parts.append(f"<figure><img src='{name}' alt='{captions.get(key, key)}'>"
                     f"<figcaption>{html.escape(captions.get(key, key))}</figcaption>"
                     "</figure>")
    return parts


def _html(result: StudyResult, data: dict, figs: list[tuple[str, str]],
          extra: list[str] | None = None) -> str:
    cfg = result.config
    parts = [f"<h1>{html.escape(cfg.name)}</h1>",
             f"<p>Spacecraft: {html.escape(result.spacecraft.name)}; angular model "
             f"{result.model.nstates} states ({result.spacecraft.n_modes} modes). "
             f"Specification frequencies in {cfg.frequency_unit} (tables give rad/s "
             "beside them); every result frequency in rad/s.</p>",
             f"<p class='conclusion'>{html.escape(result.conclusion)}</p>"]
    parts += _spacecraft_html(result)
    parts += _designs_html(result)
    parts += _robustness_html(result)
    parts.append("<h2>Figures</h2>")
    for name, caption in figs:
        parts.append(f"<figure><img src='{name}' alt='{html.escape(caption)}'>"
                     f"<figcaption>{html.escape(caption)}</figcaption></figure>")
    parts += extra or []
    parts.append("<h2>Timings</h2>")
    parts.append(_table(["step", "time (s)"], [[k, v] for k, v in result.timings.items()]))
    style = ("body{font-family:sans-serif;max-width:1200px;margin:2em auto;color:#222}"
             "table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #bbb;"
             "padding:3px 8px;font-size:90%}th{background:#eee}img{max-width:100%}"
             ".conclusion{font-weight:bold}.warn{color:#a60}figure{margin:2em 0}")
    return ("<!DOCTYPE html><html><head><meta charset='utf-8'><title>"
            f"{html.escape(cfg.name)}</title><style>{style}</style></head><body>"
            + "\n".join(parts) + "</body></html>")


def write_report(result: StudyResult, out: str | Path, campaign=None) -> Path:
    """Write ``report.html``, ``results.json`` and the figures into ``out``, atomically.

    Parameters
    ----------
    result : StudyResult
        Output of `flexsat.aocs.study.run_study`.
    out : str or Path
        Target folder; replaced as a whole when the new report is complete.
    campaign : MonteCarloResult, optional
        A Monte Carlo campaign of one of the study's designs (`flexsat.montecarlo`): the
        report gets its section (margin histograms, response envelope, worst samples,
        summary table) and ``results.json`` its summary.

    Returns
    -------
    Path
        The report folder.
    """
    out = Path(out).resolve()
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        data = results_dict(result)
        figs = _figures(result, tmp)
        extra: list[str] = []
        if campaign is not None:
            data["montecarlo"] = _clean(_campaign_summary(campaign))
            extra = _campaign_html(campaign, data["montecarlo"], tmp)
        (tmp / "results.json").write_text(json.dumps(data, indent=1), encoding="utf-8")
        (tmp / "report.html").write_text(_html(result, data, figs, extra), encoding="utf-8")
        old = None
        if out.exists():
            old = out.parent / f".{out.name}.old"
            if old.exists():
                shutil.rmtree(old)
            out.rename(old)
        tmp.rename(out)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out
