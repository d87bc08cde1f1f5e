"""Neighbour warm starts of ``flexsat.wcgain``'s split-structure solves (issue 16 speed).

Each split-structure D,G solve starts from the scalings of the nearest frequency already
evaluated and stops once they prove the level. Checked against the previous path (a
rough cold solve, then a full one from the previous solve): the same certified decision
and bounds, and against dense sampling of the box (no sample above the upper bound).
"""

from __future__ import annotations

import itertools

import control
import numpy as np
import pytest

import flexsat
import flexsat.robust.wcgain as wg
from flexsat.uncertain import ureal


@pytest.fixture(scope="module")
def system():
    # repeated real parameters (c enters both modes): the split structure is used
    s = control.tf("s")
    k1 = ureal("k1", 1.0, percent=20)
    k2 = ureal("k2", 4.0, percent=30)
    c = ureal("c", 0.2, percent=40)
    g1 = 1 / (s ** 2 + c * s + k1)
    g2 = 0.5 / (s ** 2 + 0.1 * c * s + k2)
    return flexsat.series(g1 + g2, 1 / (0.05 * s + 1))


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
