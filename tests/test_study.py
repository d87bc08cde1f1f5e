"""The design study end to end on a reduced spacecraft, checked by recomputation."""

from __future__ import annotations

import json
import math
import warnings
from pathlib import Path

import control
import numpy as np
import pytest

import flexsat
from flexsat.aocs.avionics import Avionics
from flexsat.aocs.problems import axis_inertias, disturbance_rejection_problem
from flexsat.aocs.study import run_study, truncate_modes
from flexsat.aocs.study_config import StudyError, validate_study
from flexsat.aocs.weights import AxisSpec
from flexsat.examples import benchmark_spacecraft
from flexsat.report.writer import write_report

REDUCED = {
    "name": "reduced study",
    "model": {"modes": {"antenna": 4, "solar_array": 3}},
    "nominal": {"bandwidth": [0.1, 0.1, 0.1], "order": 2},
    "challenging": {"bandwidth": [1.0, 1.0, 1.0], "low_order": 2, "order": 4,
                    "rolloff_frequency": [6.0, 6.0, 6.0]},
    "synthesis": {"starts": 1, "max_iterations": 40},
    "robustness": {"enabled": False},
    "time_domain": {"duration_s": 100.0, "step_s": 0.01},
}


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    config = validate_study(REDUCED)
    result = run_study(config)
    out = write_report(result, tmp_path_factory.mktemp("report") / "flexsat-report")
    return result, out, json.loads((out / "results.json").read_text())


def controller_from(entry: dict) -> control.StateSpace:
    k = entry["controller"]
    return control.ss(np.array(k["A"]).reshape(-1, len(k["A"])) if k["A"] else np.zeros((0, 0)),
                      np.array(k["B"]).reshape(-1, 6), np.array(k["C"]).reshape(3, -1),
                      np.array(k["D"]))


def test_report_files(study):
    _, out, data = study
    names = {p.name for p in out.iterdir()}
    assert {"report.html", "results.json", "time_responses.png", "controllers_bode.png",
            "nichols_nominal.png", "nichols_challenging.png"} <= names
    html = (out / "report.html").read_text()
    assert "Synthesis (Table 4)" in html and "<img src='nichols_nominal.png'" in html
    assert data["frequency_unit"] == "Hz"
    assert data["model"]["states"] == 2 * (4 + 3)


def test_norms_recomputed_with_slicot(study):
    # closed loops rebuilt from results.json with python-control; norms by SLICOT AB13DD
    result, _, data = study
    sc = truncate_modes(benchmark_spacecraft(), REDUCED["model"]["modes"])
    import flexsat

    model = flexsat.angular_model(sc)
    inertias = axis_inertias(model)
    for name in ("nominal", "challenging low order", "challenging"):
        entry = data["designs"][name]
        f = 1.0 if name.startswith("challenging") else 0.1
        specs = [AxisSpec(2 * math.pi * f, 0.7, j) for j in inertias]
        prob = disturbance_rejection_problem(model, specs, Avionics())
        cl = prob.plant.lft(controller_from(entry), nu=3, ny=6)
        assert np.linalg.eigvals(cl.A).real.max() < 0
        gamma = control.linfnorm(cl)[0]
        assert gamma == pytest.approx(entry["channel_norms"]["performance"], rel=1e-6)
        assert entry["gamma_recomputed"] >= gamma * (1 - 1e-6)
        assert entry["closed_loop_stable"] is True


def test_margins_recomputed_with_python_control(study):
    # python-control's stability_margins on the loop's frequency response (FRD route)
    result, _, data = study
    from flexsat.aocs.analysis import axis_loop

    d = result.designs["nominal"]
    prob = disturbance_rejection_problem(result.model, result.specs["nominal"], Avionics())
    w = np.logspace(-3, 3.5, 20000)
    for axis in range(3):
        loop = axis_loop(prob, d.controller, axis)
        frd = control.frd(loop.frequency_response(w).frdata, w)
        gm, pm, _, _, wgc, _ = control.stability_margins(frd)
        ours = data["designs"]["nominal"]["margins"][axis]
        assert ours["phase_margin_deg"] == pytest.approx(pm, abs=0.2)
        assert ours["gain_crossover_rad_s"] == pytest.approx(wgc, rel=2e-3)


def test_low_order_fails_and_roll_off_shapes(study):
    result, _, _ = study
    d = result.designs
    assert d["nominal"].gamma_check < d["challenging low order"].gamma_check
    assert d["challenging"].controller_stable            # strong stabilisation
    assert {"rolloff[x.theta]", "rolloff[z.omega]"} <= set(d["challenging"].channel_norms)


def test_time_response_decoupling(study):
    result, _, data = study
    r = result.responses["nominal"]
    t = r.time
    after = t > 80.0
    # 1 deg initial error decays; the pulse on X moves X far more than Y and Z
    assert abs(r.outputs[0, np.searchsorted(t, 79.0)]) < 0.05
    dx = np.abs(r.outputs[0, after]).max()
    assert dx > 5 * max(np.abs(r.outputs[1, after]).max(), np.abs(r.outputs[2, after]).max())


