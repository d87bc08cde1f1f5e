"""COMPleib static-output-feedback targets (tests/data/compleib_published.json).

The data file separates published values that were read in their source (``verified``,
with a quote and a URL) from values recalled from memory (not citations). Verified today:
the HIFOO and MATLAB hinfstruct baselines of AC15, HF2D11, DLR2 and HE4 of Guo and Hu,
NeurIPS 2023 (Fig. 3 / Table 1, as written in the authors' code for them); the fast two
of these are tuned here and must come within 1 % of the best of them. The other fast
problems are compared with the recalled values, labelled as such. What does not depend
on either: every gamma is recomputed by SLICOT AB13DD on the closed loop built by
python-control, and no structured design may go below SB10AD's full-order optimum where
that applies.
"""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

import control
import numpy as np
import pytest

import flexsat
from flexsat.tunable import Gain

DATA = Path(__file__).resolve().parent / "data" / "compleib_published.json"
RAW = json.loads(DATA.read_text())
VERIFIED = {k: min((v for v in e["values"] if v["verified"] is True),
                   key=lambda v: v["gamma"])
            for k, e in RAW["problems"].items()
            if any(v["verified"] is True for v in e["values"])}
RECALLED = {k: min(v["gamma"] for v in e["values"] if v["verified"] is not True)
            for k, e in RAW["problems"].items()
            if any(v["verified"] is not True for v in e["values"])}
FAST = ["NN2", "NN15", "NN17", "AC17"]
# problems with a verified published value that tune in seconds (GH2023: 4-5 states)
FAST_VERIFIED = ["AC15", "HF2D11"]
# a number standing alone in a quote (not the digits of a name such as "AC15")
_NUMBER = re.compile(r"(?<![\w.])[-+]?\d+(?:\.\d*)?(?:[eE][-+]?\d+)?(?![\w.])")


def _closed_loop(P, K, ny, nu):
    """``F_l(P, K)`` for a static ``K`` and ``D22 = 0`` (COMPleib), written out: python-
    control's ``lft`` refuses gains of 1e5 as "not well-posed" although ``I - D22 K = I``."""
    A, B, C, D = (np.asarray(M) for M in (P.A, P.B, P.C, P.D))
    nw, nz = B.shape[1] - nu, C.shape[0] - ny
    assert not np.any(D[nz:, nw:])
    B1, B2, C1, C2 = B[:, :nw], B[:, nw:], C[:nz], C[nz:]
    D11, D12, D21 = D[:nz, :nw], D[:nz, nw:], D[nz:, :nw]
    return control.ss(A + B2 @ K @ C2, B1 + B2 @ K @ D21, C1 + D12 @ K @ C2,
                      D11 + D12 @ K @ D21)


def _solve(compleib, name):
    P, ny, nu = compleib(name)
    res = flexsat.hinfstruct(P, Gain("K", nu, ny), nmeas=ny, ncon=nu, starts=3, seed=0)
    cl = _closed_loop(P, np.asarray(res.controller.D), ny, nu)
    assert np.all(cl.poles().real < 0)
    assert abs(control.linfnorm(cl)[0] - res.gamma) <= 1e-7 * max(1.0, res.gamma)
    return res


def test_data_file_is_well_formed():
    sources = RAW["sources"]
    assert RAW["problems"]
    for name, entry in RAW["problems"].items():
        assert entry["values"], name
        for v in entry["values"]:
            assert v["source"] in sources, (name, v["source"])
            assert v["gamma"] > 0 and v["table"], name
            assert isinstance(v["verified"], bool), name
            if v["verified"]:
                # a verified value is one read in the source: the quote must carry the
                # number, and the entry says where it was read
                assert v.get("url") or sources[v["source"]].get("url"), name
                read = [float(x) for x in _NUMBER.findall(v["quote"].replace(",", "."))]
                assert any(abs(x - v["gamma"]) <= 1e-12 * v["gamma"] for x in read), (
                    name, v["gamma"], v["quote"])
    # the header's count is the count of verified entries (nothing claims more)
    assert RAW["verified_count"] == sum(
        v["verified"] for e in RAW["problems"].values() for v in e["values"])


@pytest.mark.parametrize("name", FAST_VERIFIED)
def test_fast_problems_reach_the_verified_published_value(compleib, name):
    # GH2023's best of HIFOO and hinfstruct (5 random starts); 3 starts here (measured:
    # AC15 15.1687 against 15.2, HF2D11 77237.85 against 7.72e4, both given to 3 digits)
    assert name in VERIFIED, f"{name}: the data file lost its verified value"
    ref = VERIFIED[name]
    res = _solve(compleib, name)
    cite = RAW["sources"][ref["source"]]["citation"]
    assert res.gamma <= ref["gamma"] * 1.01, (name, res.gamma, ref["gamma"], cite)


@pytest.mark.parametrize("name", FAST)
def test_fast_problems_reach_the_recalled_value(compleib, name):
    # recalled values, not citations: a regression guard of the search, no more
    res = _solve(compleib, name)
    assert res.gamma <= RECALLED[name] * 1.01, (name, res.gamma)


def test_zero_start_final_phase_works_in_the_scale_of_the_gains(compleib):
    # AC5's static gains reach ~1e5: in unit scaling the run stops on an absolute
    # gradient test and the (unit-scaled) stationarity measure calls the point a local
    # minimum; restarted in the scale of the gains reached it keeps descending
    P, ny, nu = compleib("AC5")
    unit = flexsat.hinfstruct(P, Gain("K", nu, ny), nmeas=ny, ncon=nu, starts=3, seed=0,
                              scale_params=False)
    res = _solve(compleib, "AC5")
    assert np.max(np.abs(res.params)) > 1e4
    assert res.gamma <= 0.99 * unit.gamma, (res.gamma, unit.gamma)
    assert res.gamma <= RECALLED["AC5"] * 1.01, res.gamma


@pytest.mark.slow
def test_sweep_within_one_percent_on_ninety_percent(shared_dir):
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    try:
        import bench_compleib
    finally:
        sys.path.pop(0)
    # the problems with a verified value (issue 13's target), 10 starts, 3000 iterations:
    # about 7 min serially (measured on 2 workers: 253 s, all four within 1 %)
    out = bench_compleib.run(names=sorted(VERIFIED), workers=None)
    assert not out["below_sb10ad_bound"], out["below_sb10ad_bound"]
    assert out["verified_values"] == len(VERIFIED)
    assert out["target_met"], out["above_verified_gaps_pct"]
