"""Benchmark: H-infinity norm vs SLICOT AB13DD, and a COMPleib static-output-feedback sweep.

* ``norm``: :func:`flexsat.hinfnorm` and AB13DD (``control.linfnorm``) on seeded, lightly
  damped random flexible systems (damping 0.001-0.005, modes up to 800 rad/s, 3 inputs
  and 3 outputs) at 30, 88 and 200 states, BLAS at its default thread count (a plain
  session), timed side by side in this process (best of
  ``REPEATS``); reported as the time ratio ours / AB13DD and the max relative difference,
  and the share of AB13DD's time that our two dense kernels alone take (the
  eigen-decomposition of ``A`` and MB03XD per Hamiltonian, ``kernel_floor_ratio``):
  measured 0.72-0.76 at 30 states, 0.66-0.69 at 88, 0.31-0.34 at 200 (issue 13 session
  s24b), so at 30 states ``<= 1.0x`` leaves the ~190 sampled frequencies, the peak data
  and Python ~0.25x of AB13DD's 0.85 ms.
* (the COMPleib static-output-feedback sweep is ``bench_compleib.py``)
* ``starts_88``: the study's nominal problem with 10 starts (the PD initial value and 9
  random ones): the cost of each random start relative to the given one (time and
  iterations; issue 13 target <= 2x) and where the iterations go (stabilisation, descent
  to within 1 % / 0.1 % of the start's final value, the tail), then the same 10 starts on
  2 Dask workers (speed-up over serial, target >= 1.7x, identical results; the per-start
  slow-down on the workers and the time an ideal split of the work would take).
  Measured here (issue 13 session s16b, counts of objective evaluations, which do not
  depend on the machine's load): a random start needs a median ~20 iterations to come
  within 1 % of its final value and ~50 to within 0.1 % (the given PD start: 1 and 3 of
  its 13), and 0-6 stabilisation iterations, so the cost is the descent and the
  nonsmooth tail, not stabilisation. Tried and not kept (each changes every trajectory;
  the 10 runs are chaotic, so only large effects count): random starts at the scale of
  each block matrix (no fewer iterations, best 1.00799); a BFGS update on the Lagrangian
  of the active peaks, tracked by frequency (8 of 10 starts certified stationary instead
  of 3, best 1.00593, but 47 % more evaluations and the PD start 13 -> 23 iterations; in
  the final phase only, the PD start unchanged: 6 of 10 certified, best 1.00615, 65 %
  more evaluations); a larger active set (1e-2) or a cap on the step length (as many
  iterations as today); the metric's scale carried across the final phase's rounds,
  fewer line-search doublings (total evaluations -4 % to +15 % of today's); the
  non-redundant observable companion form of each axis block (24 instead of 36
  parameters: random starts median 58 iterations instead of 93, but no random start
  below the PD start's 1.00867, and the PD start itself 23 iterations).
* ``study_nominal_design``: the design study's nominal problem (spacecraft A's angular
  model, disturbance rejection at 0.1 Hz and damping 0.7 per axis, one 2nd-order
  controller per axis from ``flexsat.aocs.design.initial_controller``), timed; the paper's
  MATLAB hinfstruct run took 28.3 s for gamma 1.01 (target here < 10 s).
* ``synthetic_3axis_88``: a seeded 88-state stand-in (3-axis rigid body plus 41 lightly
  damped modes coupled through random participation factors; ``Diagonal`` of
  ``StateSpace(2)``, three channels) exercising the large-plant path.
"""

from __future__ import annotations

import json
import time

import control
import numpy as np

import flexsat
from flexsat.examples import flexible_system

REPEATS = 5


def _best_pair(fun_a, fun_b, repeats=REPEATS):
    """Best-of-``repeats`` times of two functions called alternately (fair under load)."""
    ta, tb = [], []
    out_a = out_b = None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out_a = fun_a()
        ta.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        out_b = fun_b()
        tb.append(time.perf_counter() - t0)
    return min(ta), out_a, min(tb), out_b