def test_report_is_replaced_atomically(study, tmp_path, monkeypatch):
    result, _, _ = study
    out = write_report(result, tmp_path / "rep")
    before = (out / "results.json").read_text()
    import flexsat.report.writer as writer

    def broken(*args, **kwargs):
        raise RuntimeError("interrupted")

    monkeypatch.setattr(writer, "_html", broken)
    with pytest.raises(RuntimeError, match="interrupted"):
        write_report(result, tmp_path / "rep")
    assert (out / "results.json").read_text() == before      # old report intact
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rep"]   # no half folder left


@pytest.mark.parametrize(("mutate", "message"), [
    (lambda d: d["nominal"].update(bandwith=[0.1, 0.1, 0.1]), "nominal.bandwith"),
    (lambda d: d["nominal"].update(bandwidth=[0.1, 0.1]), "needs 3 values"),
    (lambda d: d["challenging"].update(bandwidth=[1.0, 120.0, 1.0]),
     "challenging.bandwidth (y axis) is 120 Hz, at or above the reaction wheels"),
    (lambda d: d.update(frequency_unit="rpm"), "frequency_unit"),
    (lambda d: d["synthesis"].update(starts=0), "synthesis.starts"),
])
def test_bad_study_files(mutate, message):
    data = json.loads(json.dumps(REDUCED))
    mutate(data)
    with pytest.raises(StudyError, match=message.replace("(", r"\(").replace(")", r"\)")):
        validate_study(data)


@pytest.mark.slow
def test_robustness_loop_bound_is_valid():
    # the margin lower bound of robstab must be a true bound: random perturbations of the
    # box scaled to it never destabilise the loop (an independent check by eigenvalues)
    import flexsat
    from flexsat.aocs.analysis import closed_loop
    from flexsat.spacecraft.uncertainty import perturbed_spacecraft, uncertain_parameters

    data = json.loads(json.dumps(REDUCED))
    data.update(model={"modes": {"antenna": 2, "solar_array": 2}}, challenging=None,
                robustness={"enabled": True, "max_redesigns": 1, "frequency_points": 30,
                            "max_points": 120})
    result = run_study(validate_study(data))
    entry = result.robustness[0].analysis
    assert 0 < entry.margin_lower <= entry.margin_upper
    assert "robustly stable" in result.conclusion or "NOT proven" in result.conclusion
    k = result.designs["nominal"].controller
    params = uncertain_parameters(result.spacecraft)
    rng = np.random.default_rng(0)
    scale = min(entry.margin_lower, 1.0)
    for _ in range(50):
        d = scale * rng.choice([-1.0, 1.0], len(params))
        values = {p.name: p.value(x) for p, x in zip(params, d, strict=True)}
        g = flexsat.angular_model(perturbed_spacecraft(result.spacecraft, values,
                                                       validate=False))
        cl = closed_loop(disturbance_rejection_problem(g, result.specs["nominal"], Avionics()),
                         k)
        assert np.linalg.eigvals(cl.A).real.max() < 0


def perturbed_model(sc, values: dict):
    """Angular model of ``sc`` rebuilt with the physical parameter ``values`` (no LFR)."""
    from flexsat.spacecraft.uncertainty import perturbed_spacecraft

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        return flexsat.angular_model(perturbed_spacecraft(sc, values, validate=False))


def assert_redesign_stabilises(result, values: dict, specs, design: str, redesign: str):
    """The worst-case spacecraft ``values`` puts a pole of ``design``'s loop on the axis,
    and ``redesign`` stabilises it (eigenvalues of the rebuilt loop)."""
    from flexsat.aocs.analysis import closed_loop

    prob = disturbance_rejection_problem(perturbed_model(result.spacecraft, values), specs,
                                         Avionics())
    a0 = closed_loop(prob, result.designs[design].controller).A
    a1 = closed_loop(prob, result.designs[redesign].controller).A
    assert abs(np.linalg.eigvals(a0).real.max()) < 1e-5
    assert np.linalg.eigvals(a1).real.max() < 0


def wide_box_study(tmp_path, widen):
    """Reduced study (2 modes per appendage) on spacecraft A with a widened box."""
    sc = json.loads((Path(__file__).parents[1] / "src/flexsat/data/spacecraft_a.json")
                    .read_text())
    widen(sc["uncertainty"])
    path = tmp_path / "wide_box.json"
    path.write_text(json.dumps(sc))
    data = json.loads(json.dumps(REDUCED))
    data.update(spacecraft=str(path), model={"modes": {"antenna": 2, "solar_array": 2}},
                synthesis={"starts": 1, "max_iterations": 40, "full_order": False},
                robustness={"enabled": True, "max_redesigns": 1, "frequency_points": 20,
                            "max_points": 40},
                time_domain={"duration_s": 20.0, "step_s": 0.01})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # non-physical corners of the box
        return run_study(validate_study(data))


def test_box_driving_a_mode_to_zero_frequency_is_rejected(tmp_path):
    """150 % on the frequencies puts ``w_i (1 + 1.5 delta) = 0`` at ``delta = -2/3``,
    inside the box: a non-physical box, rejected when the study loads its spacecraft
    (issue 17) rather than analysed (the worst case would be a mode at zero frequency).
    """
    from pydantic import ValidationError

    def widen(unc):
        for name in ("antenna", "solar_array"):
            unc[name]["frequencies_percent"] = 150.0

    with pytest.raises(ValidationError, match=r"uncertainty.antenna.frequencies_percent: "
                                              r"the box is not physical"):
        wide_box_study(tmp_path, widen)


