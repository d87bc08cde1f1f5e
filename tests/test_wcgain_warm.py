"""Neighbour warm starts of ``flexsat.wcgain``'s split-structure solves (issue 16 speed).

Each split-structure D,G solve starts from the scalings of the nearest frequency already
evaluated and stops once they prove the level. Checked against the previous path (a
rough cold solve, then a full one from the previous solve): the same certified decision
and bounds, and against dense sampling of the box (no sample above the upper bound).
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

import flexsat
import flexsat.robust.wcgain as wg
from test_wcgain import two_mode_system


@pytest.fixture(scope="module")
def system():
    # repeated real parameters (c enters both modes): the split structure is used
    return two_mode_system()


def test_neighbour_warm_start_same_decision_and_sampling(system, monkeypatch):
    assert any(r > 1 for _, r in system.blocks)  # a repeated block: split solves run
    warm = flexsat.wcgain(system, seed=3)
    monkeypatch.setattr(wg, "_NEIGHBOUR_WARM", False)
    cold = flexsat.wcgain(system, seed=3)
    assert warm.certified and cold.certified
    assert warm.lower == pytest.approx(cold.lower, rel=1e-9)
    assert warm.upper == pytest.approx(cold.upper, rel=1e-9)
    assert warm.upper <= 1.05 * warm.lower
    # dense sampling of the box (grid and corners): no gain above the certified bound
    names = [n for n, _ in system.blocks]
    worst = 0.0
    for point in itertools.product(np.linspace(-1, 1, 9), repeat=len(names)):
        gam = flexsat.hinfnorm(system.substitute_normalized(
            dict(zip(names, point, strict=True)))).gamma
        assert gam <= warm.upper * (1 + 1e-9)
        worst = max(worst, gam)
    assert worst <= warm.lower * (1 + 1e-6)  # and the verified lower bound is the worst
