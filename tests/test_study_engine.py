"""Parallel starts in the study: [synthesis] workers / scheduler, CLI --workers/--scheduler."""

from __future__ import annotations

from importlib import resources

import pytest
from typer.testing import CliRunner

from flexsat.aocs.study_config import StudyError, load_study
from flexsat.cli import app

runner = CliRunner()


def bundled_text() -> str:
    return (resources.files("flexsat.data") / "study_a.toml").read_text()


def with_synthesis(tmp_path, extra: str):
    # the bundled study's own engine line (workers = 2) replaced by ``extra``
    text = "\n".join(line for line in bundled_text().splitlines()
                     if not line.startswith("workers ="))
    text = text.replace("[synthesis]", "[synthesis]\n" + extra, 1)
    path = tmp_path / "study.toml"
    path.write_text(text)
    return path


def test_synthesis_section_accepts_workers_and_scheduler(tmp_path):
    config, _ = load_study(with_synthesis(tmp_path, "workers = 2"))
    assert config.synthesis.workers == 2 and config.synthesis.scheduler is None
    config, _ = load_study(with_synthesis(tmp_path, 'scheduler = "tcp://10.0.0.1:8786"'))
    assert config.synthesis.scheduler == "tcp://10.0.0.1:8786"
    for bad, field in (("workers = 0", "workers"),
                       ('workers = 2\nscheduler = "tcp://h:1"', "workers or scheduler")):
        with pytest.raises(StudyError, match=field):
            load_study(with_synthesis(tmp_path, bad))


def test_cli_unreachable_scheduler_fails_before_any_computation(tmp_path):
    path = with_synthesis(tmp_path, "")
    res = runner.invoke(app, ["study", str(path), "--scheduler", "tcp://127.0.0.1:9",
                              "--out", str(tmp_path / "out"), "--quiet"])
    assert res.exit_code == 2, res.output
    assert "not reachable" in res.output
    assert not (tmp_path / "out").exists()


def test_cli_rejects_bad_workers(tmp_path):
    res = runner.invoke(app, ["demo", "--workers", "0", "--out", str(tmp_path / "o")])
    assert res.exit_code != 0
    assert not (tmp_path / "o").exists()


def test_study_opens_one_cluster_for_all_its_syntheses_with_the_serial_designs(monkeypatch):
    """``[synthesis] workers = 2``: one embedded cluster serves the study's three
    structured syntheses (each used to spawn its own), and the designs are the serial
    ones bit for bit (each start draws from its own seed)."""
    from pathlib import Path

    import numpy as np

    import flexsat.tuning._parallel as par
    from flexsat.aocs.study import run_study

    pytest.importorskip("distributed")
    path = Path(__file__).resolve().parents[1] / "examples" / "study_quick.toml"
    config, base = load_study(path)
    config = config.model_copy(update={"synthesis": config.synthesis.model_copy(
        update={"starts": 2, "max_iterations": 15})})
    opened = []
    real = par.embedded_cluster

    def counting(workers):
        opened.append(workers)
        return real(workers)

    monkeypatch.setattr(par, "embedded_cluster", counting)
    serial = run_study(config, base)
    assert opened == []
    parallel = run_study(config.model_copy(update={"synthesis": config.synthesis.model_copy(
        update={"workers": 2})}), base)
    assert opened == [2]
    structured = [n for n, d in serial.designs.items() if d.method == "hinfstruct"]
    assert len(structured) == 3
    for name in structured:
        a, b = serial.designs[name], parallel.designs[name]
        assert a.gamma == b.gamma
        for m in ("A", "B", "C", "D"):
            assert np.array_equal(getattr(a.controller, m), getattr(b.controller, m))