def test_low_order_design_fails_the_rolloff_templates(study):
    # Table 5's point: without roll-off the low-order controller violates the templates
    # that the higher-order design meets (gamma over the same roll-off channels)
    result, _, data = study
    untuned = data["designs"]["challenging low order"]["untuned_channel_norms"]
    high = data["designs"]["challenging"]["channel_norms"]
    tuned = {k: v for k, v in high.items() if k.startswith("rolloff")}
    assert set(untuned) == set(tuned) and tuned
    assert max(untuned.values()) > 1.0
    assert max(untuned.values()) > max(tuned.values())
    assert "fails them" in data["designs"]["challenging low order"]["note"]


@pytest.mark.slow
def test_worst_case_redesign_improves_the_margin(tmp_path):
    """Fig. 10 of the paper: a box with +-85 % on the main-body inertia destabilises the
    challenging design inside the box; the worst case joins the design models."""

    result = wide_box_study(tmp_path, lambda unc: unc["main_body"].update(
        inertia_percent=85.0))
    step1, step2 = result.robustness[:2]
    first, second = step1.analysis, step2.analysis
    assert first.margin_upper < 1.0 and step1.decision.startswith("worst case added")
    assert step1.redesign == "challenging worst case" == second.design
    assert second.margin_upper > first.margin_upper
    assert second.margin_lower > first.margin_lower
    # independent: the worst-case spacecraft puts a pole on the axis with the original
    # controller, and the redesigned controller stabilises it
    assert_redesign_stabilises(result, first.worst_case.values(), result.specs["challenging"],
                               "challenging", "challenging worst case")


# --- the report draws what the study computed (issue 12) -------------------------------

def _ss_json(k: dict) -> control.StateSpace:
    """A state space from results.json (independent of the project's helpers)."""
    ny, nu = len(k["outputs"]), len(k["inputs"])
    n = len(k["A"])
    a = np.array(k["A"], dtype=float).reshape(n, n)
    b = np.array(k["B"], dtype=float).reshape(n, nu)
    c = np.array(k["C"], dtype=float).reshape(ny, n)
    return control.ss(a, b, c, np.array(k["D"], dtype=float).reshape(ny, nu))


def _lower_lft(p: control.StateSpace, k: control.StateSpace, ny: int, nu: int):
    """F_l(P, K) with u = K y, written out (x' = A x + B1 w + B2 u, y = C2 x + ...)."""
    nw, nz = p.ninputs - nu, p.noutputs - ny
    a, b, c, d = (np.asarray(m, dtype=float) for m in (p.A, p.B, p.C, p.D))
    b1, b2, c1, c2 = b[:, :nw], b[:, nw:], c[:nz], c[nz:]
    d11, d12, d21, d22 = d[:nz, :nw], d[:nz, nw:], d[nz:, :nw], d[nz:, nw:]
    ak, bk, ck, dk = (np.asarray(m, dtype=float) for m in (k.A, k.B, k.C, k.D))
    r = np.linalg.inv(np.eye(nu) - dk @ d22)          # u = R (Ck xk + Dk C2 x + Dk D21 w)
    s = np.eye(ny) + d22 @ r @ dk                     # y = S (C2 x + D21 w) + D22 R Ck xk
    acl = np.block([[a + b2 @ r @ dk @ c2, b2 @ r @ ck],
                    [bk @ s @ c2, ak + bk @ d22 @ r @ ck]])
    bcl = np.vstack([b1 + b2 @ r @ dk @ d21, bk @ s @ d21])
    ccl = np.hstack([c1 + d12 @ r @ dk @ c2, d12 @ r @ ck])
    dcl = d11 + d12 @ r @ dk @ d21
    return control.ss(acl, bcl, ccl, dcl)


def test_every_channel_norm_recomputed_from_results_json(study):
    # results.json alone: the plants and channels each design was tuned against and its
    # controller; the closed loop written out above, norms by SLICOT AB13DD
    # (control.linfnorm); the roll-off channels again from the template formula
    _, _, data = study
    assert data["problems"]
    for name, d in data["designs"].items():
        if d["controller"] is None:
            continue
        k = _ss_json(d["controller"])
        gamma = d["gamma_recomputed"]
        for key in d["problems"]:
            prob = data["problems"][key]
            cl = _lower_lft(_ss_json(prob["plant"]), k, prob["nmeas"], prob["ncon"])
            for ch in prob["channels"]:
                sub = cl[ch["outputs"], ch["inputs"]]
                g = control.linfnorm(sub)[0]
                label = (prob["name"] if len(prob["channels"]) == 1
                         else f"{prob['name']}[{ch['name']}]")
                assert g <= gamma * (1 + 1e-6), (name, label)
                # AB13DD may miss the tip of a lightly damped peak by a few 1e-5 (measured
                # here on the full-order loop: 1.017978 at 4.99853 rad/s where a direct
                # solve at 4.99963 rad/s gives 1.018011, the reported norm)
                assert g == pytest.approx(d["channel_norms"][label], rel=1e-4), (name, label)
        for i, t in enumerate(d["templates"] or []):
            assert "sqrt(2) K_I" in t["formula"]
            w = np.logspace(-3, 5, 20000)
            s = 1j * w
            kresp = k.frequency_response(w).frdata      # (outputs, inputs, nw)
            for j, q in enumerate(("theta", "omega")):
                wu = np.sqrt(2) * t["K_I"][q] * (s / (100 * t["w_cut_rad_s"]) + 1) / (
                    s / t["w_cut_rad_s"] + 1)
                ratio = np.abs(kresp[i, 2 * i + j]) / np.abs(wu)
                assert ratio.max() <= gamma * (1 + 1e-6)
                assert ratio.max() == pytest.approx(
                    d["channel_norms"][f"rolloff[{'xyz'[i]}.{q}]"], rel=2e-3)


