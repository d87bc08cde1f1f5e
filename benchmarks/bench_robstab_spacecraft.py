"""Full ``robstab`` on the uncertain spacecraft A closed loop (issue 5 target: < 60 s).

The loop: spacecraft A's uncertain angular model (Delta 152 x 152, 67 real parameters of
the Table-6-like box) with avionics, closed by the nominal design of the study (one
2nd-order controller per axis, ``hinfstruct`` from the PD-based start, one start, seeded:
deterministic), analysed with the demo study's grid settings. AB13MD, the only other open
bound, does not return within 40 minutes at this size (``bench_mu``).
"""

from __future__ import annotations

import functools
import math
import time

import flexsat
from flexsat.aocs.avionics import Avionics
from flexsat.aocs.design import initial_controller
from flexsat.aocs.problems import axis_inertias, disturbance_rejection_problem
from flexsat.aocs.weights import AxisSpec
from flexsat.aocs.worst_case import analyse
from flexsat.examples import benchmark_spacecraft


@functools.lru_cache(maxsize=1)
def nominal_design():
    """Spacecraft A, the nominal specs and the nominal design (one seeded PD start).

    Returns ``(spacecraft, specs, controller)``: the loop of this benchmark and of
    ``bench_lower`` (computed once per process).
    """
    sc = benchmark_spacecraft()
    model = flexsat.angular_model(sc)
    specs = [AxisSpec(2 * math.pi * 0.1, 0.7, j) for j in axis_inertias(model)]
    prob = disturbance_rejection_problem(model, specs, Avionics())
    controller = flexsat.hinfstruct(prob.plant, initial_controller(specs, 2), nmeas=6,
                                    ncon=3, starts=1, seed=0).controller
    return sc, specs, controller


def run() -> dict:
    sc, specs, controller = nominal_design()
    speed_before = _machine_speed_ms()
    t0 = time.perf_counter()
    entry = analyse(sc, controller, specs, Avionics(), "nominal design",
                    npts=20, max_points=60)
    t = time.perf_counter() - t0
    out = {"delta_size": entry.delta_size, "time_s": round(t, 3),
           "margin_lower": entry.margin_lower, "margin_upper": entry.margin_upper,
           "certified": entry.certified, "message": entry.message,
           "critical_frequency": entry.critical_frequency,
           "target_s": 60.0, "meets_target": t < 60.0,
           # the machine's speed around the run (shared cores vary by 30 % or more):
           # best time of the kernel that dominates the analysis
           "eigh_152_top16_ms_before_after": [speed_before, _machine_speed_ms()]}
    out["lower_over_upper"] = lower_over_upper(_curves(entry.mu))
    out["at_critical_frequency"] = _bounds_at_critical(sc, controller, specs, entry)
    out["lower_over_cold_upper"] = lower_over_cold_upper(sc, controller, specs, entry)
    out["tight"] = tight(sc, controller, specs)
    out["tight_challenging"] = tight_challenging()
    return out


def tight_challenging() -> dict:
    """``margin_goal=None`` on the challenging loop (the demo's design, Delta 152 x 152).

    Issue 14 asks for both loops. Stop 29 (machine about twice as slow as that of stops
    26-27): before, the bracket's first worst case (1.6106 at 167.9 rad/s, from the
    rough bounds) was not the smallest; the bound at 256 rad/s could not reach its level,
    which rose to that bound: [1.54919, 1.61059], gap 3.96 %, in 487.5 s (certificate
    173 s, then ``tighten`` 240 s on 10 bounds, without closing the gap). Now a local
    search at such a frequency looks for a smaller verified worst case first
    (``robust._bracket._smaller_worst``) and the level follows it: [1.55086, 1.58033],
    gap 1.90 %, in 296.4 s (grid 39 s, certificate 221 s, lower curve 35 s; no
    ``tighten``). Tried, not kept: the bracket's points solved two at a time as tasks of
    2 Dask workers (572.7 s: the second point of a pair was solved against the level
    before the first one's rise, the level rose to 0.660, gap 2.01 %, and ``tighten`` ran
    240 s; a warm solve of 1.2 s beside a cold one of 9 s leaves a worker idle).
    """
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from _challenging import challenging_study
    from flexsat.aocs.worst_case import uncertain_closed_loop

    result, _ = challenging_study()
    design = result.designs["challenging"]
    cl, blocks = uncertain_closed_loop(result.spacecraft, design.controller,
                                       result.specs["challenging"],
                                       result.config.avionics.build())
    speed = _machine_speed_ms()
    t0 = time.perf_counter()
    res = flexsat.robstab((cl, blocks), npts=20, max_points=60, margin_goal=None,
                          refine_disproved=False)
    t = time.perf_counter() - t0
    lo, hi = (float(x) for x in res.margin)
    return {"time_s": round(t, 3), "margin_lower": lo, "margin_upper": hi,
            "gap": hi / lo - 1.0, "certified": bool(res.certified),
            "critical_frequency": res.critical_frequency, "target_gap": 0.02,
            "target_s": 60.0, "message": res.message,
            "counts": {k: v for k, v in res.info.items()
                       if k.startswith(("bracket", "tightened"))},
            "times_s": {k: round(v, 1) for k, v in res.info.items()
                        if k.startswith("time_")},
            "lower_over_upper": lower_over_upper(_curves(res.mu)),
            "eigh_152_top16_ms_before": speed}