def bench_norm(sizes=(30, 88, 200), systems=3) -> dict:
    """Ours vs AB13DD as in a plain session: the BLAS at its default thread count.

    ``make bench`` exports ``OPENBLAS_NUM_THREADS=1``; the count is raised back to the
    machine's default (``os.cpu_count()``) around both calls here, so the ratio is the one
    a notebook user sees (flexsat sets one thread inside its kernels, AB13DD keeps the
    default).
    """
    import os

    from threadpoolctl import threadpool_limits

    with threadpool_limits(os.cpu_count() or 1, user_api="blas"):
        return _bench_norm(sizes, systems)


def _kernel_floor(sys, ours, repeats=REPEATS) -> float:
    """Best time of the two dense kernels every certified norm here needs, in seconds.

    The eigen-decomposition of ``A`` (`flexsat.lti.freqresp.ModalForm`: poles for the
    candidate frequencies, eigenvectors for the batched responses) plus the structured
    eigenvalue solve (SLICOT MB03XD) of each Hamiltonian formed, at the final level,
    both with one BLAS thread as inside `flexsat.hinfnorm`: what is left of our time
    beyond this is the frequency sampling, the peak data and Python.
    """
    from flexsat.lti._hamiltonian import hamiltonian_eigvals
    from flexsat.lti._threads import blas_threads
    from flexsat.lti.freqresp import ModalForm
    from flexsat.lti.norms import _hamiltonian_blocks

    A, B, C, D = (np.asarray(M, dtype=float) for M in (sys.A, sys.B, sys.C, sys.D))
    blocks = _hamiltonian_blocks(A, B, C, D, ours.gamma * (1 + 2e-10))
    with blas_threads():
        t_modal, _, t_ham, _ = _best_pair(lambda: ModalForm(A),
                                          lambda: hamiltonian_eigvals(*blocks), repeats)
    return t_modal + max(ours.hamiltonians, 1) * t_ham


def _bench_norm(sizes, systems) -> dict:
    res = {}
    for n in sizes:
        ratios, diffs, t_ours, t_ref, nham, floors = [], [], [], [], [], []
        for k in range(systems):
            sys = flexible_system(n, 3, 3, np.random.default_rng(1000 * n + k))
            ta, ref, tb, ours = _best_pair(lambda s=sys: control.linfnorm(s, tol=1e-10),
                                           lambda s=sys: flexsat.hinfnorm(s))
            t_ref.append(ta)
            t_ours.append(tb)
            ratios.append(tb / ta)
            diffs.append((ours.gamma - float(ref[0])) / float(ref[0]))
            nham.append(ours.hamiltonians)
            floors.append(_kernel_floor(sys, ours) / ta)
        res[f"n{n}"] = {
            "time_ratio_vs_ab13dd_median": float(np.median(ratios)),
            "time_ratio_vs_ab13dd": [round(r, 3) for r in ratios],
            "time_ms_ours": [round(1e3 * t, 2) for t in t_ours],
            "time_ms_ab13dd": [round(1e3 * t, 2) for t in t_ref],
            "max_rel_diff": float(max(abs(d) for d in diffs)),
            # signed (ours - AB13DD) / AB13DD: ours is an attained sigma_max, so a
            # positive value means AB13DD's peak is slightly off, not ours
            "signed_rel_diff": [float(d) for d in diffs],
            "hamiltonians": nham,
            # (eig of A with eigenvectors + MB03XD per Hamiltonian) / AB13DD's whole time:
            # the part of our ratio the two dense kernels alone take (30 states: ~0.6-0.8,
            # so the frequency sampling and Python must fit in the rest for <= 1.0x)
            "kernel_floor_ratio_vs_ab13dd": [round(f, 3) for f in floors],
        }
    return res