def test_drawn_templates_are_those_the_synthesis_used(study):
    # the dashed curves of controllers_bode.png against the synthesis's own roll-off
    # problem: its closed loop r_ij -> zr_i is exactly K_ij / Wu_ij (python-control's lft)
    from flexsat.plots import figures

    result, _, data = study
    d = result.designs["challenging"]
    fig = figures.controller_bode_figure([d], "t", templates_of=d)
    rolloff = next(p for p in d.problems if p.name == "rolloff")
    cl = rolloff.plant.lft(d.controller, nu=3, ny=6)
    checked = 0
    for i in range(3):
        for row in range(2):
            ax = fig.axes[row * 3 + i]
            (line,) = [ln for ln in ax.get_lines() if ln.get_label().startswith("template")]
            w, drawn = np.asarray(line.get_xdata()), np.asarray(line.get_ydata())
            col = 2 * i + row
            k = d.controller.frequency_response(w).frdata[i, col]
            t = cl.frequency_response(w).frdata[i, col]
            np.testing.assert_allclose(drawn, np.abs(k) / np.abs(t), rtol=1e-6)
            checked += 1
    assert checked == 6
    # the K_I drawn is the one reported in results.json, and where it came from
    for t, tj in zip(d.templates, data["designs"]["challenging"]["templates"], strict=True):
        assert tj["K_I"]["theta"] == t.static_gains[0]
        assert tj["K_I"]["omega"] == t.static_gains[1]
    assert any("low-order design" in t.gain_sources for t in d.templates)


def test_captions_follow_the_data(study):
    result, out, data = study
    html = (out / "report.html").read_text()
    d = result.designs["challenging"]
    assert d.gamma_check > 1 and not data["designs"]["challenging"]["specification_met"]
    assert "specification is MISSED" in result.conclusion
    assert "specification MISSED" in html
    assert "before and after the worst-case redesign" not in html    # no redesign ran
    full = data["designs"]["nominal full order"]
    if full["gamma_is_upper_bound"]:
        assert "upper bound (SB10AD on a regularised plant)" in html
    # margins table: phase crossover, delay margin; Hz and rad/s side by side
    assert "phase crossover (rad/s)" in html and "delay margin (s)" in html
    assert "bandwidth (Hz)" in html and "bandwidth (rad/s)" in html
    m = data["designs"]["nominal"]["margins"][0]
    assert m["delay_margin_s"] == pytest.approx(
        math.radians(m["phase_margin_deg"] % 360) / m["gain_crossover_rad_s"], rel=1e-9) or \
        m["delay_margin_s"] <= math.radians(m["phase_margin_deg"] % 360) / m[
            "gain_crossover_rad_s"]


def test_delay_margin_of_an_integrator_loop():
    # L = k e^{-s tau} / s: crossover at k, phase margin 90 deg, delay margin pi / (2 k)
    from flexsat.aocs.margins import loop_margins

    k = 3.0
    m = loop_margins(control.ss(control.tf([k], [1, 0])))
    assert m.gain_crossover == pytest.approx(k, rel=1e-9)
    assert m.delay_margin == pytest.approx(math.pi / (2 * k), rel=1e-9)


def test_time_response_figures_of_merit(study):
    result, _, data = study
    r = result.designs["nominal"].response
    t, th = r.data.time, r.data.outputs[:3]
    # settling time: |theta| stays within 5 % of the 1 deg error afterwards (before the pulse)
    for i in range(3):
        ts = r.settling_time_s[i]
        seg = (t >= ts) & (t < 80.0)
        assert np.all(np.abs(th[i, seg]) <= 0.05 + 1e-12)
        assert np.abs(th[i, (t < ts)]).max() > 0.05
    # wheel momentum: -int u dt, whose slope is -u (finite differences)
    h = r.wheel_momentum
    np.testing.assert_allclose(np.diff(h, axis=1) / np.diff(t),
                               -(r.data.outputs[3:6, 1:] + r.data.outputs[3:6, :-1]) / 2,
                               rtol=1e-9, atol=1e-9)
    assert data["time_responses"]["nominal"]["peak_after_pulse_deg"][0] == pytest.approx(
        np.abs(th[0, t >= 80.0]).max())


