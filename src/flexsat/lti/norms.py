"""H-infinity norm of a continuous-time LTI system, with the peak data an optimiser needs.

The norm ``||G||_inf = sup_w sigma_max(G(jw))`` of a stable system is computed by the
level-set (Hamiltonian) method of Boyd, Balakrishnan and Kabamba (1989) and Bruinsma and
Steinbuch (1990), *A fast algorithm to compute the H-infinity norm of a transfer function
matrix*, Systems & Control Letters 14, 287-293, in the hybrid form of Benner and Mitchell
(2018, arXiv 1707.02497): the lower bound is improved by local maximisation of
``sigma_max(G(jw))`` (cheap, from a modal form of ``A``), and the Hamiltonian is used to
certify it or to find the frequency intervals where it is exceeded.

For ``gamma > sigma_max(D)``, with ``R = gamma^2 I - D^T D``, the Hamiltonian

    H(gamma) = [[A + B R^-1 D^T C,          B R^-1 B^T          ],
                [-C^T (I + D R^-1 D^T) C,  -(A + B R^-1 D^T C)^T]]

has the eigenvalue ``j w`` iff ``gamma`` is a singular value of ``G(j w)``
(Bruinsma-Steinbuch, Theorem 1). The starting lower bound is the largest of
``sigma_max(G(j w))`` at ``w = 0``, at the imaginary parts and moduli of the poles and at
``w = inf`` (Bruinsma-Steinbuch eq. 4.3), so that peaks of lightly damped modes are found
before any Hamiltonian is formed. The Hamiltonian's eigenvalues come from the
structure-preserving symplectic URV / periodic Schur method of Benner, Mehrmann and Xu
(1998) (SLICOT ``MB03XD``, :mod:`flexsat.lti._hamiltonian`), as in ``AB13DD``.
"""

from __future__ import annotations

from collections.abc import Sequence

import control
import numpy as np

from flexsat.lti._hamiltonian import hamiltonian_eigvals
from flexsat.lti._threads import blas_threads
from flexsat.lti.convert import as_statespace
from flexsat.lti.freqresp import FrequencyEvaluator, ModalForm, modal_form  # noqa: F401

__all__ = ["HinfNorm", "hinfnorm", "hinfnorm_matrices", "sigma_max", "modal_form"]

_EPS = np.finfo(float).eps


def _public_kernels() -> tuple:
    """Return numpy's public kernels, the reference and fallback of `_private_kernels`.

    ``eigvalsh``, ``solve`` (complex, real), ``svd`` and the singular values of a real
    matrix.
    """

    def svdvals_real(a: np.ndarray) -> np.ndarray:
        return np.linalg.svd(a, compute_uv=False)

    return np.linalg.eigvalsh, np.linalg.solve, np.linalg.solve, np.linalg.svd, svdvals_real