def synthetic_three_axis_plant(seed: int = 0):
    """88-state stand-in: rigid body (J theta'' = u + w) with 41 flexible modes.

    Returns the plant (performance outputs ``[wb^2 theta_i; rho u_i]``, measurement
    ``theta`` with a small modal contribution), its channels and a stabilising PD-lead
    initial controller per axis.
    """
    from flexsat.tunable import Diagonal, StateSpace

    rng = np.random.default_rng(seed)
    J = np.diag([3000.0, 2500.0, 2000.0])
    nm = 41
    w = np.sort(rng.uniform(2.0, 300.0, nm))
    xi = rng.uniform(0.001, 0.005, nm)
    L = 3.0 * rng.standard_normal((nm, 3))
    n = 6 + 2 * nm
    A = np.zeros((n, n))
    A[0:3, 3:6] = np.eye(3)
    A[6:6 + nm, 6 + nm:] = np.eye(nm)
    A[6 + nm:, 6:6 + nm] = -np.diag(w**2)
    A[6 + nm:, 6 + nm:] = -np.diag(2 * xi * w)
    Bt = np.zeros((n, 3))
    Bt[3:6] = np.linalg.inv(J)
    Bt[6 + nm:] = -L @ np.linalg.inv(J)
    Cth = np.zeros((3, n))
    Cth[:, 0:3] = np.eye(3)
    Cth[:, 6:6 + nm] = 0.01 * L.T
    wb, rho = 0.6, 1e-4
    C = np.vstack([wb**2 * Cth, np.zeros((3, n)), Cth])
    D = np.zeros((9, 6))
    D[3:6, 3:6] = rho * np.eye(3)
    P = control.ss(A, np.hstack([Bt, Bt]), C, D)
    blocks = []
    for i in range(3):
        kp, kd, N = J[i, i] * wb**2, 2 * 0.7 * J[i, i] * wb, 10 * wb
        lead = control.tf([-(kd + kp / N), -kp], [1 / N, 1]) * control.tf([1], [1 / (20 * wb), 1])
        blocks.append(StateSpace(f"K{'xyz'[i]}", 2, 1, 1, value=control.ss(lead)))
    chans = [([i], [i, 3 + i]) for i in range(3)]
    return P, Diagonal(blocks), chans


def bench_three_axis() -> dict:
    P, K, chans = synthetic_three_axis_plant()
    t0 = time.perf_counter()
    res = flexsat.hinfstruct(P, K, nmeas=3, ncon=3, channels=chans, starts=1, seed=0)
    return {"nstates": P.nstates, "controller_states": K.order, "gamma": res.gamma,
            "iterations": res.iterations, "stop_reason": res.stop_reason,
            "time_s": round(time.perf_counter() - t0, 2), "target_s": 10.0,
            "note": "seeded synthetic 88-state plant (large-plant path of hinfstruct)"}


def bench_study_design(maxit: int = 300) -> dict:
    try:
        from flexsat.aocs.design import initial_controller
        from flexsat.aocs.problems import axis_inertias, disturbance_rejection_problem
        from flexsat.aocs.weights import AxisSpec
        from flexsat.examples import benchmark_spacecraft
    except ImportError as exc:  # the design study is another module of the project
        return {"skipped": f"design study not available: {exc}"}
    G = flexsat.angular_model(benchmark_spacecraft())
    specs = [AxisSpec(2 * np.pi * 0.1, 0.7, j) for j in axis_inertias(G)]
    prob = disturbance_rejection_problem(G, specs)
    K = initial_controller(specs, 2)
    t0 = time.perf_counter()
    res = flexsat.hinfstruct(prob.plant, K, nmeas=prob.nmeas, ncon=prob.ncon,
                             channels=prob.channels, starts=1, seed=0, maxit=maxit)
    return {"plant_states": prob.plant.nstates, "controller_states": K.order,
            "gamma": res.gamma, "iterations": res.iterations, "stop_reason": res.stop_reason,
            "time_s": round(time.perf_counter() - t0, 2), "target_s": 10.0,
            "paper_matlab": {"gamma": 1.01, "time_s": 28.3}}


def _nominal_problem():
    from flexsat.aocs.avionics import Avionics
    from flexsat.aocs.problems import axis_inertias, disturbance_rejection_problem
    from flexsat.aocs.study import initial_controller
    from flexsat.aocs.weights import AxisSpec
    from flexsat.examples import benchmark_spacecraft

    G = flexsat.angular_model(benchmark_spacecraft())
    specs = [AxisSpec(2 * np.pi * 0.1, 0.7, j) for j in axis_inertias(G)]
    prob = disturbance_rejection_problem(G, specs, Avionics())
    return prob, lambda: initial_controller(specs, 2)


