"""Spacecraft A's challenging design of the demo study, computed once per process.

The demo study (``flexsat.data/study_a.toml``) without its robustness step, its starts
run serially: the
challenging design (6th order per axis with roll-off) is the loop the campaign and
worst-case benchmarks analyse (Delta 152 x 152, 67 parameters).
"""

from __future__ import annotations

import functools
import time


@functools.lru_cache(maxsize=1)
def challenging_study():
    from importlib import resources

    from flexsat.aocs.study import run_study
    from flexsat.aocs.study_config import load_study

    with resources.as_file(resources.files("flexsat.data") / "study_a.toml") as path:
        config, base = load_study(path)
    # serial starts (the demo's 2-process cluster gives the same designs; benchmarks
    # time one process)
    config = config.model_copy(update={
        "robustness": config.robustness.model_copy(update={"enabled": False}),
        "synthesis": config.synthesis.model_copy(update={"workers": None})})
    t0 = time.perf_counter()
    result = run_study(config, base)
    return result, time.perf_counter() - t0