def _private_kernels() -> tuple:
    """Return the kernels of `_public_kernels`, called without numpy's wrappers.

    ``numpy.linalg`` checks and converts its arguments before calling these gufuncs
    (LAPACK ``heevd``, ``gesv``, ``gesdd`` per matrix), a fixed cost of a few microseconds
    per call on the hot path of `hinfnorm_matrices`, whose matrices are finite and of the
    right type by construction; the callers check the outputs are finite (a failure the
    wrappers would raise) where a failure is possible. Raises ImportError or
    AttributeError if numpy moves them.
    """
    from numpy.linalg import _umath_linalg as um

    eig, solve, svd_f, svd_n = um.eigvalsh_lo, um.solve, um.svd_f, um.svd

    def eigvalsh(gram: np.ndarray) -> np.ndarray:
        return eig(gram, signature="D->d")

    def solve_complex(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        return solve(a, b, signature="DD->D")

    def solve_real(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        return solve(a, b, signature="dd->d")

    def svd(a: np.ndarray):
        return svd_f(a, signature="D->DdD")

    def svdvals_real(a: np.ndarray) -> np.ndarray:
        return svd_n(a, signature="d->d")

    return eigvalsh, solve_complex, solve_real, svd, svdvals_real


def _kernels_agree(private: tuple, public: tuple) -> bool:
    """Check the private kernels once against the public functions, on small inputs.

    ``numpy.linalg._umath_linalg`` is not public API: a numpy release may rename or
    change it without notice. Any difference selects the public functions for the whole
    session (slower, same results).
    """
    rng = np.random.default_rng(0)
    a = rng.standard_normal((3, 3)) + 1j * rng.standard_normal((3, 3))
    b = rng.standard_normal((3, 2)) + 1j * rng.standard_normal((3, 2))
    h = a @ a.conj().T
    ar, br = a.real.copy(), b.real.copy()
    args = ((h[None],), (a, b), (ar, br), (a,), (ar,))
    with np.errstate(all="ignore"):
        for mine, ref, arg in zip(private, public, args, strict=True):
            got, want = mine(*arg), ref(*arg)
            pairs = zip(got, want, strict=True) if isinstance(want, tuple) else [(got, want)]
            if not all(np.array_equal(x, y) for x, y in pairs):
                return False
    return True


def _kernels() -> tuple:
    """Return the private kernels where they run and agree with numpy's, else the public."""
    public = _public_kernels()
    try:
        private = _private_kernels()
        return private if _kernels_agree(private, public) else public
    except Exception:  # pragma: no cover - another numpy layout
        return public


_eigvalsh, _solve, _solve_real, _svd, _svdvals_real = _kernels()
# 0, 1, ..., 16: the grid of one round of `_local_max` (as numpy.linspace builds it)
_STEPS17 = np.arange(17.0)
_STEPS17.flags.writeable = False


class HinfNorm(tuple):
    """Result of :func:`hinfnorm`: unpacks as ``(gamma, omega_peak)``.

    Attributes
    ----------
    gamma : float
        The H-infinity norm (``inf`` for an unstable system).
    omega : float
        A frequency (rad/s) where the norm is attained (``inf`` when the supremum is the
        feedthrough ``sigma_max(D)`` approached at infinite frequency).
    peaks : numpy.ndarray
        Frequencies of the local maxima of ``sigma_max(G(jw))`` found within
        ``active_tol`` (relative) of ``gamma``, the global one first; ``inf`` stands for
        the feedthrough ``sigma_max(D)`` (the limit at infinite frequency) when it is
        within ``active_tol`` too.
    peak_values : numpy.ndarray
        ``sigma_max(G(j peaks))``.
    u, v : list of numpy.ndarray
        Left and right singular vectors of the top singular value of ``G(j peaks[i])``
        (complex, unit norm): ``u[i]^H G(j peaks[i]) v[i] = peak_values[i]``.
    multiplicity : numpy.ndarray of int
        Number of singular values within ``1e-6`` (relative) of the top one at each peak;
        the gradient formulas of Apkarian and Noll (2006) need it to be 1.
    hamiltonians : int
        Number of Hamiltonian eigenvalue problems solved.
    stable : bool
        False when the system is not asymptotically stable (then ``gamma = inf``, as
        MATLAB's ``hinfnorm``).
    message : str
        What the result means, and why the norm is infinite when it is.
    """

    gamma: float
    omega: float

    def __new__(cls, gamma: float, omega: float, **extra):  # noqa: D102
        obj = super().__new__(cls, (float(gamma), float(omega)))
        obj.gamma = float(gamma)
        obj.omega = float(omega)
        obj.peaks = np.asarray(extra.get("peaks", np.empty(0)), dtype=float)
        obj.peak_values = np.asarray(extra.get("peak_values", np.empty(0)), dtype=float)
        obj.u = list(extra.get("u", []))
        obj.v = list(extra.get("v", []))
        obj.multiplicity = np.asarray(extra.get("multiplicity", np.empty(0)), dtype=int)
        obj.hamiltonians = int(extra.get("hamiltonians", 0))
        obj.stable = bool(extra.get("stable", True))
        obj.message = str(extra.get("message", ""))
        return obj

    def __getnewargs_ex__(self):  # pickling support for the extra attributes
        return (self.gamma, self.omega), {
            "peaks": self.peaks, "peak_values": self.peak_values, "u": self.u,
            "v": self.v, "multiplicity": self.multiplicity,
            "hamiltonians": self.hamiltonians, "stable": self.stable,
            "message": self.message,
        }

    def __repr__(self) -> str:
        text = f"HinfNorm(gamma={self.gamma!r}, omega={self.omega!r}"
        return text + ("" if self.stable else f", stable=False, message={self.message!r}") + ")"


class _Evaluator(FrequencyEvaluator):
    """`FrequencyEvaluator` of ``(A, B, C, D)`` with ``sigma_max`` and a count of points.

    Built and called inside `hinfnorm_matrices` (whose BLAS thread context is already
    entered: no context per call here). After `hinfnorm_matrices` has checked that every
    pole is in the open left half-plane, ``stable = True`` selects a lean modal
    evaluation: the same arithmetic as `FrequencyEvaluator.response` (same results to the
    bit) without its guards for a frequency on a pole, which cannot occur then.
    """

    def __init__(self, A, B, C, D, modal: ModalForm):
        self._setup((A, B, C, D), modal, balance=False)
        self.A, self.B, self.C = A, B, C
        self.count = 0
        self.stable = False

    def response(self, w: np.ndarray) -> np.ndarray:
        """``G(j w_k)`` for each ``w_k``: array of shape ``(len(w), p, m)``."""
        self.count += w.size
        if self.stable and self.route == "modal" and self._M is not None:
            r = 1.0 / ((1j * w)[:, None] - self.lam[None, :])
            return (r @ self._M).reshape(w.size, self.p, self.m) + self.d
        return self._response(np.asarray(w, dtype=float))

    def sigma(self, w: np.ndarray) -> np.ndarray:
        """``sigma_max(G(j w_k))`` for each ``w_k`` (``w`` a float array)."""
        g = self.response(w)
        if self.p == 1 or self.m == 1:
            return np.sqrt(np.sum(g.real**2 + g.imag**2, axis=(1, 2)))
        # sigma_max^2 = lambda_max of the smaller Gram matrix (Hermitian eigensolver)
        gram = (np.conj(np.swapaxes(g, 1, 2)) @ g if self.m <= self.p
                else g @ np.conj(np.swapaxes(g, 1, 2)))
        return np.sqrt(np.maximum(_eigvalsh(gram)[:, -1], 0.0))


def _sorted_unique(x: np.ndarray) -> np.ndarray:
    """``numpy.unique`` of a finite float array without ``-0.0`` (same result, no hashing).

    numpy >= 2.3 answers ``unique`` by a hash table, then sorts; on the ~100 candidate
    frequencies of a norm that costs more than the sort and compare done here.
    """
    x = np.sort(x)
    if x.size < 2:
        return x
    keep = np.empty(x.size, dtype=bool)
    keep[0] = True
    np.not_equal(x[1:], x[:-1], out=keep[1:])
    return x[keep]


_STEPS40 = np.arange(40.0)
_STEPS40.flags.writeable = False


def _geomspace40(start: float, stop: float) -> np.ndarray:
    """``numpy.geomspace(start, stop, 40)`` for ``0 < start``, ``0 < stop``: same values.

    The operations of numpy's ``geomspace`` and ``linspace`` (log10 of the ends, an
    equally spaced exponent grid, powers of 10, exact end points) without their
    argument handling, a fixed cost on small systems.
    """
    lo, hi = np.log10(np.float64(start)), np.log10(np.float64(stop))
    step = (hi - lo) / 39
    if step == 0.0 or not np.isfinite(step):
        return np.geomspace(start, stop, 40)
    y = _STEPS40 * step
    y += lo
    y[-1] = hi
    out = np.power(10.0, y)
    out[0] = start
    out[-1] = stop
    return out


def _local_max(ev: _Evaluator, lo: float, hi: float, npts: int = 17,
               rounds: int = 40, rtol: float = 1e-10,
               wtol: float = 1e-6) -> tuple[float, float]:
    """Maximise ``sigma_max(G(jw))`` on ``[lo, hi]`` by vectorised grid zooming.

    Each round evaluates ``npts`` equally spaced frequencies on the current bracket and
    shrinks it to the two grid cells around the best point (a factor ``(npts-1)/2`` per
    round). It stops when the bracket is below ``wtol`` times the initial one (at a
    smooth maximum the value is then within ``~wtol^2`` relative) or below ``rtol``
    relative to the frequency. (The grid is ``numpy.linspace(lo, hi, npts)``, built
    here by the same operations without its argument handling.)
    """
    best_w, best_s = lo, -1.0
    floor = wtol * (hi - lo) / max(rtol, 1e-300) + 1e-300
    steps = _STEPS17 if npts == 17 else np.arange(float(npts))
    div = npts - 1
    lo, hi = float(lo), float(hi)
    for _ in range(rounds):
        step = (hi - lo) / div
        if step == 0.0 or not np.isfinite(step):  # as linspace: denormal or empty bracket
            grid = np.linspace(lo, hi, npts)
        else:
            grid = steps * step
            grid += lo
            grid[-1] = hi
        s = ev.sigma(grid)
        k = int(s.argmax())
        gk = float(grid[k])
        if s[k] > best_s:
            best_s, best_w = float(s[k]), gk
        lo, hi = max(gk - step, 0.0), gk + step
        if hi - lo <= rtol * max(abs(best_w), floor):
            break
    return best_w, best_s


def _climb(ev: _Evaluator, w0: float, h: float, max_steps: int = 60) -> tuple[float, float]:
    """Local maximum of ``sigma_max(G(jw))`` reached uphill from ``w0``.

    Steps of size ``h`` then doubling ones move uphill until ``sigma`` decreases, which
    brackets a local maximum next to ``w0``; :func:`_local_max` then refines it. Unlike a
    grid over a wide band, this cannot jump to a different (lower) local maximum.
    """
    pts = np.array([max(w0 - h, 0.0), w0, w0 + h])
    s = ev.sigma(pts)
    if s[1] >= s[0] and s[1] >= s[2]:
        lo, hi = pts[0], pts[2]
    else:
        step = h if s[2] > s[0] else -h
        a, b, sb = w0, pts[2] if step > 0 else pts[0], max(s[0], s[2])
        lo, hi = (a, b) if step > 0 else (b, a)
        for _ in range(max_steps):
            if b <= 0.0:
                lo, hi = 0.0, a
                break
            step *= 2.0
            c = max(b + step, 0.0)
            sc = float(ev.sigma(np.array([c]))[0])
            if sc < sb:
                lo, hi = (a, c) if step > 0 else (c, a)
                break
            a, b, sb = b, c, sc
            lo, hi = (a, b) if step > 0 else (b, a)
    w, sv = _local_max(ev, float(lo), float(hi))
    return (w, sv) if sv >= s[1] else (w0, float(s[1]))


def _hamiltonian_blocks(A, B, C, D, gamma):
    """Blocks ``(F, G, -Q)`` of the Bruinsma-Steinbuch Hamiltonian ``H(gamma)``.

    ``H(gamma) = [[F, G], [-Q, -F^T]]`` (module docstring), with ``G`` and ``Q``
    symmetric.
    """
    m = D.shape[1]
    p = D.shape[0]
    if not D.any():  # strictly proper: R = gamma^2 I, no solve
        G = (B @ B.T) / (gamma * gamma)
        Q = C.T @ C
        return A, 0.5 * (G + G.T), -0.5 * (Q + Q.T)
    R = gamma * gamma * np.eye(m) - D.T @ D
    # gamma > sigma_max(D) (the callers' test levels): R is positive definite
    Rinv_DtC = _solve_real(R, D.T @ C)
    Rinv_Bt = _solve_real(R, B.T)
    F = A + B @ Rinv_DtC
    G = B @ Rinv_Bt
    Q = C.T @ (C + D @ Rinv_DtC) if p else np.zeros_like(A)
    G = 0.5 * (G + G.T)
    Q = 0.5 * (Q + Q.T)
    return F, G, -Q


def _peak_data(ev: _Evaluator, peaks: np.ndarray):
    """Top singular triplets of ``G(j w)`` at the peaks (``w = inf`` uses ``D``).

    ``G(j w)`` is formed here by an LU solve of ``(j w I - A) X = B`` rather than from
    the modal form, so that the returned values do not carry the conditioning of the
    eigenvectors of ``A``. (numpy's ``solve`` and ``svd`` kernels are called without
    their wrappers, same results; a failure, which the wrappers would raise, shows as
    non-finite values and goes to the wrappers.)
    """
    us, vs, mult, vals = [], [], [], []
    n = ev.A.shape[0]
    eye = np.eye(n)
    for w in peaks:
        if not np.isfinite(w) or n == 0:
            gk = ev.D.astype(complex)
        else:
            with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
                gk = _solve(1j * w * eye - ev.A, ev.B)
            if not np.all(np.isfinite(gk)):
                gk = np.linalg.solve(1j * w * eye - ev.A, ev.B)
            gk = ev.C @ gk + ev.D
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            U, s, Vh = _svd(gk)
        if not np.all(np.isfinite(s)):
            U, s, Vh = np.linalg.svd(gk)
        us.append(U[:, 0])
        vs.append(Vh[0].conj())
        vals.append(float(s[0]))
        mult.append(int(np.sum(s >= s[0] * (1 - 1e-6))))
    return us, vs, mult, np.asarray(vals)


@blas_threads()
def hinfnorm_matrices(A: np.ndarray, B: np.ndarray, C: np.ndarray, D: np.ndarray,
                      tol: float = 1e-10, *, omega_hint: Sequence[float] | None = None,
                      modal: ModalForm | None = None, active_tol: float = 1e-6,
                      max_iter: int = 30, max_peaks: int = 8,
                      certify: bool = True) -> HinfNorm:
    """Return the H-infinity norm of ``(A, B, C, D)``: the core of `hinfnorm`, no checks.

    For callers that evaluate many closed loops of validated real matrices (the
    optimiser of `flexsat.hinfstruct`): the modal form of ``A`` can be passed in.
    With ``certify=False`` no Hamiltonian is formed: the result is the lower bound from
    the candidate frequencies (poles, hints) refined by local maximisation, exact when
    the global peak is near one of them (used inside the optimiser, which certifies its
    final point).

    Parameters
    ----------
    A, B, C, D : ndarray
        Real state-space matrices (continuous time).
    tol : float, optional
        Relative accuracy of the level-set bisection.
    omega_hint : sequence of float, optional
        Extra candidate frequencies (rad/s), e.g. the previous peaks.
    modal : ModalForm, optional
        Modal form of ``A`` when already computed.
    active_tol : float, optional
        Relative tolerance of the peaks reported as active.
    max_iter, max_peaks : int, optional
        Bounds on the level-set iterations and on the peaks reported.
    certify : bool, optional
        Certify the global peak by the Hamiltonian test.

    Returns
    -------
    HinfNorm
        As `hinfnorm`.
    """
    n = A.shape[0]
    p, m = D.shape
    if p == 0 or m == 0:
        return HinfNorm(0.0, 0.0)
    if modal is None:
        modal = ModalForm(A)
    lam = modal.lam
    ev = _Evaluator(A, B, C, D, modal)
    if n:
        scale = max(1.0, float(np.max(np.abs(lam))))
        if np.max(lam.real) >= -10 * n * _EPS * scale:
            k = int(np.argmax(lam.real))
            return HinfNorm(np.inf, abs(lam[k].imag))
        ev.stable = True  # no frequency can be a pole: the lean evaluation
    sig_inf = float(np.max(_svdvals_real(D))) if D.any() else 0.0  # norm(D, 2)
    if n == 0:
        us, vs, mult, _ = _peak_data(ev, np.array([0.0]))
        return HinfNorm(sig_inf, 0.0, peaks=[0.0], peak_values=[sig_inf], u=us, v=vs,
                        multiplicity=mult)

    # Bruinsma-Steinbuch eq. (4.3): candidates 0, |Im p_i|, and |p_i| (resonance of
    # lightly damped modes), plus frequencies given by the caller (e.g. previous peaks).
    abs_im, abs_lam = np.abs(lam.imag), np.abs(lam)
    cand = [np.zeros(1), abs_im, abs_lam]
    # plus a coarse log grid over the poles' band (cheap in the modal form): it catches
    # broad, non-resonant peaks between poles, without which the first Hamiltonian test
    # can sit at gamma ~ sigma_max(D), where R = gamma^2 I - D^T D is nearly singular and
    # no eigensolver resolves the imaginary-axis eigenvalues
    mods = abs_lam[abs_lam > 0]
    if mods.size:
        cand.append(_geomspace40(0.1 * mods.min(), 10.0 * mods.max()))
    if omega_hint is not None:
        h = np.asarray(omega_hint, dtype=float).ravel()
        cand.append(np.abs(h[np.isfinite(h)]))
    cand = _sorted_unique(np.concatenate(cand))
    s_cand = ev.sigma(cand)
    maxima: dict[float, float] = {}
    # only the candidates that are local maxima of the sampled sigma_max (over the sorted
    # candidate frequencies) are refined: the others climb to the same peak as a
    # neighbour (on broad peaks the log grid puts many candidates on one hill)
    top = np.ones(cand.size, dtype=bool)
    if cand.size > 2:
        top[1:] &= s_cand[1:] >= s_cand[:-1]
        top[:-1] &= s_cand[:-1] >= s_cand[1:]
    order = np.argsort(-s_cand)
    order = order[top[order]]

    def step(w0: float) -> float:
        # the scale of the nearest pole's resonance width
        j = int(np.argmin(np.abs(abs_im - w0) + np.abs(abs_lam - w0)))
        return 0.25 * abs(lam[j].real) + 1e-6 * abs(w0) + 1e-12

    def refine(w0: float) -> tuple[float, float]:
        return _climb(ev, w0, step(w0))

    gam, w_pk = -1.0, 0.0
    for k in order[:1 if certify else 3]:
        wl, sl = refine(float(cand[k]))
        if sl < s_cand[k]:
            wl, sl = float(cand[k]), float(s_cand[k])
        maxima[wl] = sl
        if sl > gam:
            gam, w_pk = sl, wl
    if sig_inf > gam:
        gam, w_pk = sig_inf, np.inf
    n_ham = 0
    if gam <= 0.0:
        return HinfNorm(0.0, 0.0, hamiltonians=0)

    for _ in range(max_iter if certify else 0):
        g_test = gam * (1.0 + 2.0 * tol)
        F, G, Qm = _hamiltonian_blocks(A, B, C, D, g_test)
        n_ham += 1
        # structure-preserving eigensolver (SLICOT MB03XD, as in AB13DD): one of each
        # pair (lambda, -lambda), about twice as fast as a general 2n x 2n solve
        ev_h = hamiltonian_eigvals(F, G, Qm)
        # generous "on the axis" test: a (nearly) double imaginary eigenvalue moves by
        # ~sqrt(eps ||H||) under rounding; spurious candidates cost only a sigma_max
        # evaluation at the midpoints, a missed one would lose a peak
        absf = np.abs(F)
        norm_h = float(max(np.max(absf.sum(axis=0) + np.abs(Qm).sum(axis=0)),
                           np.max(np.abs(G).sum(axis=0) + absf.sum(axis=1))))
        thr = 1e-5 * np.abs(ev_h) + 10.0 * np.sqrt(_EPS * norm_h) + 1e3 * _EPS * scale
        wk = np.abs(ev_h[np.abs(ev_h.real) <= thr].imag)
        if wk.size == 0:
            break
        pts = _sorted_unique(np.concatenate([[0.0], wk]))
        if pts.size < 2:
            break
        mids = 0.5 * (pts[:-1] + pts[1:])
        s_mid = ev.sigma(mids)
        above = np.nonzero(s_mid > g_test)[0]
        if above.size == 0:
            break
        improved = False
        for i in above:
            wl, sl = _local_max(ev, float(pts[i]), float(pts[i + 1]))
            if sl < s_mid[i]:
                wl, sl = float(mids[i]), float(s_mid[i])
            maxima[wl] = sl
            if sl > gam:
                gam, w_pk, improved = sl, wl, True
        if not improved:
            break

    # other candidates close to the norm (several active peaks): refine them too
    for i in order:
        if s_cand[i] < gam * (1 - active_tol) or len(maxima) >= max_peaks:
            break
        w0 = float(cand[i])
        # a candidate within a climbing step of a known maximum climbs to it again (the
        # |Im p| and |p| candidates of one lightly damped mode)
        h0 = step(w0)
        if any(abs(w0 - w_) <= h0 for w_ in maxima):
            continue
        wl, sl = refine(w0)
        if all(abs(wl - w_) > 1e-6 * max(abs(w_), 1e-12) for w_ in maxima):
            maxima[wl] = sl
        if sl > gam:  # cannot exceed a certified norm beyond the tolerance
            gam, w_pk = max(gam, sl), wl

    # peak data: local maxima within active_tol of the norm, the global one first
    act = sorted(((s_, w_) for w_, s_ in maxima.items() if s_ >= gam * (1 - active_tol)),
                 reverse=True)
    peaks = [w_pk] + [w_ for s_, w_ in act if abs(w_ - w_pk) > 1e-9 * max(1.0, abs(w_pk))]
    if np.isfinite(w_pk) and sig_inf > 0 and sig_inf >= gam * (1 - active_tol):
        # the supremum approached at infinite frequency (sigma_max(D)) is active too: an
        # optimiser needs its gradient (a kink between a finite peak and the feedthrough)
        peaks.insert(1, np.inf)
    peaks = np.asarray(peaks[:max_peaks], dtype=float)
    us, vs, mult, values = _peak_data(ev, peaks)
    if np.isfinite(w_pk):
        gam = float(values[0])
    return HinfNorm(gam, w_pk, peaks=peaks, peak_values=values, u=us, v=vs,
                    multiplicity=mult, hamiltonians=n_ham)


def _as_matrices(sys, name: str = "sys"):
    sys = as_statespace(sys, name)  # a TransferFunction is realised (well scaled)
    if not isinstance(sys, control.StateSpace):
        raise TypeError(f"{name} must be a control.StateSpace, got {type(sys).__name__}")
    if sys.dt not in (0, None):
        raise ValueError(f"{name} must be continuous time (dt = 0), got dt = {sys.dt}")
    mats = [np.asarray(M, dtype=float) for M in (sys.A, sys.B, sys.C, sys.D)]
    for label, M in zip("ABCD", mats, strict=True):
        if not np.all(np.isfinite(M)):
            raise ValueError(f"{name}.{label} has non-finite entries")
    return mats


def hinfnorm(sys: control.StateSpace, tol: float = 1e-10, *,
             omega_hint: Sequence[float] | None = None,
             active_tol: float = 1e-6) -> HinfNorm:
    """H-infinity norm of a continuous-time state-space system and where it peaks.

    Level-set method of Bruinsma and Steinbuch (1990) (module docstring) with the
    starting lower bound of their eq. (4.3) and the local-optimisation acceleration of
    Benner and Mitchell (2018). The returned value is within a relative ``tol`` of the
    norm: the last Hamiltonian ``H(gamma (1 + 2 tol))`` has no imaginary-axis eigenvalue
    beyond which ``sigma_max`` exceeds ``gamma (1 + 2 tol)``.

    Parameters
    ----------
    sys : control.StateSpace or control.TransferFunction
        Continuous-time system ``(A, B, C, D)``, MIMO, with feedthrough; a transfer
        function is realised first (`flexsat.lti.convert.as_statespace`).
    tol : float, optional
        Relative accuracy of the norm, in ``(0, 0.1)``.
    omega_hint : sequence of float, optional
        Extra frequencies (rad/s) at which to evaluate the starting lower bound, for
        instance the peaks of a previous, nearby system (as in an optimiser).
    active_tol : float, optional
        Local maxima within this relative distance of the norm are reported as peaks.

    Returns
    -------
    HinfNorm
        A tuple ``(gamma, omega_peak)``; ``gamma = inf`` when ``sys`` is not
        asymptotically stable (then ``omega_peak`` is the frequency of the most
        unstable pole, ``.stable`` is False and ``.message`` says why). Extra
        attributes give all active peak frequencies and the top singular vectors there
        (see :class:`HinfNorm`).

    Raises
    ------
    TypeError
        If ``sys`` is not a ``control.StateSpace`` or ``TransferFunction``.
    ValueError
        If ``sys`` is discrete time or has non-finite entries, or ``tol`` is not in
        ``(0, 0.1)``.
    """
    A, B, C, D = _as_matrices(sys)
    if not (isinstance(tol, int | float) and 0 < tol < 0.1):
        raise ValueError(f"tol must be a float in (0, 0.1), got {tol!r}")
    if not (isinstance(active_tol, int | float) and 0 <= active_tol < 1):
        raise ValueError(f"active_tol must be in [0, 1), got {active_tol!r}")
    res = hinfnorm_matrices(A, B, C, D, float(tol), omega_hint=omega_hint,
                         active_tol=float(active_tol))
    _explain(res, A)
    return res


def _explain(res: HinfNorm, A: np.ndarray) -> None:
    """Fill ``res.stable`` and ``res.message`` (the norm is infinite only when unstable)."""
    if np.isfinite(res.gamma):
        where = "at infinite frequency" if np.isinf(res.omega) else f"at {res.omega:.6g} rad/s"
        res.message = f"H-infinity norm {res.gamma:.6g}, attained {where}"
        return
    lam = np.linalg.eigvals(A)
    k = int(np.argmax(lam.real))
    res.stable = False
    pole = complex(lam[k].real + 0.0, abs(lam[k].imag))  # + 0.0: no "-0" printed
    where = ("in the right half-plane" if pole.real > 1e-9 * max(1.0, abs(pole))
             else "on the imaginary axis (to rounding)")
    res.message = (
        f"not asymptotically stable: pole {pole:.6g} is {where}, so the H-infinity "
        "norm is infinite, as MATLAB's hinfnorm (omega is that pole's frequency)"
    )


def sigma_max(sys: control.StateSpace, omega: Sequence[float] | np.ndarray) -> np.ndarray:
    """Largest singular value of ``G(j omega_k)`` for each frequency (rad/s).

    Parameters
    ----------
    sys : control.StateSpace
        Continuous-time system.
    omega : array_like
        Frequencies in rad/s.

    Returns
    -------
    numpy.ndarray
        ``sigma_max(C (j w I - A)^-1 B + D)`` for each ``w``.
    """
    A, B, C, D = _as_matrices(sys)
    w = np.asarray(omega, dtype=float).ravel()
    if not np.all(np.isfinite(w)):
        raise ValueError("omega must be finite")
    return _Evaluator(A, B, C, D, ModalForm(A)).sigma(w)
