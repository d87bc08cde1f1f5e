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
import flexsat.robust._wcsweep as wg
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


def test_sweep_skips_certified_points_same_bounds(system, monkeypatch):
    # the initial grid evaluated in increasing frequency, each point certified at once
    # and points inside a certified interval skipped, against the previous order (every
    # grid point evaluated before any certificate): the same verified lower bound and
    # certified level (the level is (1 + gap) lower unless a point raises it), fewer
    # frequencies, and every frequency evaluated certified or covered
    swept = flexsat.wcgain(system, seed=3)
    monkeypatch.setattr(wg, "_SWEEP", False)
    whole = flexsat.wcgain(system, seed=3)
    assert swept.certified and whole.certified
    assert swept.lower == pytest.approx(whole.lower, rel=1e-9)
    assert swept.upper == pytest.approx(whole.upper, rel=1e-9)
    # (here 5 frequencies instead of 66)
    assert swept.info["n_frequencies"] < whole.info["n_frequencies"] / 2
    pts = swept.info["points"]
    assert set(pts) == {w for w in swept.curves.omega if w > 0}
    assert all(p["path"] in ("split", "full", "branched") and p["time_s"] >= 0
               for p in pts.values())
    assert not swept.info["uncovered"]  # the certified intervals cover [0, inf)


@pytest.fixture(scope="module")
def chebyshev():
    """The T5 Chebyshev system (its repeated d1's split scalars are conservative: every
    point needs the full structure), its exact worst gain and its default wcgain."""
    from test_wcgain_branch import chebyshev_t5

    g, exact = chebyshev_t5()
    return g, exact, flexsat.wcgain(g)


def test_split_skipped_where_it_failed_nearby_same_bounds(chebyshev, monkeypatch):
    # a point skips the split-structure solve when the one last tried within 10 % in
    # frequency did not prove the level: on T5(d1) (1 + 0.2 d2) / (s^2 + 0.2 s + 1)
    # fewer split solves, the same certified bounds as trying it everywhere and the
    # closed-form worst case 1.2 ||h||_inf as the lower bound
    g, exact, skip = chebyshev
    monkeypatch.setattr(wg, "_SKIP_SPLIT", False)
    every = flexsat.wcgain(g)
    assert skip.certified and every.certified
    assert all(p["path"] == "full" for p in every.info["points"].values())
    assert skip.info["split_solves"] < every.info["split_solves"]
    assert skip.lower == pytest.approx(every.lower, rel=1e-9)
    assert skip.lower == pytest.approx(exact, rel=1e-6)
    assert skip.upper == pytest.approx(every.upper, rel=1e-9)


def test_full_solves_warm_from_cold_anchors_same_bounds(chebyshev, monkeypatch):
    # full-structure solves start from the nearest cold-started one (an anchor), never
    # from a warm-started one: the same certified bounds as every solve cold (_ANCHOR 0),
    # the closed-form worst case as the lower bound, fewer cold solves than points
    g, exact, anchored = chebyshev
    monkeypatch.setattr(wg, "_ANCHOR", 0.0)
    cold = flexsat.wcgain(g)
    assert anchored.certified and cold.certified
    assert anchored.lower == pytest.approx(exact, rel=1e-6)
    assert anchored.lower == pytest.approx(cold.lower, rel=1e-9)
    assert anchored.upper == pytest.approx(cold.upper, rel=1e-9)
    assert anchored.info["cold_full_solves"] < cold.info["cold_full_solves"]
    assert cold.info["cold_full_solves"] == cold.info["n_frequencies"]


def test_lower_bound_searches_on_dask_identical_to_serial(system):
    # the local searches of the lower bound (one per start) run as Dask tasks on an
    # embedded cluster: the serial outcome, bound for bound
    pytest.importorskip("distributed")
    serial = flexsat.wcgain(system, seed=3)
    par = flexsat.wcgain(system, seed=3, workers=2)
    assert par.lower == serial.lower and par.upper == serial.upper
    assert par.worst_case == serial.worst_case
    assert par.critical_frequency == serial.critical_frequency