def test_nominal_only_study_has_time_responses(tmp_path):
    data = json.loads(json.dumps(REDUCED))
    data.update(model={"modes": {"antenna": 2, "solar_array": 2}}, challenging=None,
                synthesis={"starts": 1, "max_iterations": 20, "full_order": False},
                time_domain={"duration_s": 20.0, "step_s": 0.01})
    result = run_study(validate_study(data))
    assert result.final == "nominal" and result.designs["nominal"].response is not None
    out = write_report(result, tmp_path / "rep")
    assert (out / "time_responses.png").exists()
    assert "nominal" in json.loads((out / "results.json").read_text())["time_responses"]


def test_report_imports_no_study_building_block():
    # the report draws from the result only: it must not rebuild problems, loops or
    # templates (issue 12)
    import ast

    root = Path(__file__).resolve().parents[1] / "src" / "flexsat"
    banned = {"flexsat.aocs.problems", "flexsat.aocs.analysis", "flexsat.aocs.weights",
              "flexsat.aocs.avionics", "flexsat.aocs.study", "flexsat.aocs.design"}
    for path in [*(root / "report").glob("*.py"), *(root / "plots").glob("*.py")]:
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module:
                assert node.module not in banned, (path.name, node.module)
            if isinstance(node, ast.Import):
                assert not {a.name for a in node.names} & banned, path.name


def test_model_table_fits_80_columns():
    from typer.testing import CliRunner

    from flexsat.cli import app

    res = CliRunner().invoke(app, ["model", str(Path(__file__).resolve().parents[1]
                                                / "examples" / "spacecraft_a.toml")],
                             env={"COLUMNS": "80"})
    assert res.exit_code == 0, res.output
    rows = [ln for ln in res.output.splitlines() if "solar_array" in ln]
    assert len(rows) >= 2 and all("…" not in ln for ln in rows)
    assert any("0.788-24.209" in ln for ln in rows)
    assert all(len(ln) <= 80 for ln in res.output.splitlines() if "│" in ln or "─" in ln)


def test_box_scale_widens_the_analysed_box_exactly():
    # scaling the Delta inputs by s is the LFR of the description with every radius
    # times s: the closed loops at the same physical perturbation agree
    from flexsat.aocs.analysis import closed_loop
    from flexsat.aocs.worst_case import uncertain_closed_loop
    from flexsat.spacecraft.uncertainty import scaled_box, uncertain_parameters

    sc = truncate_modes(benchmark_spacecraft(), {"antenna": 2, "solar_array": 2})
    model = flexsat.angular_model(sc)
    specs = [AxisSpec(2 * math.pi * 0.1, 0.7, j) for j in axis_inertias(model)]
    from flexsat.aocs.design import initial_controller

    k = initial_controller(specs, 0).value
    m2, blocks = uncertain_closed_loop(sc, k, specs, Avionics(), box_scale=2.0)
    m1, blocks1 = uncertain_closed_loop(scaled_box(sc, 2.0), k, specs, Avionics())
    assert blocks == blocks1
    # the LFRs differ by scalings that commute with Delta: compare them closed by the
    # same Delta, Fu(M, Delta) = M22 + M21 Delta (I - M11 Delta)^-1 M12, per frequency
    nd = sum(r for _, r in blocks)
    rng = np.random.default_rng(1)
    for _ in range(3):
        delta = np.repeat(rng.uniform(-1, 1, len(blocks)), [r for _, r in blocks])
        closed = []
        for m in (m1, m2):
            resp = m.frequency_response(np.array([0.3, 7.0, 60.0])).frdata  # (out, in, w)
            out = []
            for f in range(resp.shape[2]):
                g = resp[:, :, f]
                m11, m12, m21, m22 = g[:nd, :nd], g[:nd, nd:], g[nd:, :nd], g[nd:, nd:]
                dm = np.diag(delta)
                out.append(m22 + m21 @ dm @ np.linalg.solve(np.eye(nd) - m11 @ dm, m12))
            closed.append(np.array(out))
        np.testing.assert_allclose(closed[1], closed[0], rtol=1e-8,
                                   atol=1e-10 * np.abs(closed[0]).max())
    wide = {p.name: p.radius for p in uncertain_parameters(scaled_box(sc, 2.0))}
    assert all(wide[p.name] == pytest.approx(2 * p.radius) for p in uncertain_parameters(sc))
    del closed_loop


def test_box_scale_that_makes_the_box_non_physical_is_rejected(tmp_path):
    from flexsat.aocs.study_config import load_study

    path = tmp_path / "study.toml"
    path.write_text('nominal = {bandwidth = [0.1, 0.1, 0.1]}\n[robustness]\nbox_scale = 11.0\n')
    with pytest.raises(StudyError, match=r"robustness.box_scale = 11: the widened box is not "
                                         r"physical(.|\n)*main_body.mass"):
        load_study(path)
    path.write_text('nominal = {bandwidth = [0.1, 0.1, 0.1]}\n[robustness]\nbox_scale = 0\n')
    with pytest.raises(StudyError, match="box_scale"):
        load_study(path)


