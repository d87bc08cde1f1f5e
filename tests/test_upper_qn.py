"""The compact BFGS inverse Hessian of the D,G solver against the textbook dense update."""

import numpy as np
import scipy.optimize as so

from flexsat.robust._qn import InvHessian, bfgs


def _dense_bfgs(h, s, y):
    """Nocedal-Wright (6.17): H+ = (I - rho s y') H (I - rho y s') + rho s s'."""
    rho = 1.0 / (s @ y)
    e = np.eye(s.size) - rho * np.outer(s, y)
    return e @ h @ e.T + rho * np.outer(s, s)


def test_compact_updates_match_the_dense_formula_across_folds():
    rng = np.random.default_rng(3)
    p = 20  # capacity max(8, p // 8) = 8: 30 updates fold three times
    diag = rng.uniform(0.5, 2.0, p)
    h = InvHessian(diag)
    ref = np.diag(diag)
    a = rng.standard_normal((p, p))
    hess = a @ a.T + p * np.eye(p)  # positive definite: s'y > 0
    for it in range(30):
        s = rng.standard_normal(p)
        y = hess @ s
        hy = h.matvec(y)
        rho = 1.0 / (s @ y)
        u = 0.5 * (rho * rho * (y @ hy) + rho) * s - rho * hy
        h.update(s, u)
        ref = _dense_bfgs(ref, s, y)
        np.testing.assert_allclose(h.matvec(y), s, rtol=1e-9, atol=1e-12)  # secant
        if it in (5, 17, 29):
            np.testing.assert_allclose(h.full(), ref, rtol=1e-9, atol=1e-12)
    g = rng.standard_normal(p)
    np.testing.assert_allclose(h.scaled(0.3).matvec(g), 0.3 * (ref @ g), rtol=1e-9)
    h.fold()
    np.testing.assert_allclose(h.matvec(g), ref @ g, rtol=1e-9)


def test_bfgs_minimises_rosenbrock_and_continues_from_its_inverse_hessian():
    def fun(x):
        return float(so.rosen(x)), so.rosen_der(x)

    x0 = np.full(30, -0.5)
    out: dict = {}
    x, nit = bfgs(fun, x0, 40, out=out)
    assert so.rosen(x) < so.rosen(x0)
    x, nit2 = bfgs(fun, x, 2000, h0=out["h"], ftol=0.0)
    np.testing.assert_allclose(x, np.ones(30), atol=1e-5)