def tight(sc, controller, specs) -> dict:
    """``margin_goal=None`` (tightest bounds) on the same loop: issue 14's targets.

    Margin bounds within 2 % of each other in under 60 s, and the fraction of
    `lower_over_upper` on the tight curves (with a goal the upper bounds stop at the
    goal's level, so that fraction mostly measures the level).

    Since the bracket mode (``robust._bracket``: the worst case first, then the level
    ``1.019 / u`` certified directly, each point solved only as far as that needs):
    [1.7335, 1.76644], gap 1.90 %, certified, in 114-126 s (four runs, the machine shared
    with one other process; 127 solves, 44 grid points skipped inside certified
    intervals; `lower_over_upper` fraction 1.6 %, median 0.193, against 2.4 % and 0.215:
    the upper curve is looser). Before, on the same machine and load: [1.54571, 1.76644],
    gap 14.3 %, in 490 s: the first certificate left gaps (refilled at 1.1 times the level) and the
    re-certification after the 4x re-solves (``tighten``) left gaps again, so it was not
    kept. Split of those 490 s: rough pass 21, refinement 86 (57 of 121 solves above
    their stop level, 75 s), peak search 69 (36 solves, all to ``maxiter``), spike
    re-solves 51, certificate 52, worst case 11, lower curve 15, tighten 183 (25 cold
    re-solves at 3200 iterations, 171 s). Now: rough pass 13-16, worst case from the
    rough bounds about 9, certificate solves 78-81, lower curve 10. The upper curve has
    fewer points (those solved, 125 instead of 168) and its bounds stop 10 % below the
    level, not at their tightest.
    """
    speed = _machine_speed_ms()
    t0 = time.perf_counter()
    entry = analyse(sc, controller, specs, Avionics(), "nominal design, tight",
                    npts=20, max_points=60, margin_goal=None)
    t = time.perf_counter() - t0
    return {"time_s": round(t, 3), "margin_lower": entry.margin_lower,
            "margin_upper": entry.margin_upper,
            "gap": entry.margin_upper / entry.margin_lower - 1.0,
            "certified": entry.certified, "target_gap": 0.02, "target_s": 60.0,
            "message": entry.message,
            "lower_over_upper": lower_over_upper(_curves(entry.mu)),
            "eigh_152_top16_ms_before": speed}


def _curves(mu) -> dict:
    """The curves of a robstab `MuCurve` or a study `MuCurves`, for `lower_over_upper`."""
    return {"omega": mu.omega, "lower": mu.lower, "upper": mu.upper,
            "upper_converged": mu.upper_converged}


def lower_over_upper(mu: dict) -> dict:
    """Issue-14 target: lower / upper >= 0.8 at >= 90 % of the points where upper > peak / 2.

    ``mu`` holds the curves ``omega``, ``lower``, ``upper`` of ``flexsat.robstab``. With a
    margin goal the upper bounds are refined only until they prove the goal (they are not
    tight), so the fraction measures the pair as the default analysis returns it. With
    ``upper_converged`` (`flexsat.robust.MuCurve`) the same is reported on the points whose
    upper bound converged. Session 32, nominal loop: default analysis 174 points selected,
    none converged (every bound stopped at the goal's level or below), fraction 2.3 %,
    median 0.112; ``margin_goal=None`` 133 selected, 3 of them converged, 2 of those 3 at
    >= 0.8 (median 0.993), all 133 at 1.5 %, median 0.193. At 6 points of 4e-7-20 rad/s a
    cold 3000-iteration bound gave 0.100-0.154 where the default curve had 0.65-0.89, the
    lower curve 0.100 and an 8-restart ``mussv`` lower bound 0.097-0.100: the gap is the
    upper curve (a certificate), not the lower one; tight bounds everywhere cost too much
    (40 points of this loop: more than 14 minutes).
    """
    import numpy as np

    up = np.asarray(mu["upper"], dtype=float)
    lo = np.asarray(mu["lower"], dtype=float)
    ok = np.isfinite(up)
    sel = ok & (up > 0.5 * np.max(up[ok]))
    ratio = lo[sel] / up[sel]
    out = {"points": int(sel.sum()), "fraction_ratio_ge_0.8": float(np.mean(ratio >= 0.8)),
           "median_ratio": float(np.median(ratio)), "max_lower": float(lo.max()),
           "fraction_lower_nonzero": float(np.mean(lo[ws_pos(mu)] > 0)),
           "target_fraction": 0.9}
    conv = mu.get("upper_converged")
    if conv is not None:
        # the same on the points whose upper bound is the converged D, G bound (elsewhere
        # the bound is a certificate stopped at the level the decision needed: on the
        # nominal loop at 11.6 rad/s 0.886, where a cold 3000-iteration solve gives 0.110
        # and the lower curve 0.100)
        c = np.asarray(conv, dtype=bool)[sel]
        out["points_converged"] = int(c.sum())
        if c.any():
            out["fraction_ratio_ge_0.8_converged"] = float(np.mean(ratio[c] >= 0.8))
            out["median_ratio_converged"] = float(np.median(ratio[c]))
    return out