def test_failed_redesign_stops_the_loop_with_its_reason(study, monkeypatch):
    # the branch of Fig. 10 where no controller of the structure stabilises the worst-case
    # model: the analysis (a worst case inside the box, at the nominal values) and the
    # synthesis failure are stand-ins; the loop must stop, say why, and add no design
    import flexsat.aocs.worst_case as wc
    from flexsat.aocs.results import MuCurves, RobustnessAnalysis, WorstCase, WorstCaseParameter
    from flexsat.tuning.hinfstruct import StabilizationError

    result = study[0]
    design = result.designs["challenging"]
    sc = benchmark_spacecraft()
    p = WorstCaseParameter("main_body.mass", 1450.0, 1450.0, 0.5)
    fake = RobustnessAnalysis("a", "challenging", 0.4, 0.5, True, 1.0,
                              WorstCase(0.5, 3.0, [p], [p]),
                              MuCurves(np.ones(1), np.zeros(1), np.ones(1)), 3, 0.0, "")
    monkeypatch.setattr(wc, "analyse", lambda *a, **k: fake)

    def fail(*args, **kwargs):
        raise StabilizationError("no stabilising controller", 0.25, np.zeros(1))

    monkeypatch.setattr(wc, "structured_design", fail)
    config = validate_study({**REDUCED, "robustness": {"max_redesigns": 2}})
    steps, redesigns = wc.robustness_loop(design, sc, Avionics(), config)
    assert redesigns == [] and len(steps) == 1 and steps[0].redesign is None
    assert steps[0].decision.startswith("redesign against the worst case failed")
    assert "0.25" in steps[0].decision


def test_loop_goes_on_while_either_end_of_the_margin_improves(study, monkeypatch):
    # after a redesign the goal is disproved again, so the analysis's lower end is valid
    # but unrefined (0.3, below the previous 0.4) while the verified worst case moved out
    # (0.5 -> 0.55): the margin did improve, and the loop goes on; an analysis that moves
    # neither end stops it. Stand-ins for the analyses and the syntheses.
    import flexsat.aocs.worst_case as wc
    from flexsat.aocs.results import MuCurves, RobustnessAnalysis, WorstCase, WorstCaseParameter

    result = study[0]
    design = result.designs["challenging"]
    sc = benchmark_spacecraft()
    p = WorstCaseParameter("main_body.mass", 1450.0, 1450.0, 0.5)

    def fake(lo, hi):
        return RobustnessAnalysis("a", "challenging", lo, hi, True, 1.0,
                                  WorstCase(hi, 3.0, [p], [p]),
                                  MuCurves(np.ones(1), np.zeros(1), np.ones(1)), 3, 0.0, "")

    seq = iter([fake(0.4, 0.5), fake(0.3, 0.55), fake(0.3, 0.55)])
    monkeypatch.setattr(wc, "analyse", lambda *a, **k: next(seq))
    monkeypatch.setattr(wc, "structured_design", lambda *a, **k: design)
    config = validate_study({**REDUCED, "robustness": {"max_redesigns": 3}})
    steps, redesigns = wc.robustness_loop(design, sc, Avionics(), config)
    assert len(redesigns) == 2 and len(steps) == 3
    assert "redesign 2" in steps[1].decision
    assert steps[2].decision == "the margin stopped improving: stop"


@pytest.mark.slow
def test_worst_case_gains_of_the_final_design(tmp_path):
    # robustness.worst_case_gains: the wcgain lower bound is reached by the reported
    # physical parameters (the rebuilt spacecraft's closed loop, norm by SLICOT AB13DD)

    data = json.loads(json.dumps(REDUCED))
    data.update(model={"modes": {"antenna": 2, "solar_array": 2}}, challenging=None,
                synthesis={"starts": 1, "max_iterations": 20, "full_order": False},
                robustness={"enabled": True, "max_redesigns": 0, "frequency_points": 20,
                            "max_points": 40, "worst_case_gains": True},
                time_domain={"duration_s": 20.0, "step_s": 0.01})
    result = run_study(validate_study(data))
    d = result.designs["nominal"]
    e = d.worst_case_gains["performance"]
    assert e["nominal"] == pytest.approx(d.channel_norms["performance"], rel=1e-6)
    assert e["nominal"] <= e["lower"] <= e["upper"] and e["certified"]
    g = perturbed_model(result.spacecraft, e["worst_case_values"])
    cl = disturbance_rejection_problem(g, d.specs, Avionics()).plant.lft(d.controller, 3, 6)
    assert control.linfnorm(cl)[0] == pytest.approx(e["lower"], rel=1e-4)
    out = write_report(result, tmp_path / "rep")
    assert "Worst-case gains over the box" in (out / "report.html").read_text()
    saved = json.loads((out / "results.json").read_text())
    assert saved["designs"]["nominal"]["worst_case_gains"]["performance"]["upper"] == \
        pytest.approx(e["upper"])