def test_bad_parallel_arguments_fail_before_any_computation(system):
    with pytest.raises(ValueError, match="workers"):
        flexsat.wcgain(system, workers=0)
    with pytest.raises(TypeError, match="client must be a dask.distributed.Client"):
        flexsat.wcgain(system, client="tcp://127.0.0.1:1")
    with pytest.raises(ValueError, match="only one of"):
        flexsat.wcgain(system, workers=2, scheduler="tcp://127.0.0.1:1")


def test_bands_same_result_on_dask_and_sampling(system):
    # the initial grid in 3 bands, each swept on its own: on 2 Dask workers the serial
    # result of the same bands, bound for bound and frequency for frequency; the bounds
    # still hold against dense sampling of the box (independent of the certificates)
    pytest.importorskip("distributed")
    one = flexsat.wcgain(system, seed=3)
    serial = flexsat.wcgain(system, seed=3, bands=3)
    par = flexsat.wcgain(system, seed=3, bands=3, workers=2)
    assert len(serial.info["bands"]) == 3 and len(one.info["bands"]) == 1
    assert serial.certified and par.certified
    assert par.lower == serial.lower and par.upper == serial.upper
    assert np.array_equal(par.curves.omega, serial.curves.omega)
    assert np.array_equal(par.curves.upper, serial.curves.upper)
    assert par.info["intervals"] == serial.info["intervals"]
    # the level is set from the same lower bound: the same gap is aimed at
    assert serial.lower == one.lower
    assert serial.upper <= 1.05 * serial.lower
    names = [n for n, _ in system.blocks]
    for d in itertools.product((-1.0, 0.0, 1.0), repeat=len(names)):
        gam = flexsat.hinfnorm(system.substitute_normalized(dict(zip(names, d,
                                                                     strict=True)))).gamma
        assert gam <= serial.upper * (1 + 1e-9)


def test_bands_closed_form(chebyshev):
    # T5 Chebyshev case: the exact worst gain 1.2 ||h||_inf within the bounds of 4 bands
    g, exact, _ = chebyshev
    res = flexsat.wcgain(g, bands=4)
    assert res.certified
    assert res.lower == pytest.approx(exact, rel=1e-6)
    assert exact <= res.upper <= 1.05 * exact


def test_bad_bands_fail_before_any_computation(system):
    for bad in (0, -2, 1.5, True):
        with pytest.raises(ValueError, match="bands"):
            flexsat.wcgain(system, bands=bad)


def test_band_segments_partition_the_frequency_axis():
    # each band closes the gaps of its own share of [0, inf]: the shares tile the axis
    # (geometric means between neighbouring bands' end points) and hold their points
    from flexsat.robust._wcsweep import bands

    grid = np.geomspace(0.01, 1e4, 37)[::-1]
    split = bands(grid, 5)
    assert sum(p.size for p, _ in split) == grid.size and len(split) == 5
    assert split[0][1][0] == 0.0 and split[-1][1][1] == np.inf
    for (p, (_, hi)), (q, (lo2, _)) in zip(split[:-1], split[1:], strict=True):
        assert hi == lo2 == pytest.approx(np.sqrt(p[-1] * q[0]), rel=1e-12)
    for p, (lo, hi) in split:
        assert np.all((p > lo) & (p < hi)) and np.all(np.diff(p) > 0)
    assert len(bands(grid[:3], 8)) == 3  # never more bands than points


def test_log_distance_orders_bands_by_the_peak():
    # the bands nearest the worst case's peak run first on a cluster
    from flexsat.robust.wcgain import _log_distance

    assert _log_distance((10.0, 100.0), 50.0) == 0.0
    assert _log_distance((10.0, 100.0), 1.0) == pytest.approx(np.log(10.0))
    assert _log_distance((10.0, np.inf), 1e4) == 0.0
    assert _log_distance((0.0, 10.0), 1e3) == pytest.approx(np.log(100.0))
    assert _log_distance((1.0, 2.0), np.nan) == np.inf
