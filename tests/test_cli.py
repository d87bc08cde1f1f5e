"""The `flexsat` command line."""

from __future__ import annotations

import json
from pathlib import Path

import control
import numpy as np
from typer.testing import CliRunner

import flexsat
from flexsat.cli import app
from flexsat.examples import benchmark_spacecraft

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "spacecraft_a.toml"
runner = CliRunner()


def test_model_summary():
    res = runner.invoke(app, ["model", str(EXAMPLE)])
    assert res.exit_code == 0, res.output
    assert "64 states (32 modes)" in res.output
    assert "antenna_theta_e_dd" in res.output


def test_model_json_and_export(tmp_path):
    out = tmp_path / "model.npz"
    res = runner.invoke(app, ["model", str(EXAMPLE), "--json", "--export", str(out)])
    assert res.exit_code == 0, res.output
    summary = json.loads(res.output)
    assert summary["total_mass_kg"] == np.float64(1534.4127418463713)
    assert summary["model"]["states"] == 64
    fractions = summary["appendages"][0]["effective_mass_fractions"]
    assert all(0.0 <= v <= 1.0 for v in fractions.values())
    data = np.load(out)
    exported = control.ss(data["A"], data["B"], data["C"], data["D"])
    ref = flexsat.inverse_dynamics(benchmark_spacecraft())
    w = np.logspace(-1, 2, 50)
    assert np.allclose(exported.frequency_response(w).frdata, ref.frequency_response(w).frdata)
    assert list(data["outputs"])[-1] == "antenna_theta_a_dd"


def test_model_export_json(tmp_path):
    out = tmp_path / "model.json"
    res = runner.invoke(app, ["model", str(EXAMPLE), "--export", str(out)])
    assert res.exit_code == 0, res.output
    assert len(json.loads(out.read_text())["A"]) == 64


def test_bad_file_is_a_clear_error(tmp_path):
    bad = tmp_path / "bad.json"
    data = benchmark_spacecraft().to_dict()
    data["appendages"][0]["damping"][0] = 1.2
    bad.write_text(json.dumps(data))
    res = runner.invoke(app, ["model", str(bad)])
    assert res.exit_code == 2
    assert "appendages.antenna.damping" in res.output


def test_missing_file(tmp_path):
    res = runner.invoke(app, ["model", str(tmp_path / "none.toml")])
    assert res.exit_code == 2 and "not found" in res.output


SMALL_STUDY = """
name = "small campaign study"
spacecraft = "benchmark"
[model]
modes = {antenna = 2, solar_array = 2}
[nominal]
bandwidth = [0.1, 0.1, 0.1]
order = 0
[synthesis]
starts = 1
max_iterations = 10
max_time_s = 10.0
full_order = false
[robustness]
enabled = false
[time_domain]
duration_s = 20.0
torque_start_s = 10.0
"""


def test_montecarlo_command(tmp_path):
    pytest = __import__("pytest")
    pytest.importorskip("distributed")
    pytest.importorskip("pyarrow")
    from flexsat.campaigns.montecarlo import read_campaign

    study = tmp_path / "small.toml"
    study.write_text(SMALL_STUDY)
    out = tmp_path / "mc.parquet"
    report = tmp_path / "rep"
    res = runner.invoke(app, ["montecarlo", str(study), "--samples", "4", "--seed", "3",
                              "--workers", "1", "--out", str(out), "--quiet",
                              "--report", str(report)])
    assert res.exit_code == 0, res.output
    assert "unstable samples: 0 of 4" in res.output
    mc = read_campaign(out)
    assert len(mc.table) == 4 and mc.seed == 3 and mc.design == "nominal"
    assert mc.table["lfr_mismatch"].max() < 1e-8
    # the report's campaign section: its figures, and the table's numbers in results.json
    html = (report / "report.html").read_text()
    assert "Monte Carlo campaign of the nominal design" in html
    assert (report / "montecarlo_margins.png").exists()
    saved = json.loads((report / "results.json").read_text())["montecarlo"]
    assert saved["samples"] == 4 and saved["unstable"] == 0
    col = next(c for c in mc.table.columns if c.startswith("norm_"))
    assert saved["metrics"][col]["max"] == pytest.approx(float(mc.table[col].max()))


def test_montecarlo_command_bad_input(tmp_path):
    study = tmp_path / "small.toml"
    study.write_text(SMALL_STUDY)
    res = runner.invoke(app, ["montecarlo", str(study), "--samples", "0"])
    assert res.exit_code == 2 and "--samples" in res.output
    res = runner.invoke(app, ["montecarlo", str(study), "--samples", "3", "--scheduler",
                              "tcp://127.0.0.1:9"])
    assert res.exit_code == 2 and "cannot reach" in res.output
    sc = benchmark_spacecraft().model_copy(update={"uncertainty": None})
    (tmp_path / "bare.json").write_text(json.dumps(sc.to_dict()))
    study.write_text(SMALL_STUDY.replace('spacecraft = "benchmark"',
                                         'spacecraft = "bare.json"'))
    res = runner.invoke(app, ["montecarlo", str(study), "--samples", "3"])
    assert res.exit_code == 2 and "no uncertainty set" in res.output


def test_every_command_help_is_clean():
    # typer >= 0.20 raises its own Exit (not click's) for --help: it must pass through
    # the clean-error wrapper, not be printed as "error: Exit: 0"
    for command in ([], *([c] for c in ("model", "study", "demo", "appendage",
                                         "montecarlo"))):
        res = runner.invoke(app, [*command, "--help"])
        assert res.exit_code == 0, (command, res.output)
        assert "error:" not in res.output and "Exit" not in res.output, command


def test_a_refused_option_prints_one_error(tmp_path):
    study = tmp_path / "small.toml"
    study.write_text(SMALL_STUDY)
    res = runner.invoke(app, ["montecarlo", str(study), "--samples", "0"])
    assert res.exit_code == 2
    assert res.output.count("error:") == 1 and "Exit" not in res.output, res.output


def test_demo_runs_its_starts_serially_without_dask(monkeypatch):
    # the bundled study asks for a 2-process cluster; without the parallel extra the demo
    # still runs (serial starts: the same designs), where a user's own workers would fail
    import sys

    from flexsat.cli import _demo_config

    config, _ = _demo_config()
    assert config.synthesis.workers == 2 and config.robustness.widen_box
    monkeypatch.setitem(sys.modules, "distributed", None)  # import/find_spec now fail
    config, _ = _demo_config()
    assert config.synthesis.workers is None and config.synthesis.starts == 2