def _start_profile(res) -> dict:
    """Where each start spends its iterations (from ``res.history``).

    Per start: stabilisation iterations, H-infinity iterations, and the H-infinity
    iterations after which the objective is within 1 % and 0.1 % of the start's final
    value (the descent from far away versus the slow nonsmooth tail).
    """
    stab, hinf, to1, to01, stab_t = [], [], [], [], []
    for s in res.starts:
        hs = [h for h in res.history if h["start"] == s["start"]]
        fs = [h["f"] for h in hs if h["phase"] == "hinf"]
        stab.append(sum(h["phase"] == "stabilize" for h in hs))
        # wall time of the stabilisation phase: from the start's beginning (its end time
        # minus its duration) to its last stabilisation iteration (0 if it had none)
        t_end = max((h["time"] for h in hs), default=np.nan)
        t_begin = t_end - s["time"]
        ts = [h["time"] for h in hs if h["phase"] == "stabilize"]
        stab_t.append(round(max(ts) - t_begin, 3) if ts else 0.0)
        hinf.append(len(fs))
        fin = fs[-1] if fs else np.nan
        to1.append(next((k + 1 for k, f in enumerate(fs) if f <= fin * 1.01), 0))
        to01.append(next((k + 1 for k, f in enumerate(fs) if f <= fin * 1.001), 0))
    return {"per_start_stabilize_iterations": stab, "per_start_stabilize_time_s": stab_t,
            "per_start_hinf_iterations": hinf,
            "per_start_iterations_to_1pct": to1, "per_start_iterations_to_0.1pct": to01,
            "per_start_stationarity": [round(s["stationarity"], 5) for s in res.starts]}


def bench_starts(starts: int = 10, workers: int = 2) -> dict:
    import os

    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    prob, K = _nominal_problem()
    kw = {"nmeas": prob.nmeas, "ncon": prob.ncon, "starts": starts, "seed": 0,
          "maxit": 200}
    t0 = time.perf_counter()
    ser = flexsat.hinfstruct(prob.plant, K(), **kw)
    t_ser = time.perf_counter() - t0
    st = ser.starts
    ratios_t = [s["time"] / st[0]["time"] for s in st[1:]]
    ratios_it = [s["iterations"] / max(st[0]["iterations"], 1) for s in st[1:]]
    profile = _start_profile(ser)
    out = {"plant_states": prob.plant.nstates, "gamma": ser.gamma,
           "best_start": ser.best_start, "success": ser.success,
           "per_start_gamma": [round(s["gamma"], 6) for s in st],
           "per_start_time_s": [round(s["time"], 2) for s in st],
           "per_start_iterations": [s["iterations"] for s in st],
           "random_start_cost_ratio_median": round(float(np.median(ratios_t)), 2),
           "random_start_cost_ratio_max": round(float(np.max(ratios_t)), 2),
           "random_start_iteration_ratio_median": round(float(np.median(ratios_it)), 2),
           "serial_time_s": round(t_ser, 2), **profile,
           # the stabilisation phase alone (spectral-abscissa descent) of each random
           # start over the given start's whole cost: the mechanism for the 2x
           # target; the rest of a random start is its longer H-infinity descent
           "random_start_stabilize_cost_ratio_max": round(max(
               profile["per_start_stabilize_time_s"][1:], default=0.0) / st[0]["time"], 3),
           "serial_wall_over_cpu_median": round(float(np.median(
               [s["time"] / s["cpu_time"] for s in st])), 2),
           # other jobs on the machine make every timing slower (and the 2-worker run
           # more so): the 1-minute load average before the run
           "load_average_before": round(load, 2)}
    try:
        import distributed  # noqa: F401
    except ImportError:
        out["parallel"] = "skipped: dask.distributed not installed"
        return out
    t0 = time.perf_counter()
    par = flexsat.hinfstruct(prob.plant, K(), workers=workers, **kw)
    t_par = time.perf_counter() - t0
    # per-start wall time on the workers relative to the same start run serially (CPU
    # sharing), and the rest of the parallel time (cluster start, transfers, imbalance)
    per = [p["time"] / s["time"] for p, s in zip(par.starts, st, strict=True)]
    per_cpu = [p["cpu_time"] / s["cpu_time"] for p, s in zip(par.starts, st, strict=True)]
    out.update(parallel_workers=workers, parallel_time_s=round(t_par, 2),
               speedup=round(t_ser / t_par, 2),
               parallel_per_start_time_ratio_median=round(float(np.median(per)), 2),
               # the same for CPU time: ~1 when the slow-down is CPU sharing (other jobs,
               # two workers on two cores) rather than more work
               parallel_per_start_cpu_ratio_median=round(float(np.median(per_cpu)), 2),
               parallel_wall_over_cpu_median=round(float(np.median(
                   [p["time"] / p["cpu_time"] for p in par.starts])), 2),
               parallel_ideal_time_s=round(sum(p["time"] for p in par.starts) / workers, 2),
               # the speed-up the CPU alone allows: the starts' CPU time grows when two
               # run at once (measured 1.09-1.18x here), so even a perfect split is
               # bounded by serial / (parallel CPU / workers)
               speedup_bound_from_cpu=round(t_ser / (sum(p["cpu_time"] for p in par.starts)
                                                     / workers), 2),
               identical=bool(par.gamma == ser.gamma
                              and np.array_equal(par.params, ser.params)
                              and [s["gamma"] for s in par.starts]
                              == [s["gamma"] for s in st]))
    return out