def test_widened_box_is_derived_exactly_and_its_worst_case_is_verified():
    """``robustness.widen_box`` (issue 14, Fig. 10): the analysis on the box widened ``c``
    times is derived from the one on the description's box by ``mu(c M) = c mu(M)``. Checked
    independently: the derived worst case lies inside the wider box and puts a closed-loop
    pole on the imaginary axis (eigenvalues of the rebuilt perturbed spacecraft's loop), and
    ``mussv`` of the Delta channels of the loop built on the wider box equals ``c`` times
    the one on the original box."""
    from flexsat.aocs.analysis import closed_loop
    from flexsat.aocs.design import initial_controller
    from flexsat.aocs.worst_case import analyse, uncertain_closed_loop, widened_analysis

    sc = truncate_modes(benchmark_spacecraft(), {"antenna": 2, "solar_array": 2})
    model = flexsat.angular_model(sc)
    specs = [AxisSpec(2 * math.pi * 0.1, 0.7, j) for j in axis_inertias(model)]
    k = initial_controller(specs, 0).value
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        entry = analyse(sc, k, specs, Avionics(), "pd", npts=20, max_points=40)
    assert entry.margin_lower > 1.0 and np.isfinite(entry.margin_upper)
    scale = 1.05 * entry.margin_upper
    wide = widened_analysis(entry, scale, sc, "pd, wide box")
    c = scale / entry.box_scale
    assert wide.box_scale == pytest.approx(scale)
    assert wide.margin_upper == pytest.approx(entry.margin_upper / c)
    assert wide.margin_upper < 1.0
    assert wide.margin_lower == pytest.approx(entry.margin_lower / c)
    np.testing.assert_allclose(wide.mu.upper, c * entry.mu.upper)
    wc = wide.worst_case
    assert wc.inside_box and wc.scale == pytest.approx(1 / 1.05)
    assert max(abs(p.delta) for p in wc.parameters) == pytest.approx(wc.scale)
    assert max(abs(p.delta) for p in wc.edge) == pytest.approx(1.0)
    g = perturbed_model(sc, wc.values())
    poles = np.linalg.eigvals(closed_loop(disturbance_rejection_problem(g, specs, Avionics()),
                                          k).A)
    assert abs(poles.real.max()) < 1e-5
    assert np.min(np.abs(np.abs(poles.imag) - wc.frequency)) < 1e-3 * wc.frequency
    # the identity behind the derivation, on the loops themselves
    m1, blocks = uncertain_closed_loop(sc, k, specs, Avionics())
    mc, _ = uncertain_closed_loop(sc, k, specs, Avionics(), box_scale=scale)
    nd = sum(r for _, r in blocks)
    w = np.array([wc.frequency])
    mu1, muc = (flexsat.mussv(m.frequency_response(w).frdata[:nd, :nd, 0],
                              [[-r, 0] for _, r in blocks], lower=False).upper
                for m in (m1, mc))
    assert muc == pytest.approx(c * mu1, rel=1e-3)


def test_widen_box_step_of_the_robustness_loop(study, monkeypatch):
    # the loop's branch for a design proven robustly stable on the box: with widen_box it
    # widens the box to widen_factor x the verified destabilising scale (derived, not
    # re-analysed) and goes on to the redesign there; stand-ins for the analysis (robustly
    # stable, worst case at 1.6 times the box) and a failing synthesis end the loop
    import flexsat.aocs.worst_case as wc
    from flexsat.aocs.results import MuCurves, RobustnessAnalysis, WorstCase, WorstCaseParameter
    from flexsat.spacecraft.uncertainty import uncertain_parameters
    from flexsat.tuning.hinfstruct import StabilizationError

    result = study[0]
    design = result.designs["challenging"]
    sc = benchmark_spacecraft()
    par = uncertain_parameters(sc)[0]
    p = WorstCaseParameter(par.name, par.nominal, par.value(1.6), 1.6)
    edge = WorstCaseParameter(par.name, par.nominal, par.value(1.0), 1.0)
    calls = []
    stable = RobustnessAnalysis("a", "challenging", 1.11, 1.6, True, 1.0,
                                WorstCase(1.6, 3.0, [p], [edge]),
                                MuCurves(np.ones(2), np.array([0.5, 0.6]),
                                         np.array([0.8, 0.9])), 3, 0.0, "")

    def fake_analyse(*args, **kwargs):
        calls.append(kwargs.get("box_scale"))
        return stable

    def fail(*args, **kwargs):
        raise StabilizationError("no stabilising controller", 0.25, np.zeros(1))

    monkeypatch.setattr(wc, "analyse", fake_analyse)
    monkeypatch.setattr(wc, "structured_design", fail)
    config = validate_study({**REDUCED, "robustness": {"max_redesigns": 1, "widen_box": True,
                                                       "widen_factor": 1.25}})
    steps, redesigns = wc.robustness_loop(design, sc, Avionics(), config)
    assert calls == [1.0] and redesigns == [] and len(steps) == 2
    assert "widened to 2" in steps[0].decision
    wide = steps[1].analysis
    assert wide.box_scale == pytest.approx(2.0)
    assert (wide.margin_lower, wide.margin_upper) == pytest.approx((0.555, 0.8))
    np.testing.assert_allclose(wide.mu.upper, [1.6, 1.8])
    assert wide.worst_case.inside_box and wide.worst_case.scale == pytest.approx(0.8)
    assert wide.worst_case.values() == {par.name: pytest.approx(par.value(1.6))}
    assert wide.worst_case.edge_values() == {par.name: pytest.approx(par.value(2.0))}
    assert steps[1].decision.startswith("redesign against the worst case failed")
    # a box that cannot be widened physically stops the loop and says why
    config = validate_study({**REDUCED, "robustness": {"widen_box": True, "widen_factor": 2}})
    big = RobustnessAnalysis("a", "challenging", 1.11, 60.0, True, 1.0,
                             WorstCase(60.0, 3.0, [p], [edge]), stable.mu, 3, 0.0, "")
    monkeypatch.setattr(wc, "analyse", lambda *a, **k: big)
    steps, redesigns = wc.robustness_loop(design, sc, Avionics(), config)
    assert len(steps) == 1 and "cannot be widened to 120" in steps[0].decision


