"""D,G mu upper-bound solver: bound against function evaluations (load independent).

Cases (issue 14/16 bottleneck):
* spacecraft A's 152-channel loop matrices ``M(jw)`` (67 repeated real blocks of sizes 1-4)
  at five frequencies, saved in ``benchmarks/data/dg_spacecraft_a.npz`` (keys ``m<w>``,
  ``sizes``): the bound reached after N evaluations of the D,G function (``nfev``, counted
  over the complex relaxation start and the real problem; N = 200, 500, 1000, 3000), the
  evaluations needed to come within 1 % of the reference, the final bound and wall time;
* the 168 x 168 repeated-real case of ``bench_mu.spacecraft_like`` (cold start, tol 1e-3,
  as ``bench_mu.cold_start_168``) against its tight reference (within 0.1 %);
* two small no-regression cases: random 20 x 20 and 60 x 60 mixed 1x1 real/complex blocks
  against SLICOT AB13MD (as ``bench_mu``).

* ``eval_cost``: ms per D,G function-and-gradient evaluation at a fixed point of each
  152-channel matrix (double and single precision), a cost independent of the trajectory.

The long 152-channel runs are chaotic: rounding alone changes their trajectories. Main's
solver on the same matrices times 1 + 1e-14 (the solver normalises M, so only rounding
differs): 13.52 rad/s at 500 evaluations 0.336 -> 0.257, 266.37 rad/s at 3000
evaluations 0.129 -> 0.228. Compare versions over a few such perturbations, not one run.

The bound "after N evaluations" is the best exact ``lambda_max`` of (1) at any scalings
the solver evaluated within its first N evaluations (each a valid certificate, so the
solver could return it). The references are the best bounds any method reached
(``REFERENCE``: first a cold run of the solver of main with 8000 iterations). Usage:
``python benchmarks/bench_dg.py [--quick]`` (``--quick``: 152-channel cases only, 1000
evaluations).
"""

from __future__ import annotations

import sys
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
DATA = HERE / "data" / "dg_spacecraft_a.npz"
# frequency (rad/s) of each saved matrix
CASES = {"m13_52": 13.52, "m73_71": 73.71, "m266_37": 266.37, "m1256_9": 1256.9,
         "m0365": 0.365}
BUDGETS = (200, 500, 1000, 3000)
# best bound any method reached on each saved matrix (see the module docstring; the method
# that reached it in the comment)
REFERENCE = {
    "m13_52": 0.11444,  # sinh G + retempering, maxiter 10000 (5367 evaluations)
    "m73_71": 0.11038,  # the same (4701 evaluations)
    "m266_37": 0.11562,  # the same (5543 evaluations)
    "m1256_9": 0.56073,  # the same (760 evaluations)
    # stages continued with the scaled inverse Hessian, maxiter 3000 (3727 evaluations;
    # was 0.10296 by sinh G + retempering + re-measured ratio, 2455)
    "m0365": 0.10180,
}


def load_cases():
    """The saved 152-channel matrices and their block structure, or None if absent."""
    if not DATA.exists():
        return None
    data = np.load(DATA)
    blocks = [[-int(k), 0] for k in data["sizes"]]
    return {name: data[name] for name in CASES}, blocks


@contextmanager
def traced():
    """Record ``(evaluation count, exact bound)`` of every D,G evaluation made inside.

    The count runs over all ``_Problem`` instances (the complex relaxation's too: its
    scalings give valid bounds of the real problem as well, G = 0).
    """
    from flexsat.robust import _upper

    trace: list[float] = []
    orig = _upper._Problem.fun

    def fun(self, x, t):
        n0 = self.nfev
        f, g = orig(self, x, t)
        if self.nfev > n0:  # not a repeat of the curvature probe's evaluation (memo)
            # last_lmax is set by this call only when it returned a finite value
            trace.append(float(np.sqrt(max(self.last_lmax, 0.0))) if np.isfinite(f)
                         else np.inf)
        return f, g

    _upper._Problem.fun = fun
    try:
        yield trace
    finally:
        _upper._Problem.fun = orig


def solve_traced(m, blocks, **kw):
    """One ``mussv`` upper-bound solve with its evaluation trace (bounds of M itself)."""
    import flexsat

    scale = float(np.max(np.abs(m)))
    with traced() as trace:
        t0 = time.perf_counter()
        res = flexsat.mussv(m, blocks, lower=False, **kw)
        wall = time.perf_counter() - t0
    # the solver normalises M by its largest entry: bounds scale back by it
    best = np.minimum.accumulate(np.asarray(trace) * scale) if trace else np.array([np.inf])
    return res, best, wall


def summarise(best, final, ref, budgets=BUDGETS):
    """Bound at each evaluation budget and evaluations to 1 % / 0.1 % of ``ref``."""
    out = {"final": final, "nfev": int(len(best))}
    for n in budgets:
        out[f"at_{n}"] = float(best[min(n, len(best)) - 1])
    if ref is not None:
        for lab, rel in (("1pc", 1e-2), ("01pc", 1e-3)):
            hit = np.nonzero(best <= ref * (1 + rel))[0]
            out[f"nfev_to_{lab}"] = int(hit[0] + 1) if hit.size else None
        out["final_over_reference"] = final / ref
    return out