def _sleep_task(k: int, seconds: float) -> int:
    import flexsat.tuning.hinfstruct  # noqa: F401  (the imports of a real start)

    time.sleep(seconds)
    return k


def bench_cluster_overhead(workers: int = 2, repeats: int = 2) -> dict:
    """Orchestration cost of the parallel starts, without the CPU sharing of real ones.

    Ten tasks that import hinfstruct and sleep for the serial times of the 10-start run
    (so the machine's load barely changes the work itself) run through
    ``map_ordered(workers=2)`` (the embedded cluster: one worker in this process, one
    spawned) and through a ``LocalCluster`` of two processes made for the call (the
    previous embedded route); the wall time beyond ``sum(times) / workers`` is the
    overhead (cluster start, spawn and imports, scheduling, imbalance, close).
    """
    import sys

    try:
        import cloudpickle
        from distributed import Client, LocalCluster
    except ImportError:
        return {"skipped": "dask.distributed not installed"}
    from flexsat.tuning._parallel import map_ordered

    if __name__ in sys.modules:  # imported by name: ship the task function by value
        cloudpickle.register_pickle_by_value(sys.modules[__name__])
    durations = [0.45, 3.0, 2.5, 4.0, 3.5, 5.0, 4.5, 3.0, 6.0, 5.5]
    tasks = [(k, d) for k, d in enumerate(durations)]
    ideal = sum(durations) / workers
    res = {"work_per_worker_s": ideal, "embedded_overhead_s": [],
           "localcluster_overhead_s": []}
    for _ in range(repeats):
        t0 = time.perf_counter()
        assert map_ordered(_sleep_task, tasks, workers=workers) == list(range(10))
        res["embedded_overhead_s"].append(round(time.perf_counter() - t0 - ideal, 2))
        t0 = time.perf_counter()
        with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                          dashboard_address=None, silence_logs=40) as cluster, \
                Client(cluster, set_as_default=False) as client:
            assert map_ordered(_sleep_task, tasks, client=client) == list(range(10))
        res["localcluster_overhead_s"].append(round(time.perf_counter() - t0 - ideal, 2))
    return res


def run() -> dict:
    return {
        "hinfnorm_vs_ab13dd": bench_norm(),
        "study_nominal_design": bench_study_design(),
        "synthetic_3axis_88": bench_three_axis(),
        "starts_88": bench_starts(),
        "cluster_overhead": bench_cluster_overhead(),
    }


if __name__ == "__main__":
    print(json.dumps(run(), indent=2, default=str))