@pytest.mark.slow
def test_widened_box_runs_the_worst_case_loop_end_to_end(tmp_path):
    """``widen_box`` on a reduced spacecraft A (2 modes per appendage, nominal design): the
    design proven robustly stable on the box fails on the widened one, its worst case
    joins the design models and the redesign stabilises that worst-case spacecraft
    (eigenvalues of the rebuilt loop, independent of the LFR)."""

    data = json.loads(json.dumps(REDUCED))
    data.update(model={"modes": {"antenna": 2, "solar_array": 2}}, challenging=None,
                robustness={"enabled": True, "max_redesigns": 1, "frequency_points": 20,
                            "max_points": 40, "widen_box": True})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        result = run_study(validate_study(data))
    steps = result.robustness
    first, wide = steps[0].analysis, steps[1].analysis
    assert first.robustly_stable and first.box_scale == 1.0
    assert wide.box_scale == pytest.approx(1.05 * first.margin_upper)
    assert wide.margin_upper < 1.0 and steps[1].redesign == "nominal worst case"
    assert len(steps) == 3 and steps[2].analysis.box_scale == pytest.approx(wide.box_scale)
    assert "widened" in result.conclusion
    # the conclusion on the widened box is the redesign's analysis (the loop's last)
    last = steps[2].analysis
    assert f"({last.label})" in result.conclusion
    assert f"{last.margin_upper:.3g}" in result.conclusion.split("(Fig. 10).")[1]
    assert_redesign_stabilises(result, wide.worst_case.values(), result.specs["nominal"],
                               "nominal", "nominal worst case")
    # the report's Fig. 19 / 20: the lower-bound curves of the analysis whose worst case
    # entered the redesign and of the redesign's re-check, their peaks in the caption
    from flexsat.report.writer import write_report

    write_report(result, tmp_path / "rep")
    html = (tmp_path / "rep" / "report.html").read_text()
    assert "<img src='mu_lower.png'" in html and (tmp_path / "rep" / "mu_lower.png").exists()
    peaks = [f"{float(a.mu.lower[a.mu.omega > 0].max()):.3g}" for a in (wide, steps[2].analysis)]
    assert f"the peak goes from {peaks[0]} to {peaks[1]}" in html


def test_fig10_example_study_loads_with_the_widening_step():
    from flexsat.aocs.study_config import load_study

    path = Path(__file__).resolve().parents[1] / "examples" / "study_a_fig10.toml"
    config, _ = load_study(path)
    assert config.robustness.widen_box and config.robustness.widen_factor == 1.05
    assert config.robustness.max_redesigns == 1 and config.challenging is not None


def test_mu_figure_draws_the_computed_bounds_solid_only_where_converged():
    # the figure is a function of the analysis: the dotted line carries every upper bound,
    # the solid one the converged ones only (NaN elsewhere), the dashed one the lower
    # bounds, all as computed (no recomputation)
    from flexsat.aocs.results import MuCurves, RobustnessAnalysis
    from flexsat.plots.figures import mu_figure

    w = np.array([0.0, 1.0, 2.0, 3.0, 4.0])
    up = np.array([0.2, 0.9, 0.5, 0.9, 0.3])
    lo = np.array([0.1, 0.1, 0.45, 0.1, 0.2])
    conv = np.array([True, False, True, False, True])
    a = RobustnessAnalysis("design", "d", 1.1, 2.0, True, 1.0, None,
                           MuCurves(w, lo, up, conv), 3, 0.0, "")
    fig = mu_figure([a], "t")
    lines = {ln.get_label(): ln for ln in fig.axes[0].get_lines()}
    dotted = lines["design: upper (dotted: certificate only)"]
    solid = lines["design: upper, converged"]
    lower = lines["design: lower"]
    assert dotted.get_linestyle() == ":"
    np.testing.assert_array_equal(dotted.get_ydata(), up[1:])
    np.testing.assert_array_equal(solid.get_ydata(), np.where(conv, up, np.nan)[1:])
    np.testing.assert_array_equal(lower.get_ydata(), lo[1:])
    # all converged: one solid upper line, as before the flag existed
    b = RobustnessAnalysis("design", "d", 1.1, 2.0, True, 1.0, None,
                           MuCurves(w, lo, up, np.ones(5, dtype=bool)), 3, 0.0, "")
    labels = [ln.get_label() for ln in mu_figure([b], "t").axes[0].get_lines()]
    assert "design: upper" in labels and "design: upper, converged" not in labels
    # none converged (a goal proven everywhere): the dotted certificate alone
    c = RobustnessAnalysis("design", "d", 1.1, 2.0, True, 1.0, None,
                           MuCurves(w, lo, up, np.zeros(5, dtype=bool)), 3, 0.0, "")
    labels = [ln.get_label() for ln in mu_figure([c], "t").axes[0].get_lines()
              if not ln.get_label().startswith("_")]  # (the line at mu = 1)
    assert labels == ["design: upper (dotted: certificate only)", "design: lower"]