def _per_case(fun, names=None) -> dict:
    """``{name: fun(name, matrix, blocks)}`` over the saved 152-channel cases, one BLAS
    thread (``{"skipped": ...}`` when the data file is absent)."""
    from flexsat.robust._blas import blas_threads

    loaded = load_cases()
    if loaded is None:
        return {"skipped": f"{DATA} absent"}
    mats, blocks = loaded
    with blas_threads(1):
        return {name: fun(name, mats[name], blocks) for name in names or CASES}


def spacecraft_cases(maxiter: int = 3000, tol: float = 1e-3, names=None) -> dict:
    """The 152-channel cases: trace of one cold solve each."""

    def trace(name, m, blocks) -> dict:
        res, best, wall = solve_traced(m, blocks, tol=tol, maxiter=maxiter)
        row = summarise(best, res.upper, REFERENCE.get(name))
        row.update(omega=CASES[name], time_s=round(wall, 2),
                   ms_per_evaluation=round(1e3 * wall / max(1, row["nfev"]), 2),
                   exhausted=bool(res.info["budget_exhausted"]),
                   stages=int(res.info["stages"]))
        return row

    return _per_case(trace, names)


def eval_cost(reps: int = 40, rounds: int = 3) -> dict:
    """Cost of one D,G function-and-gradient evaluation (ms) on the 152-channel matrices.

    At the Osborne start with G = 0 scaled like the solver's start (``gscale`` the starting
    bound) and a temperature ``1e-3 lambda_max``, in double and in single precision: the
    same point and work for any version of the solver (no dependence on the trajectory,
    which rounding alone changes: see the module docstring), best of ``rounds``.
    """
    from flexsat.robust import _upper
    from flexsat.robust._structure import parse_blocks

    def cost(name, m, blocks) -> dict:
        st = parse_blocks(blocks, m.shape)
        lay = _upper._layout(st)
        prob = _upper._Problem(m / np.max(np.abs(m)), st, lay)
        x = prob.osborne()
        lam = prob.lam_max(x)
        prob.gscale = float(np.sqrt(lam))
        t = 1e-3 * lam
        row = {"nparam": int(lay.nparam)}
        for label, single in (("double", False), ("single", True)):
            prob.single = single
            best = np.inf
            for _ in range(rounds):
                t0 = time.perf_counter()
                for _ in range(reps):
                    prob.fun(x, t)
                best = min(best, (time.perf_counter() - t0) / reps)
            row[f"ms_{label}"] = round(1e3 * best, 3)
        return row

    return _per_case(cost)


def case_168() -> dict:
    """bench_mu's 168 x 168 cold start (tol 1e-3) against its tight reference."""
    sys.path.insert(0, str(HERE))
    import flexsat
    from bench_mu import spacecraft_like
    from flexsat.robust._blas import blas_threads

    a, b, c, sizes = spacecraft_like()
    blocks = [[-k, 0] for k in sizes]
    m = c @ np.linalg.solve(1j * np.eye(a.shape[0]) - a, b)
    with blas_threads(1):
        t0 = time.perf_counter()
        cold = flexsat.mussv(m, blocks, lower=False, tol=1e-3)
        t_cold = time.perf_counter() - t0
        t0 = time.perf_counter()
        ref = flexsat.mussv(m, blocks, lower=False, tol=1e-5, maxiter=3000)
        t_ref = time.perf_counter() - t0
    return {"cold_upper": cold.upper, "cold_nfev": cold.info["nfev_upper"],
            "cold_nfev_relaxation": cold.info["nfev_upper_start"],
            "cold_time_s": round(t_cold, 3), "reference_upper": ref.upper,
            "reference_time_s": round(t_ref, 3),
            "time_ratio_cold_over_reference": round(t_cold / t_ref, 3),
            "gap_cold_over_reference": cold.upper / ref.upper - 1.0, "target_gap": 1e-3}


def small_cases() -> dict:
    """Random mixed 1x1 real/complex cases against AB13MD (no regression)."""
    import slycot

    import flexsat

    out = {}
    rng = np.random.default_rng(0)
    for n in (20, 60):
        kinds = rng.integers(0, 2, n)
        blocks = [[-1, 0] if k == 0 else [1, 0] for k in kinds]
        m = rng.standard_normal((n, n)) + 1j * rng.standard_normal((n, n))
        ref = float(slycot.ab13md(m, np.ones(n, dtype=int), np.where(kinds == 0, 1, 2))[0])
        t0 = time.perf_counter()
        res = flexsat.mussv(m, blocks, lower=False)
        out[f"n{n}"] = {"upper": res.upper, "ab13md": ref, "ratio": res.upper / ref,
                        "nfev": res.info["nfev_upper"],
                        "time_s": round(time.perf_counter() - t0, 3)}
    return out


def run() -> dict:
    return {"spacecraft_a_152": spacecraft_cases(), "eval_cost_152": eval_cost(),
            "repeated_real_168": case_168(), "small": small_cases()}


if __name__ == "__main__":
    import json

    if "--quick" in sys.argv:
        res = {"spacecraft_a_152": spacecraft_cases(maxiter=1000)}
    else:
        res = run()
    print(json.dumps(res, indent=2, default=str))
