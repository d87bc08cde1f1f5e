"""Tests of ``worst_case_channel_gains`` (study-level wcgain) and the campaign figures."""

from __future__ import annotations

import math

import numpy as np
import pytest

import flexsat


@pytest.fixture(scope="module")
def pieces():
    """Spacecraft A, 2 modes per appendage, uncertain solar-array frequencies only."""
    from flexsat.aocs.avionics import Avionics
    from flexsat.aocs.problems import axis_inertias
    from flexsat.aocs.study import initial_controller, truncate_modes
    from flexsat.aocs.weights import AxisSpec
    from flexsat.examples import benchmark_spacecraft
    from flexsat.spacecraft.description import Spacecraft

    sc = truncate_modes(benchmark_spacecraft(), {"antenna": 2, "solar_array": 2})
    data = sc.to_dict()
    data["uncertainty"] = {"solar_array": {"frequencies_percent": 30.0,
                                           "mass_percent": 20.0}}
    sc = Spacecraft.model_validate(data)
    model = flexsat.angular_model(sc)
    specs = [AxisSpec(2 * math.pi * 0.1, 0.7, j) for j in axis_inertias(model)]
    k = initial_controller(specs, 0).value
    return {"spacecraft": sc, "controller": k, "specs": specs, "avionics": Avionics(),
            "channel_norms": {"performance": 0.0, "rolloff": 0.7}}


def test_worst_case_verified_on_the_rebuilt_spacecraft(pieces):
    from flexsat.aocs.analysis import closed_loop
    from flexsat.aocs.problems import disturbance_rejection_problem
    from flexsat.aocs.worst_case_gains import worst_case_channel_gains
    from flexsat.spacecraft.uncertainty import perturbed_spacecraft

    out = worst_case_channel_gains(pieces)
    perf = out["performance"]
    assert perf["certified"] and perf["lower"] <= perf["upper"] <= 1.05 * perf["lower"]
    assert perf["lower"] >= perf["nominal"]
    # independent path: the description perturbed to the worst-case values
    sc = perturbed_spacecraft(pieces["spacecraft"], perf["worst_case_values"],
                              validate=False)
    prob = disturbance_rejection_problem(flexsat.angular_model(sc), pieces["specs"],
                                         pieces["avionics"])
    gain = flexsat.hinfnorm(closed_loop(prob, pieces["controller"])).gamma
    assert gain == pytest.approx(perf["lower"], rel=1e-5)
    # nominal from the nominal description
    prob0 = disturbance_rejection_problem(flexsat.angular_model(pieces["spacecraft"]),
                                          pieces["specs"], pieces["avionics"])
    nominal = flexsat.hinfnorm(closed_loop(prob0, pieces["controller"])).gamma
    assert perf["nominal"] == pytest.approx(nominal, rel=1e-5)
    # a few random spacecraft of the box stay below the upper bound
    rng = np.random.default_rng(0)
    from flexsat.spacecraft.uncertainty import uncertain_parameters

    params = uncertain_parameters(pieces["spacecraft"])
    for _ in range(5):
        vals = {p.name: p.value(rng.uniform(-1, 1)) for p in params}
        prob = disturbance_rejection_problem(
            flexsat.angular_model(perturbed_spacecraft(pieces["spacecraft"], vals,
                                                       validate=False)),
            pieces["specs"], pieces["avionics"])
        assert flexsat.hinfnorm(closed_loop(prob, pieces["controller"])).gamma <= \
            perf["upper"]
    roll = out["rolloff"]
    assert not roll["depends_on_parameters"] and roll["lower"] == roll["upper"] == 0.7


def test_bad_input(pieces):
    from flexsat.aocs.worst_case_gains import worst_case_channel_gains

    with pytest.raises(TypeError, match="result_or_pieces"):
        worst_case_channel_gains(3)
    with pytest.raises(ValueError, match="missing"):
        worst_case_channel_gains({"spacecraft": pieces["spacecraft"]})


def test_campaign_figures_from_the_result_alone(pieces, tmp_path):
    pytest.importorskip("distributed")
    from flexsat.campaigns.montecarlo import read_campaign
    from flexsat.campaigns.setup import campaign_setup
    from flexsat.plots.campaign import campaign_figures, worst_samples_figure

    setup = campaign_setup(pieces["spacecraft"], pieces["controller"], pieces["specs"],
                           pieces["avionics"],
                           scenario={"initial_error_deg": 1.0, "torque_axis": 0,
                                     "torque_nm": 5.0, "torque_start": 10.0,
                                     "torque_duration": 1.0},
                           timepts=np.arange(0.0, 20.0 + 1e-9, 0.1))
    mc = flexsat.montecarlo(setup, samples=6, seed=0, workers=1,
                            output=tmp_path / "c.parquet")
    back = read_campaign(tmp_path / "c.parquet")
    figs = campaign_figures(back)
    assert set(figs) == {"margins", "envelope", "worst"}
    for fig in figs.values():
        fig.savefig(tmp_path / "f.png")
        assert (tmp_path / "f.png").stat().st_size > 1000
    with pytest.raises(ValueError, match="metric"):
        worst_samples_figure(mc, metric="nope")



def test_study_fields_wcgain_branch_and_bands_reach_wcgain(pieces, monkeypatch):
    # [robustness] wcgain_branch / wcgain_bands: validated (>= 0 / >= 1, defaults 0 / 1)
    # and passed as wcgain's branch / bands by the study's worst-case gains step
    import flexsat.robust.wcgain as wg
    from flexsat.aocs.study_config import RobustnessConfig, StudyError, validate_study
    from flexsat.aocs.worst_case_gains import study_channel_gains

    assert RobustnessConfig().wcgain_branch == 0 and RobustnessConfig().wcgain_bands == 1
    base = {"nominal": {"bandwidth": [0.1, 0.1, 0.1], "order": 2}}
    with pytest.raises(StudyError, match="wcgain_branch"):
        validate_study({**base, "robustness": {"wcgain_branch": -1}})
    with pytest.raises(StudyError, match="wcgain_bands"):
        validate_study({**base, "robustness": {"wcgain_bands": 0}})
    config = validate_study({**base, "robustness": {"worst_case_gains": True,
                                                     "wcgain_branch": 3,
                                                     "wcgain_bands": 2}})
    seen = []
    real = wg.wcgain

    def spy(*args, **kwargs):
        seen.append((kwargs.get("branch"), kwargs.get("bands")))
        return real(*args, **kwargs)

    monkeypatch.setattr(wg, "wcgain", spy)
    perf = study_channel_gains(pieces, "d", config.robustness)["performance"]
    assert seen == [(3, 2)]
    assert perf["certified"] and perf["nominal"] <= perf["lower"] <= perf["upper"] <= \
        1.05 * perf["lower"]
