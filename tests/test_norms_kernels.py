"""The lean kernels of `flexsat.lti.norms` give numpy's results to the bit.

`hinfnorm_matrices` calls numpy's LAPACK kernels without their wrappers and rebuilds
``linspace``, ``geomspace`` and ``unique`` by the same operations, to cut its fixed cost
on small systems. hinfstruct's trajectories depend on every bit of the refined peaks
(a change of rounding in the peak search changed the demo's design, commit 011fa90), so
these tests hold each one to exact equality with the numpy function it replaces, and the
lean modal response to `FrequencyEvaluator`'s.
"""

from __future__ import annotations

import numpy as np

from flexsat.examples import flexible_system
from flexsat.lti import norms
from flexsat.lti.freqresp import FrequencyEvaluator, ModalForm


def test_geomspace_and_unique_match_numpy_exactly():
    rng = np.random.default_rng(7)
    for _ in range(500):
        a = 10.0 ** rng.uniform(-6, 3)
        b = a * 10.0 ** rng.uniform(0, 8)
        assert np.array_equal(norms._geomspace40(a, b), np.geomspace(a, b, 40))
        x = np.abs(np.round(rng.standard_normal(rng.integers(0, 60)), rng.integers(0, 3)))
        assert np.array_equal(norms._sorted_unique(x), np.unique(x))
    assert np.array_equal(norms._geomspace40(2.0, 2.0), np.geomspace(2.0, 2.0, 40))


def test_linalg_kernels_match_numpy_wrappers_exactly():
    rng = np.random.default_rng(3)
    a = rng.standard_normal((7, 7)) + 1j * rng.standard_normal((7, 7))
    b = rng.standard_normal((7, 3))
    ar = rng.standard_normal((4, 4)) + 4 * np.eye(4)
    br = rng.standard_normal((4, 5))
    assert np.array_equal(norms._solve(a, b), np.linalg.solve(a, b))
    assert np.array_equal(norms._solve_real(ar, br), np.linalg.solve(ar, br))
    g = rng.standard_normal((3, 2)) + 1j * rng.standard_normal((3, 2))
    for mine, ref in zip(norms._svd(g), np.linalg.svd(g), strict=True):
        assert np.array_equal(mine, ref)
    d = rng.standard_normal((3, 4))
    assert float(np.max(norms._svdvals_real(d))) == float(np.linalg.norm(d, 2))
    gram = np.conj(np.swapaxes(rng.standard_normal((5, 3, 3)) + 0j, 1, 2))
    gram = gram @ np.conj(np.swapaxes(gram, 1, 2))
    assert np.array_equal(norms._eigvalsh(gram), np.linalg.eigvalsh(gram))


def test_lean_modal_response_is_the_evaluators_and_sigma_the_svds():
    sys = flexible_system(30, 3, 2, np.random.default_rng(11))
    A, B, C, D = norms._as_matrices(sys)
    modal = ModalForm(A)
    ev = norms._Evaluator(A, B, C, D, modal)
    ev.stable = True
    ref = FrequencyEvaluator(abcd=(A, B, C, D), modal=modal, balance=False)
    w = np.concatenate([[0.0], np.geomspace(0.1, 2000.0, 97)])
    assert ev.route == ref.route == "modal"
    assert np.array_equal(ev.response(w), ref.response(w))
    # independent: the SVD of G(jw) by LU solves of (jw I - A) X = B
    g = np.array([C @ np.linalg.solve(1j * wk * np.eye(A.shape[0]) - A, B) + D for wk in w])
    np.testing.assert_allclose(ev.sigma(w), np.linalg.svd(g, compute_uv=False)[:, 0],
                               rtol=1e-9)
    assert ev.count == 2 * w.size


class _Resonance:
    """Stand-in evaluator: a peak ``1 / (1 + ((w - c) / 1e-4)^2)``; records every grid."""

    def __init__(self, c):
        self.c = c
        self.grids = []

    def sigma(self, w):
        self.grids.append(np.array(w))
        return 1.0 / (1.0 + ((w - self.c) / 1e-4) ** 2)


def test_local_max_grids_are_numpy_linspace():
    ev = _Resonance(1.2345678901)
    w, s = norms._local_max(ev, 1.0, 1.5)
    assert len(ev.grids) > 3
    for grid in ev.grids:
        assert np.array_equal(grid, np.linspace(grid[0], grid[-1], 17))
    # the documented stop: a bracket below wtol = 1e-6 times the initial one
    assert abs(w - ev.c) <= 1e-6 * 0.5
    assert s == ev.sigma(np.array([w]))[0] and s > 1 - 1e-4
