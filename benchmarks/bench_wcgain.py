"""Worst-case gain (``flexsat.wcgain``) of spacecraft A's challenging loop (issue 16).

Target: bounds within 5 % (``upper / lower <= 1.05``) in under 60 s on the performance
channel of the challenging design's uncertain closed loop (Delta 152 x 152, the loop of
`flexsat.robstab`). The lower bound is a verified perturbation (the norm recomputed on
the closed LFR), the upper bound certified over frequency. The machine's speed around
the run is the best time of the D,G kernel (as in ``bench_robstab_spacecraft``).

With ``branch=16`` (branch and bound on the parameter box where the whole-box scalings
do not prove the level, ``robust._branch``); ``branched_frequencies`` gives the number of
sub-boxes at each frequency that needed them. Measured here: [2.317, 2.387] certified
(ratio 1.030) in 658 s, against [2.317, 154.8] in 559 s without branching.

Session 21 (design gamma 1.5263, 205-210 frequencies, same bounds): the D,G kernel takes
95 % of the time; by caller (instrumented run, 563 s): split-structure solves 285 s
(60k evaluations), full-structure 100 s, branch and bound 113 s. Split solves warm
started from the nearest frequency: 519 s (instrumented), the same bounds; this
benchmark side by side with the previous code on a loaded machine (probe 2.7-3.1 ms):
1219 s before, 1028 s after. The split
scalings' optimum sits at 0.94-0.96 of the level at most frequencies from 4 to 300 rad/s
(converged at 40 rad/s: 0.938), so each certificate needs a nearly converged solve;
a looser level (``gap=0.045``, ratio 1.045) gave 467 s.

Session 25 (same design, shared machine, one process, A/B): 178.9 s with every grid point
evaluated before any certificate (191 frequencies, 4 branched), 167.6 s with the grid
swept in increasing frequency and points inside an interval already certified skipped
(114 frequencies, 2 branched), the same bounds [2.31728, 2.38680]. Per frequency
(``info["points"]``): 90-105 points proven by the split scalings cost 22-27 s in all, the
13-23 that need the full structure (12-13 rad/s and 72-108 rad/s) 26-54 s, the 2-4
branched ones (78-85 rad/s) 43-61 s, 80.43 rad/s alone 37-41 s (4 sub-boxes, each
full solve of a sub-box ~4 s at 800 quasi-Newton iterations); the lower bound 17 s.
Tried and not kept (single runs; the per-point costs are chaotic, one warm start can
turn a 2 s point into 137 s): decision solves that stop 60 iterations after proving the
level and give up when the recent progress, continued linearly, cannot reach it (162 s;
with giving up allowed in the sub-box solves as well, the branch and bound failed at
80.43 rad/s and the level rose to 4.0); skipping the split solve next to a point that
needed the full structure (315 s: one point took 137 s); starting a point next to a
branched one from its partition (459 s: the branching spread over the whole band).
Then the cause: the full-structure solves were warm started from the previous full solve,
a chain that drifted into nearly singular scalings; a cold solve proves the level in 1-6 s
at every one of the branched frequencies, and a solve warm started from the previous
point's cold solve in 0.3-1.6 s. With full solves started from the nearest cold-started
one (cold where none is within a factor 1.35 or the warm one fails): 115.6 s (cold
only) -> 83.6 s, no branching; with split solves skipped next to a failed one, the DC
point's first solve stopping once proven, the lower bound without a second eigen-
decomposition per evaluation and 3 evaluations per local-search iteration: 73.3 s
(other jobs on the machine), the same bounds [2.31728, 2.38680].

Session 26, another machine (AMD EPYC, no AVX-512: OpenBLAS's Haswell kernels, the probe
3.0-4.3 ms; 168 x 168 ``mussv`` cold start 1.98 s against 0.94-0.97 s before, same 170
evaluations), where the challenging design itself differs (gamma 1.5334, the same code
and package versions: rounding): [2.28632, 2.35414] in 97-125 s serially. The sweep is
then split into bands (``bands=``, ``robust._wcsweep``) run as Dask tasks, each closing
the gaps of its own share of the axis: 6 bands on 2 workers 82.6 s (bands 0.9-43.6 s
each; the band holding the 72-116 rad/s points that need the full structure is the
longest), 10 bands 106.9 s, 16 bands 96.8 s (each band starts cold: more work, 123-151 s
of band time in all against about 100 s in one sweep). With the bands nearest the worst
case's peak submitted first, 8 bands on 2 workers: 78.6 s (bands 62.4 s, 106.5 s of band
time, the longest 38.3 s), in ``make bench`` 87.3 s against 101.7 s for the same 8
bands serially (128.7 s of band time: every band starts cold); 2 bands 70.1-70.4 s
(55.7-56.2 s for 97-99 s of band time, 53 s / 44-46 s: balanced) on the cached loop, but
90.6 s in ``make bench`` (bands 59.4 / 71.4 s; one sweep 91.4 s, the 2 bands serially
114.9 s), 3 bands 74.3 s. The
interval certificates try the shifted scalings only where the unshifted ones prove a
tiny interval (they never won on this loop: 113 of 113 certificates): certificates
17.4 -> 12.0 s in one sweep, the same 114 frequencies and bounds. The machine's speed
varies by 25 % between runs.

Session 31, a slower machine (probe 4.6-9 ms; 168 x 168 ``mussv`` cold start 2.33 s):
[2.28632, 2.35414] serially in 161.6 s: 114 frequencies, 49 of the grid and 65 added in
the gaps (51 s); 106 split solves, 13781 evaluations at 6.4 ms, 88 s; 15 full-structure
solves 27 s; certificates 20.6 s; lower bound 17 s. On 2 workers with 2 bands 107 s
(bands 61.7 / 82.5 s). The split solves' cost is a tail: median 58 evaluations, while
12 of the 106 take 350-950 (half of all), warm started 1.05-1.2 above the level and
crawling to the 0.95 they stop at (their optimum sits at 0.93-0.95). Tried and not kept
(single A/B runs side by side; the per-point costs are chaotic): the neighbour's final
BFGS inverse Hessian carried into the warm start (247.7 s against 186.4 s, and the
bound not certified); points placed just beyond each certified interval instead of at
the grid's (361 frequencies, 331 s); only the grid's two ends, then the gaps (105-109
frequencies, 149 s and 306 s in two runs); split solves warm started from the nearest
cold-started one, as the full ones (223.6 s against 155.4 s); ``gap=0.045`` (ratio 1.045,
128 frequencies, 112.3 s on 2 workers); a cold split solve wherever the warm one is slow
(replayed per solve: as often worse as better); the split solves' stopping level 0.965
or 0.94 instead of 0.95 (158.9 s against 147.3 s with 122 frequencies instead of 110;
154.0 s against 143.5 s with 103). Kept: the lower bound's local searches
on the uncertified norm (local maxima from the poles and the peaks met, no Hamiltonian
test; the ends of each search certified): its 9 searches 21.4 -> 12.3 s serially, best
2.285570 -> 2.285759; 10.8 s on 2 workers (a spawned worker imports python-control
first); the whole run 91.9-98.8 s on 2 workers (bands 63.7 / 70.6 s), bounds
[2.28624, 2.35433]. This benchmark then (probe 5.4 -> 7.5 ms): serially 170.6 s,
2 workers and 2 bands 115.5 s (bands 70.5 / 92.8 s), those bands serially 161.6 s.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))


# frequency bands of the parallel run (results depend on the bands, not on the workers)
BANDS = 2


def run() -> dict:
    import flexsat
    from _challenging import challenging_study
    from bench_robstab_spacecraft import _machine_speed_ms
    from flexsat.aocs.problems import disturbance_rejection_problem
    from flexsat.aocs.worst_case import uncertain_closed_loop

    result, t_study = challenging_study()
    design = result.designs["challenging"]
    specs = result.specs["challenging"]
    avionics = result.config.avionics.build()
    cl, blocks = uncertain_closed_loop(result.spacecraft, design.controller, specs, avionics)
    prob = disturbance_rejection_problem(result.model, specs, avionics)
    ins, outs = prob.channels[0]
    speed_before = _machine_speed_ms()
    kw = {"inputs": list(ins), "outputs": list(outs), "npts": 20, "max_points": 120,
          "branch": 16}
    t0 = time.perf_counter()
    res = flexsat.wcgain((cl, blocks), **kw)
    t = time.perf_counter() - t0
    ratio = res.upper / res.lower if res.lower > 0 else float("inf")
    # the initial grid in BANDS contiguous bands swept independently, and the lower
    # bound's local searches, on 2 workers of an embedded Dask cluster: the result of
    # the same bands swept serially (the gap filling after the merge stays in this
    # process)
    par = {}
    try:
        import distributed  # noqa: F401
    except ImportError:
        par = {"skipped": "dask.distributed not installed"}
    else:
        t0 = time.perf_counter()
        res2 = flexsat.wcgain((cl, blocks), workers=2, bands=BANDS, **kw)
        t2 = time.perf_counter() - t0
        t0 = time.perf_counter()
        res1 = flexsat.wcgain((cl, blocks), bands=BANDS, **kw)
        t1 = time.perf_counter() - t0
        ratio2 = res2.upper / res2.lower if res2.lower > 0 else float("inf")
        par = {"bands": BANDS, "time_s": round(t2, 3), "serial_time_s": round(t1, 3),
               "speedup": round(t1 / t2, 3), "lower": res2.lower, "upper": res2.upper,
               "time_lower_s": round(res2.info["time_lower_s"], 3),
               "time_bands_s": round(res2.info["time_bands_s"], 3),
               "band_times_s": [round(b[2], 2) for b in res2.info["bands"]],
               "gap_points": len(res2.info["gap_points"]),
               "identical": bool(res2.lower == res1.lower and res2.upper == res1.upper and
                                 res2.info["intervals"] == res1.info["intervals"]),
               "meets_target": bool(t2 < 60.0 and ratio2 <= 1.05)}
    return {"delta_size": sum(r for _, r in blocks), "parameters": len(blocks),
            "nominal": res.nominal, "design_gamma_check": design.gamma_check,
            "lower": res.lower, "upper": res.upper, "upper_over_lower": ratio,
            "certified": res.certified, "critical_frequency": res.critical_frequency,
            "verified_gain": res.info["verified_gain"], "n_frequencies":
            res.info["n_frequencies"], "time_s": round(t, 3),
            "time_lower_s": round(res.info["time_lower_s"], 3),
            "time_upper_s": round(res.info["time_upper_s"], 3),
            "message": res.message, "target_s": 60.0, "target_ratio": 1.05,
            "meets_target": bool(t < 60.0 and ratio <= 1.05), "workers_2": par,
            "split_solves": res.info["split_solves"],
            "cold_full_solves": res.info["cold_full_solves"],
            "study_time_s": round(t_study, 1),
            "branched_frequencies": {f"{w:.6g}": k for w, k in res.info["branched"].items()},
            "eigh_152_top16_ms_before_after": [speed_before, _machine_speed_ms()]}