def lower_over_cold_upper(sc, controller, specs, entry,
                          targets=(0.365, 13.5, 73.7, 266.4, 1256.9)) -> dict:
    """The lower curve against a cold 3000-iteration upper bound at a few grid points.

    The analysis refines its upper bounds only as far as its decision needs (the goal's
    level, or the peak's), so `lower_over_upper` mostly measures that level. Here the
    lower bound of the curve at the grid point nearest each target frequency is divided
    by a cold ``mussv`` upper bound with 3000 iterations at that point (untimed): how
    close the lower bound is to the value itself. Measured on the nominal loop (cold
    bounds 0.107, 0.170, 0.125, 0.224, 0.562): ratios 0.01, 0.58, 0.71, 0.40, 0.17; a
    multi-start local search at 1257 rad/s reaches 0.55 (0.98), so the lower curve is
    still weak where no chain of the continuation reaches the right perturbation.
    """
    import numpy as np

    from flexsat.aocs.worst_case import uncertain_closed_loop
    from flexsat.robust._loop import _Loop

    cl, blocks = uncertain_closed_loop(sc, controller, specs, Avionics())
    sizes = np.array([r for _, r in blocks])
    loop = _Loop(cl, sizes)
    w = np.asarray(entry.mu.omega, dtype=float)
    lo = np.asarray(entry.mu.lower, dtype=float)
    out = {}
    for target in targets:
        k = int(np.nanargmin(np.abs(np.where(np.isfinite(w), w, np.nan) - target)))
        up = flexsat.mussv(loop.freqresp(np.array([w[k]]))[0], [[-int(r), 0] for r in sizes],
                           lower=False, maxiter=3000).upper
        out[f"{w[k]:.6g}"] = {"lower": float(lo[k]), "cold_upper": float(up),
                              "ratio": float(lo[k] / up)}
    return out


def ws_pos(mu: dict):
    """Mask of the positive finite frequencies of the curves."""
    import numpy as np

    w = np.asarray(mu["omega"], dtype=float)
    return (w > 0) & np.isfinite(w)


def _machine_speed_ms() -> float:
    """Best time (ms) of a top-16 Hermitian eigensolve at 152 x 152 (the D,G kernel)."""
    import numpy as np
    import scipy.linalg as sla

    rng = np.random.default_rng(0)
    a = rng.standard_normal((152, 152)) + 1j * rng.standard_normal((152, 152))
    h = a.conj().T @ a
    best = np.inf
    for _ in range(30):
        t0 = time.perf_counter()
        sla.eigh(h, subset_by_index=[136, 151], driver="evr")
        best = min(best, time.perf_counter() - t0)
    return round(1e3 * best, 3)


def _bounds_at_critical(sc, controller, specs, entry) -> dict:
    """Upper bound (tight solve, untimed) over the verified lower bound at the crossing.

    The worst case destabilises with a closed-loop pole at ``j w_c``: ``I - M(j w_c)
    Delta`` is singular there, so ``mu(M(j w_c)) >= 1 / margin_upper``; the ratio of a
    tight upper bound at ``w_c`` to it is the issue's "upper / lower at the peak".
    """
    import numpy as np

    from flexsat.aocs.worst_case import uncertain_closed_loop
    from flexsat.robust._loop import _Loop

    if not np.isfinite(entry.margin_upper):
        return {"skipped": "no destabilising perturbation found"}
    cl, blocks = uncertain_closed_loop(sc, controller, specs, Avionics())
    sizes = np.array([r for _, r in blocks])
    loop = _Loop(cl, sizes)
    wc = float(entry.critical_frequency)
    mw = loop.freqresp(np.array([wc]))[0]
    t0 = time.perf_counter()
    up = flexsat.mussv(mw, [[-int(r), 0] for r in sizes], lower=False, tol=1e-5,
                       maxiter=3000)
    lower = 1.0 / entry.margin_upper
    return {"omega": wc, "upper": up.upper, "lower": lower,
            "upper_over_lower": up.upper / lower, "target": 1.05,
            "time_upper_s": round(time.perf_counter() - t0, 3)}
