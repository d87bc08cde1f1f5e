"""Mixed-mu upper bound by D,G scalings (Fan, Tits, Doyle 1991; Young, Newlin, Doyle 1995).

The bound (Fan-Tits-Doyle 1991, Theorem 3.3, written for rectangular full blocks):
``beta >= mu(M)`` if there are ``D_l, D_r > 0`` commuting with the structure and ``G``
(nonzero only on the real blocks, Hermitian there) with

    M^H D_l M + j (G M - M^H G^H) - beta^2 D_r <= 0.                        (FTD)

Writing ``D_l = Dh_l^H Dh_l``, ``D_r = Dh_r^H Dh_r`` and ``G = Dh_r^H Gt Dh_l`` and
multiplying by ``Dh_r^-H`` / ``Dh_r^-1`` turns (FTD) into

    lambda_max( Mt^H Mt + j (Gt Mt - Mt^H Gt^H) ) <= beta^2,  Mt = Dh_l M Dh_r^-1,   (1)

a generalised eigenvalue problem that is quasi-convex in (D, G). Young, Newlin and Doyle
(1995, eq. 10) write the same test as the singular value condition

    sigma_max( (I + Gh^2)^-1/4 (Dy M Dy^-1 / beta - j Gh) (I + Gh^2)^-1/4 ) <= 1   (YND)

with ``Gh = Gt / beta`` and ``Dy = (I + Gh^2)^1/4 Dh`` (square structures).

Solver (structure exploiting, no SDP): ``Dh`` is parametrised per block (a positive scalar
``exp(s)`` for full blocks and 1x1 repeated blocks, ``expm(S)`` of a Hermitian ``k x k``
matrix ``S`` for repeated scalars of size k, so the implied ``D = expm(2 S)`` is a FULL
Hermitian positive definite block), ``Gt`` by a real ``k x k`` matrix ``X`` per real block
(``Gt = c sinh(sym(X) + j skew(X))``, all Hermitian ``k x k``; ``S`` likewise, without the
sinh). The sinh (matrix function of the Hermitian block) with ``c`` the bound at the start
(so ``sinh(X)`` is about YND's ``Gh = Gt / beta``) makes G steps relative once ``|Gh| >> 1``:
on nearly rank-deficient loops the optimum lies far out (YND's ``Gh`` of order 100-1000,
some D blocks tiny, ``Gt`` growing like ``D^-2``), a valley that is exponential in a linear
``Gt`` and nearly straight in ``X`` (spacecraft A, 152 channels at 266 rad/s, 3000
iterations: 0.12 instead of 0.21, with the retempering below). The log
parametrisation of the matrix blocks makes D steps relative, as for the scalar blocks: with
many repeated real blocks the optimal D blocks are ill-conditioned (some directions of a
block get a tiny D and a large Gt), and a linear parametrisation of ``Dh`` made BFGS crawl
there (3000 iterations for a bound that ``expm`` reaches in about 400 on a 76 x 76,
29-block spacecraft case). Start: Osborne balancing of the block-norm matrix (Osborne
1960), then a matrix analogue for the repeated blocks (``Dh^2 A Dh^2 = B`` for the Gram
matrices ``A``, ``B`` of the block's rows and columns, a matrix geometric mean). Refinement:
BFGS (full inverse Hessian, kept as a base plus pending rank-2 corrections: see ``_qn``;
weak Wolfe line search as in Lewis, Overton 2013)
on the log-sum-exp smoothing ``t log sum exp(lambda_i / t)`` of lambda_max in (1), with
``t`` driven to 0 in stages (a continuation on the nonsmooth maximum eigenvalue; cf. Lewis,
Overton 1996 on eigenvalue optimisation), ``t`` relative to the current bound: a stage is
retempered (``t`` recomputed, BFGS continued with its inverse Hessian) each time
``lambda_max`` falls to a tenth (``_RETEMPER``), so a stage whose bound falls far does not
stay on an oversmoothed function (which its stall test did not notice), a later stage
continues with the last inverse Hessian scaled by the ratio of the temperatures (unless
it re-measures the metric), the G parameters scaled in the quasi-Newton metric
(see ``_metric``; measured at the start and again where a later stage starts), the
coarse stages (``t`` at least ``1e-3`` relative) with their eigenpairs in single precision
when its errors are below ``1e-3 t``. One function and gradient costs one partial
Hermitian eigendecomposition (leading eigenvalues by LAPACK ``hetrd`` and ``stemr``, only
the eigenvectors inside the smoothing window back-transformed by ``unmqr``, see
``_leading_pairs``; ``heevd`` when the window needs a third of them) and a few matrix
products (gradients from the window's eigenvectors, block-diagonal parts only, the
Hermitian parameter blocks of one size decomposed by one stacked ``eigh``). The returned
bound is the exact lambda_max of (1) at the
final scalings, so the certificate holds independently of the smoothing and of the
solver's convergence.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from ._qn import bfgs
from ._structure import COMPLEX, FULL, REAL, Structure, parse_blocks

# sweeps of the matrix balancing of the repeated-block D scalings after the scalar Osborne
# start (on the 76 x 76 spacecraft case: starting bound 1.77 instead of 36.7)
_MSWEEPS = 10
# largest change of a matrix block's log-D parameters in one balancing sweep
_MSTEP = 4.0
# finite-difference step of the curvature probes of _metric
_PROBE_STEP = 1e-6
# solves with fewer iterations allowed do not measure the curvature ratio (two evaluations
# of their budget; robstab's rough passes allow a few): identity metric unless one is given
_PROBE_MIN_ITER = 50
# smoothing stages with a relative temperature at least this large find their eigenpairs in
# single precision when its errors are far below the temperature (_Problem.single_ok):
# 2-4x faster eigh
_SINGLE_EPS = 1e-3
# largest |eigenvalue| of the G parameters X (Gt = c sinh(X), c the starting bound): YND's
# Gh up to about 6e5 (sinh 14); beyond that the rounding of Gt Mt in (1) would no longer be
# small against lambda_max (where G -> infinity is the optimum, as for a real M with a
# repeated real block, the old linear Gt never got that far: steps beyond are rejected)
_XMAX = 14.0
# a smoothing stage is retempered (t = eps * lambda_max again, BFGS continued with its
# inverse Hessian; scaling that by t_new / t_old was tried: worse on all four spacecraft
# matrices that move) when lambda_max falls below this fraction of its value at the
# stage's start. 0.1 rather than 0.5 (t / lambda_max then runs from eps up to 10 eps): the
# smoother function of a larger relative t moves faster along the spacecraft loops' long
# valleys (bench_dg, bound after 500 / 1000 / 3000 evaluations: 73.71 rad/s 0.580 / 0.231 /
# 0.1129 -> 0.473 / 0.180 / 0.1122, at 266.37 rad/s 0.509 / 0.371 / 0.1390 -> 0.488 /
# 0.322 / 0.1303; 0.05 ended stage 1 on a failed line search at 73.71 rad/s, 0.1242)
_RETEMPER = 0.1
# a stage that ends otherwise (stall, failed line search) with lambda_max below this
# fraction of its start is retempered too rather than followed by the next stage (a
# fresh inverse Hessian): the old retempering threshold, kept as a fallback
_RETEMPER_END = 0.5
# a later stage takes the D/G curvature ratio measured at its start when it differs from
# the metric in use by more than this factor
_REMEASURE = 10.0
# the evaluations that need at least this fraction of the eigenpairs take all of them
# from ?heevd (see _Problem._fun)
_EVD_FRAC = 1.0 / 3.0
# eigenvalues within this many temperatures of lambda_max enter the smoothed function and
# its gradient: weights down to exp(-30) = 9e-14 of the largest, the rounding level of
# their double-precision sums (40 before; on spacecraft A's 152-channel loop at 73.71
# rad/s, where the window holds much of the spectrum, 44 eigenvectors on average over
# 1000 iterations instead of 58; 20 gave 41, and its truncation would be above rounding)
_WINDOW = 30.0


def _herm(v: np.ndarray) -> np.ndarray:
    """Hermitian matrices ``sym(X) + j skew(X)`` from real stacked ``X`` (k^2 reals each)."""
    vt = np.swapaxes(v, -1, -2)
    return 0.5 * (v + vt) + 0.5j * (v - vt)


@dataclass
class _Layout:
    scalar_blocks: np.ndarray  # blocks with scalar D (full blocks, 1x1 repeated)
    dgroups: list  # repeated blocks with k >= 2 (matrix D), BlockGroup
    ggroups: list  # real blocks (G), BlockGroup
    nparam: int
    slices: dict


def _layout(st: Structure) -> _Layout:
    scalar = np.array([i for i in range(st.nblocks)
                       if st.kind[i] == FULL or st.p[i] == 1], dtype=int)
    dgroups = st.groups((REAL, COMPLEX), min_k=2)
    ggroups = st.groups((REAL,), min_k=1)
    slices = {}
    pos = len(scalar)
    slices["s"] = slice(0, pos)
    for gi, g in enumerate(dgroups):
        size = len(g.blocks) * g.k * g.k
        slices[("d", gi)] = slice(pos, pos + size)
        pos += size
    for gi, g in enumerate(ggroups):
        size = len(g.blocks) * g.k * g.k
        slices[("g", gi)] = slice(pos, pos + size)
        pos += size
    return _Layout(scalar, dgroups, ggroups, pos, slices)


class _Problem:
    """Evaluate (1) and its gradient for one matrix and structure."""

    def __init__(self, m: np.ndarray, st: Structure, lay: _Layout):
        # the matrix D blocks expm(S) are complex Hermitian even for a real M (w = 0):
        # a real M would silently drop their imaginary parts in ``scaled``
        self.m = m.astype(complex) if lay.dgroups and not np.iscomplexobj(m) else m
        self.st = st
        self.lay = lay
        # map scalar parameter index -> rows / cols of M
        self.s_of_row = np.full(st.n_q, -1)
        self.s_of_col = np.full(st.n_p, -1)
        for j, b in enumerate(lay.scalar_blocks):
            self.s_of_row[st.rows(b)] = j
            self.s_of_col[st.cols(b)] = j
        self.row_has_s = self.s_of_row >= 0
        self.nvec = 16
        self.col_has_s = self.s_of_col >= 0
        self._has_s = bool(len(lay.scalar_blocks))
        # whether the G blocks cover every row of Gt Mt (all blocks real)
        self._g_all = sum(len(g.blocks) * g.k for g in lay.ggroups) == st.n_p
        self._tbuf = None  # work array of hmatrix
        self.nfev = 0
        self.gscale = 1.0  # Gt = gscale sinh(X) (module docstring)
        self.single = False
        self.last_single = False  # whether the last evaluation's eigenpairs were single
        self.last_x = None
        self._lam_cache: dict[bytes, float] = {}
        self._lwork: dict = {}  # LAPACK workspace sizes of _tridiag per (type, n)
        self._classes = self._size_classes()
        # the D group with the same blocks as each G group (all-real sizes k >= 2), or None
        dblocks = {(g.k, g.blocks.tobytes()): gi for gi, g in enumerate(lay.dgroups)}
        self._g_to_d = [dblocks.get((g.k, g.blocks.tobytes())) for g in lay.ggroups]
        # (x bytes, (t, gscale), f, grad, lambda_max) of an evaluation that the next call
        # may repeat (see _curvature_ratio)
        self.memo = None

    # -- parameter unpacking -------------------------------------------------------------
    def _size_classes(self) -> list:
        """Per block size ``k``: the D and G groups of that size and their parameter slices.

        The Hermitian parameter blocks of one size are decomposed by one stacked ``eigh``
        call (and their matrix functions formed by one product) rather than one call per
        group: on the 168-channel repeated-real case 5 calls instead of 11.
        """
        lay = self.lay
        by_k: dict[int, list] = {}
        for gi, g in enumerate(lay.dgroups):
            by_k.setdefault(g.k, []).append(("d", gi, len(g.blocks), lay.slices[("d", gi)]))
        for gi, g in enumerate(lay.ggroups):
            by_k.setdefault(g.k, []).append(("g", gi, len(g.blocks), lay.slices[("g", gi)]))
        return sorted(by_k.items())

    def unpack(self, x: np.ndarray, with_g: bool = True):
        """Return the scalar log-D parameters, the ``Dh`` blocks and the ``Gt`` blocks at ``x``.

        Also keeps each group's eigendecomposition (``_deig``, ``_geig``: for the chain rule
        of the gradient) and the inverses of the ``Dh`` blocks (``_dinv``, from the same
        eigendecomposition). ``with_g`` False leaves the ``Gt`` blocks out (None).
        """
        lay = self.lay
        s = x[lay.slices["s"]]
        dh: list = [None] * len(lay.dgroups)
        dinv: list = [None] * len(lay.dgroups)
        gt: list = [None] * len(lay.ggroups)
        self._deig = [None] * len(lay.dgroups)
        self._dexp = [None] * len(lay.dgroups)  # exp of the eigenvalues of S
        self._geig = [None] * len(lay.ggroups)
        if with_g:
            self._cq: dict = {}
        for k, parts in self._classes:
            if not with_g:
                parts = [part for part in parts if part[0] == "d"]
                if not parts:
                    continue
            v = np.concatenate([x[sl] for _, _, _, sl in parts]).reshape(-1, k, k)
            if k == 1:
                lam, q = v[:, :, 0].astype(float), np.ones_like(v, dtype=complex)
            else:
                lam, q = np.linalg.eigh(_herm(v))
            fq, fv = [], []
            pos = 0
            for kind, gi, nb, _ in parts:
                lq = (lam[pos:pos + nb], q[pos:pos + nb])
                pos += nb
                if kind == "d":
                    # log parametrisation Dh = expm(S), S Hermitian: D stays positive
                    # definite and its steps are relative (scale invariant), like exp(s)
                    self._deig[gi] = lq
                    self._dexp[gi] = np.exp(lq[0])
                    fq += [lq[1], lq[1]]
                    fv += [self._dexp[gi], np.exp(-lq[0])]
                else:  # Gt = gscale sinh(X), X Hermitian (module docstring)
                    self._geig[gi] = lq
                    fq.append(lq[1])
                    fv.append(self.gscale * np.sinh(lq[0]))
            if with_g:
                self._cq[k] = q  # the class's eigenvectors, for the gradient's chain rule
            f = _fun_herm(np.concatenate(fq), np.concatenate(fv))
            pos = 0
            for kind, gi, nb, _ in parts:
                if kind == "d":
                    dh[gi], dinv[gi] = f[pos:pos + nb], f[pos + nb:pos + 2 * nb]
                    pos += 2 * nb
                else:
                    gt[gi] = f[pos:pos + nb]
                    pos += nb
        self._dinv = dinv
        return s, dh, gt

    def scaled(self, s, dh):
        """``Mt = Dh_l M Dh_r^-1`` and the inverses of the matrix blocks."""
        rs = np.ones(self.st.n_q)
        cs = np.ones(self.st.n_p)
        es = np.exp(s)
        rs[self.row_has_s] = es[self.s_of_row[self.row_has_s]]
        cs[self.col_has_s] = 1.0 / es[self.s_of_col[self.col_has_s]]
        # one complex pass (the real outer product is cheap); the column products write
        # their (n, m, k) result straight into the columns (no reshaped copy)
        mt = self.m * (rs[:, None] * cs[None, :]) if self._has_s else self.m.copy()
        dinv = self._dinv  # of the same unpack (Q exp(-lam) Q^H)
        for g, d, di in zip(self.lay.dgroups, dh, dinv, strict=True):
            mt[g.idx_q.ravel(), :] = np.matmul(d, mt[g.idx_q, :]).reshape(-1, mt.shape[1])
            cols = np.matmul(np.swapaxes(mt[:, g.idx_p], 0, 1), di)  # (m, n, k)
            mt[:, g.idx_p] = np.swapaxes(cols, 0, 1)
        return mt, dinv

    def hmatrix(self, mt, gt):
        """Form the Hermitian matrix of (1), valid in its lower triangle.

        For a complex ``Mt`` the Gram part comes from BLAS ``zherk`` (half the work of a
        product) on ``Mt^T``, which is Fortran-ordered without a copy; that gives the
        complex conjugate of ``Mt^H Mt``, so the matrix returned is then ``conj(H)``
        (when :func:`_conj_form` says so): same eigenvalues, conjugate eigenvectors.
        """
        conj = _conj_form(mt)
        if conj:
            h = sla.blas.zherk(1.0, mt.T, trans=0, lower=1)
        else:
            h = mt.conj().T @ mt
        if gt:
            # A = j Gt Mt row block by row block (every row when all blocks are real),
            # then H (or conj(H)) += A + A^H in place: conj(A) + A^T for conj(H)
            n = self.st.n_p
            t = self._tbuf  # work array (reused: a fresh zeroed one cost 0.3 ms at 168)
            if t is None:
                t = self._tbuf = np.zeros((n, n), dtype=complex)
            if not self._g_all:
                t.fill(0.0)
            for g, gg in zip(self.lay.ggroups, gt, strict=True):
                t[g.idx_p.ravel(), :] = np.matmul(1j * gg, mt[g.idx_q, :]).reshape(-1, n)
            h += t.T if conj else t
            np.conjugate(t, out=t)
            h += t if conj else t.T
        return h

    def _forms(self, x):
        """Return ``(s, dh, gt, mt, dinv, h)`` at ``x``, or None for a rejected step.

        A trial step can overflow the scalings (exp of a large log-D, or a numerically
        singular D); it is then rejected and the line search shortens the step.
        """
        try:
            with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
                s, dh, gt = self.unpack(x)
                if any(lam.size and np.max(np.abs(lam)) > _XMAX for lam, _ in self._geig):
                    return None  # G beyond the parametrisation's range (_XMAX)
                mt, dinv = self.scaled(s, dh)
                h = self.hmatrix(mt, gt)
        except (np.linalg.LinAlgError, ValueError):
            return None
        if not np.all(np.isfinite(h)):
            return None
        return s, dh, gt, mt, dinv, h

    def lam_max(self, x):
        """``lambda_max`` of (1) at ``x`` (remembered for the last few ``x``)."""
        key = x.tobytes()
        if key in self._lam_cache:
            return self._lam_cache[key]
        forms = self._forms(x)
        if forms is None:
            val = np.inf
        else:
            h = forms[-1]
            n = h.shape[0]
            val = float(sla.eigh(h, eigvals_only=True, subset_by_index=[n - 1, n - 1],
                                 check_finite=False)[0])
        if len(self._lam_cache) >= 8:
            self._lam_cache.clear()
        self._lam_cache[key] = val
        return val

    def single_ok(self, x: np.ndarray, t: float) -> bool:
        """Whether single-precision eigenpairs are accurate enough at temperature ``t``.

        Their eigenvalue errors are about ``eps_32 ||H||``; required: at most ``1e-3 t``
        (``||H||_2 <= sqrt(2) ||tril(H)||_F``, the lower triangle being the valid part).
        A small ``lambda_max`` of a large ``H`` (the G terms cancelling a large Gram part,
        as on nearly rank-deficient spacecraft loops) keeps double precision.
        """
        forms = self._forms(x)
        if forms is None:
            return False
        nrm = np.sqrt(2.0) * np.linalg.norm(np.tril(forms[-1]))
        return bool(np.finfo(np.float32).eps * nrm <= 1e-3 * t)

    def _tridiag(self, h: np.ndarray):
        """Householder tridiagonalisation of ``h`` (lower triangle): see :func:`_leading_pairs`."""
        n = h.shape[0]
        cplx = np.iscomplexobj(h)
        trd, mqr = sla.get_lapack_funcs(("hetrd", "unmqr") if cplx else ("sytrd", "ormqr"),
                                        (h,))
        key = (trd.typecode, n)
        if key not in self._lwork:
            lwf = sla.get_lapack_funcs("hetrd_lwork" if cplx else "sytrd_lwork", (h,))
            self._lwork[key] = max(n, int(np.real(lwf(n, lower=1)[0])))
        c, d, e, tau, info = trd(h, lower=1, lwork=self._lwork[key])
        if info != 0:  # _leading_pairs falls back to scipy.linalg.eigh
            return h, None, None, None, None, None
        return h, c, d, e, tau, mqr

    # -- smoothed objective and gradient -----------------------------------------------
    def fun(self, x, t):
        memo, self.memo = self.memo, None
        if memo is not None and memo[1] == (t, self.gscale) and memo[0] == x.tobytes():
            # the curvature probe's evaluation (double precision) at the point where BFGS
            # then starts, with the same temperature and G scale
            f, grad, self.last_lmax = memo[2], memo[3].copy(), memo[4]
            self.last_x, self.last_single = x, False
            return f, grad
        self.nfev += 1
        with np.errstate(over="ignore", invalid="ignore"):
            f, grad = self._fun(x, t)
        if not (np.isfinite(f) and np.all(np.isfinite(grad))):
            # a trial step far out in G (sinh) or D overflowing the gradient: rejected,
            # the line search shortens it
            return np.inf, np.zeros_like(x)
        return f, grad

    def _fun(self, x, t):
        lay = self.lay
        forms = self._forms(x)
        if forms is None:
            return np.inf, np.zeros_like(x)
        s, dh, gt, mt, dinv, h = forms
        n = h.shape[0]
        r = min(n, self.nvec)
        single = self.single  # see upper_bound: coarse stages in single precision
        if single:
            with np.errstate(over="ignore", invalid="ignore"):
                h32 = h.astype(np.complex64 if np.iscomplexobj(h) else np.float32)
            # a trial step whose H leaves the single-precision range stays in double
            single = bool(np.all(np.isfinite(h32)))
            if single:
                h = h32
        tri = None
        while True:
            # eigenvectors only in the window of the smoothing (the weights below); all of
            # them by ?heevd from _EVD_FRAC n on (hetrd + stemr + unmqr at 152 channels:
            # 3.0 / 4.5 / 5.5 ms for 32 / 64 / 100 pairs, heevd 4.3 ms for all)
            if r >= _EVD_FRAC * n:
                lam, v = sla.eigh(h, driver="evd", check_finite=False)
                v = v[:, min(n - 1, int(np.count_nonzero(lam <= lam[-1] - _WINDOW * t))):]
            else:
                if tri is None:
                    tri = self._tridiag(h)
                lam, v = _leading_pairs(tri, r, _WINDOW * t)
            if v is not None:
                break
            r = min(n, 2 * r)
        if single:
            lam, v = lam.astype(float), v.astype(complex if np.iscomplexobj(v) else float)
        if _conj_form(mt):  # hmatrix formed conj(H): its eigenvectors are conj(V)
            v = v.conj()
        kept = v.shape[1]
        self.nvec = max(8, min(r, 2 * kept + 4))
        lmax = lam[-1]
        z = (lam[lam.size - kept:] - lmax) / t
        # (the columns of v: the eigenvalues above lmax - _WINDOW t; in double precision
        # the same test as z > -_WINDOW up to rounding, an excluded weight exp(-_WINDOW))
        keep = z > -_WINDOW
        ez = np.exp(z[keep])
        sez = ez.sum()
        f = lmax + t * np.log(sez)
        w = ez / sez
        vt = v[:, keep]
        self.last_lmax = lmax
        self.last_x = x
        self.last_single = single
        # U = (Mt - j Gt^H) V, Gamma = 2 U diag(w) V^H (d f = Re tr(Gamma^H dMt))
        mv = mt @ vt
        u = mv.copy()
        for g, gg in zip(lay.ggroups, gt, strict=True):
            gv = np.matmul(gg, vt[g.idx_p, :])
            u[g.idx_q.ravel(), :] -= 1j * gv.reshape(-1, vt.shape[1])
        uw = u * w[None, :]
        um = uw.conj().T @ mt  # diag(w) U^H Mt, shape (r, n_p)
        grad = np.zeros_like(x)
        # scalar D blocks: d f / d s = Re tr(K_l block) - Re tr(K_r block)
        ql = 2.0 * np.real(np.sum(mv * uw.conj(), axis=1))  # diag of K_l = Mt Gamma^H
        qr = 2.0 * np.real(np.sum(vt.T * um, axis=0))  # diag of K_r = Gamma^H Mt
        ns = len(lay.scalar_blocks)
        if ns:
            gs = np.bincount(self.s_of_row[self.row_has_s], weights=ql[self.row_has_s],
                             minlength=ns)
            gs -= np.bincount(self.s_of_col[self.col_has_s], weights=qr[self.col_has_s],
                              minlength=ns)
            grad[lay.slices["s"]] = gs
        # the matrix D and G blocks: gradients with respect to Dh and Gt, then the chain
        # rule through the matrix functions, one stacked product per block size
        zmat: dict = {}
        rows: dict = {}  # the rows of mv and vt of a D group, shared with its G group
        for gi, (g, di) in enumerate(zip(lay.dgroups, dinv, strict=True)):
            mvq, vtp = mv[g.idx_q, :], vt[g.idx_p, :]
            rows[gi] = (mvq, vtp)
            kl = 2.0 * np.matmul(mvq, np.swapaxes(uw[g.idx_q, :].conj(), 1, 2))
            kr = 2.0 * np.matmul(vtp, np.swapaxes(um[:, g.idx_p], 0, 1))
            kd = kl - kr
            zd = np.swapaxes(np.matmul(di, kd), 1, 2).conj()  # (Dh^-1 K)^H
            # chain rule through expm on Hermitian S = Q diag(l) Q^H (divided differences)
            lam = self._deig[gi][0]
            el = self._dexp[gi]
            dl = lam[:, :, None] - lam[:, None, :]
            de = el[:, :, None] - el[:, None, :]
            same = np.abs(dl) < 1e-9
            phi = np.where(same, 0.5 * (el[:, :, None] + el[:, None, :]),
                           de / np.where(same, 1.0, dl))
            zmat[("d", gi)] = (phi, zd)
        for gi, g in enumerate(lay.ggroups):
            same_d = self._g_to_d[gi]
            mvq, vtp = (rows[same_d] if same_d is not None
                        else (mv[g.idx_q, :], vt[g.idx_p, :]))
            y = np.matmul(mvq * w[None, None, :], np.swapaxes(vtp.conj(), 1, 2))
            zz = 1j * (y - np.swapaxes(y, 1, 2).conj())
            # chain rule through Gt = sinh(X) (divided differences of sinh, written
            # cosh(mean) sinhc(half difference) to stay accurate for close eigenvalues)
            lam = self._geig[gi][0]
            half = 0.5 * (lam[:, :, None] - lam[:, None, :])
            small = np.abs(half) < 1e-8
            sinhc = np.where(small, 1.0, np.sinh(half) / np.where(small, 1.0, half))
            phi = self.gscale * np.cosh(0.5 * (lam[:, :, None] + lam[:, None, :])) * sinhc
            zmat[("g", gi)] = (phi, zz)
        for k, parts in self._classes:
            keys = [(kind, gi) for kind, gi, _, _ in parts]
            zs = _frechet_herm(self._cq[k], *(np.concatenate([zmat[key][j] for key in keys])
                                              for j in (0, 1)))
            pos = 0
            for kind, _, nb, sl in parts:
                z = zs[pos:pos + nb]
                pos += nb
                zr, zi = z.real, z.imag
                if kind == "d":
                    grad[sl] = (0.5 * (zr + np.swapaxes(zr, 1, 2))
                                + 0.5 * (zi - np.swapaxes(zi, 1, 2))).ravel()
                else:
                    grad[sl] = (zr + zi).ravel()
        return f, grad

    # -- starting point ----------------------------------------------------------------
    def osborne(self, sweeps: int = 60) -> np.ndarray:
        """Osborne balancing of the block-norm matrix (Osborne 1960; YND 1995 s.4)."""
        st, lay = self.st, self.lay
        a2 = np.abs(self.m) ** 2
        nb = np.add.reduceat(np.add.reduceat(a2, st.off_q, axis=0), st.off_p, axis=1)
        np.fill_diagonal(nb, 0.0)
        tiny = 1e-300 + 1e-30 * nb.max(initial=0.0)
        logd = np.zeros(st.nblocks)
        for _ in range(sweeps):
            d2 = np.exp(2 * logd)
            r = nb @ (1.0 / d2) + tiny  # row i: sum_j N_ij^2 / d_j^2
            c = nb.T @ d2 + tiny  # col i: sum_j N_ji^2 d_j^2
            new = 0.25 * np.log(c / r)
            step = 0.5 * (new - logd)
            logd = logd + step
            logd -= logd.mean()
            if np.max(np.abs(step)) < 1e-6:
                break
        x = np.zeros(lay.nparam)
        x[lay.slices["s"]] = logd[lay.scalar_blocks]
        for gi, g in enumerate(lay.dgroups):
            m = len(g.blocks)
            eye = np.broadcast_to(np.eye(g.k), (m, g.k, g.k))
            re = eye * logd[g.blocks][:, None, None]
            x[lay.slices[("d", gi)]] = re.ravel()
        if lay.dgroups and _MSWEEPS:
            xm = self._matrix_balance(x, _MSWEEPS)
            # the matrix sweeps are a heuristic: beside the step limit of the sweeps
            # (_MSTEP), keep the scalar start when they end worse (before that limit, 152
            # channels at 400.5 rad/s gave a bound of 4e16 against 224 from the scalar one)
            if self.lam_max(xm) <= self.lam_max(x):
                x = xm
        return x

    def _matrix_balance(self, x: np.ndarray, sweeps: int) -> np.ndarray:
        """Balance the matrix D blocks: ``X A X = B`` per block, ``X = A^-1 # B``.

        ``A`` (``B``) is the Gram matrix of the block's rows (columns) of ``Mt`` outside the
        diagonal block, so the update equalises them as Osborne does for scalar blocks.
        """
        lay = self.lay
        good = x
        for sweep in range(sweeps + 1):
            try:
                s, dh, _ = self.unpack(x, with_g=False)
                mt, _ = self.scaled(s, dh)
            except np.linalg.LinAlgError:  # a numerically singular D block: keep the last
                return good  # usable scalings
            good = x
            if sweep == sweeps:  # the last update was checked: done
                break
            x = x.copy()
            for gi, g in enumerate(lay.dgroups):
                # all blocks of the group at once (stacked k x k problems)
                iq, ip = g.idx_q, g.idx_p  # (nb, k)
                # the block's rows and columns without the diagonal block, zeroed rather
                # than subtracted from the Gram matrices (a dominant diagonal block would
                # cancel catastrophically)
                nb = iq.shape[0]
                bi = np.arange(nb)[:, None, None]
                ki = np.arange(g.k)[None, :, None]
                rows = mt[iq, :]  # (nb, k, n_p)
                rows[bi, ki, ip[:, None, :]] = 0.0
                cols = np.swapaxes(mt[:, ip], 0, 1)  # (nb, n_q, k)
                cols[bi, iq[:, :, None], ki.reshape(1, 1, -1)] = 0.0
                a = rows @ _ct(rows)
                b = _ct(cols) @ cols
                tr = (np.trace(a, axis1=1, axis2=2).real
                      + np.trace(b, axis1=1, axis2=2).real)
                cur = x[lay.slices[("d", gi)]].reshape(len(g.blocks), g.k, g.k)
                live = tr > 1e-200  # a decoupled block has nothing to balance
                if not np.any(live):
                    continue
                eye = np.eye(g.k)
                reg = 1e-8 * np.where(live, tr, 1.0)[:, None, None] * eye
                a, b = a + reg, b + reg
                la, va = np.linalg.eigh(a)
                # a block whose regularised Gram matrix is not numerically positive
                # definite keeps its scaling (its update would be NaN and is rejected)
                live &= la.min(axis=1) > 0
                la = np.where(live[:, None], la, 1.0)
                ah = _fun_herm(va, np.sqrt(la))
                aih = _fun_herm(va, 1.0 / np.sqrt(la))
                lm, vm = np.linalg.eigh(ah @ b @ ah)
                xg = aih @ _fun_herm(vm, np.sqrt(np.maximum(lm, 0))) @ aih
                # half step (damping, as in the scalar sweep): Dh_inc^2 = X^(1/2)
                lx, vx = np.linalg.eigh(0.5 * (xg + _ct(xg)))
                dinc2 = _fun_herm(vx, np.sqrt(np.maximum(lx, 1e-300)))
                dcur = dh[gi]
                dnew = dcur @ dinc2 @ dcur
                ln, vn = np.linalg.eigh(0.5 * (dnew + _ct(dnew)))
                sm = _fun_herm(vn, 0.5 * np.log(np.maximum(ln, 1e-300)))
                snew = np.real(sm) + np.imag(sm)  # inverse of _herm
                # a sweep that moves a block's log-D by more than _MSTEP is an explosion
                # of a nearly singular Gram matrix (152 channels at 79.7 rad/s: a jump of
                # 340 in one sweep, bound 4e30), not balancing: that block keeps its D
                take = (live & np.all(np.isfinite(snew), axis=(1, 2))
                        & (np.max(np.abs(snew - cur), axis=(1, 2)) <= _MSTEP))
                x[lay.slices[("d", gi)]] = np.where(take[:, None, None], snew, cur).ravel()
        return x


def _metric(prob: _Problem, x: np.ndarray, t: float) -> np.ndarray | None:
    """Diagonal initial inverse Hessian for BFGS: the G parameters scaled against the D ones.

    The log-D parameters are dimensionless, ``Gt`` has the units of ``Mt``, and the two
    curvatures of the smoothed objective differ by orders of magnitude, in a ratio that
    depends on the problem (D / G: 270 on a 168 x 168 repeated-real case with
    ``lambda_max`` = 63, 0.03 on the 152-channel spacecraft loop at 3 rad/s with
    ``lambda_max`` = 3e-4; no power of ``lambda_max`` fits both). With the identity metric,
    BFGS spends hundreds of iterations learning that ratio (168 x 168, 1424 parameters:
    497 evaluations to 0.08 % of a tight bound; about 210 to 0.01 % with the ratio; the full
    Hessian diagonal measured at the start did no better than the ratio). The ratio is
    measured: Hutchinson's trace estimator (Hutchinson 1990, Commun. Stat. Simul. Comput.
    19) ``z' H z / n`` with a Rademacher ``z`` on each parameter group, ``H z`` by a finite
    difference of gradients (double precision), two evaluations. This plays the role of the
    normalisation ``Gh = Gt / beta`` of Young, Newlin and Doyle (1995, eq. 10), measured
    rather than assumed. A ratio below 1 is not used (identity): on the spacecraft loop's
    nearly rank-deficient ``M`` the start is far from the optimum (bound 20 at 299 rad/s,
    optimum near 0.3) and shrinking the G steps by the local ratio (5e-5 there) ended at
    0.35-0.50 after 3000 iterations, the identity at 0.30.
    """
    ratio = _curvature_ratio(prob, x, t)
    return None if ratio is None else _metric_of(prob.lay, ratio)


def _metric_of(lay: _Layout, ratio: float) -> np.ndarray:
    """Build the metric of a measured curvature ratio (ratios below 1 are not used).

    :func:`upper_bound` passes the ratio of its own G parameters ``X`` (``Gt = c sinh(X)``:
    near ``X = 0`` the linear ``Gt`` ratio over ``c^2``), so the clip at 1 applies in those
    units; clipping the linear ratio instead (``max(ratio, 1) / c^2``) ended higher on the
    three slow spacecraft matrices of bench_dg after 3000 iterations (0.124, 0.198, 0.174
    against 0.111, 0.118, 0.126).
    """
    metric = np.ones(lay.nparam)
    metric[_g_mask(lay)] = max(ratio, 1.0)
    return metric


def _g_mask(lay: _Layout) -> np.ndarray:
    """Which parameters are G parameters."""
    isg = np.zeros(lay.nparam, dtype=bool)
    for gi in range(len(lay.ggroups)):
        isg[lay.slices[("g", gi)]] = True
    return isg


def _curvature_ratio(prob: _Problem, x: np.ndarray, t: float) -> float | None:
    """Mean D curvature over mean G curvature at ``x`` (see :func:`_metric`), or None."""
    lay = prob.lay
    if not lay.ggroups or not lay.nparam:
        return None
    isg = _g_mask(lay)
    if isg.all() or not isg.any():
        return None
    single, prob.single = prob.single, False
    try:
        f0, g0 = prob.fun(x, t)
        lmax0 = prob.last_lmax if np.isfinite(f0) else None
        rng = np.random.default_rng(0)
        curv = []
        for mask in (~isg, isg):
            z = np.where(mask, rng.choice([-1.0, 1.0], lay.nparam), 0.0)
            h = _PROBE_STEP
            f1, g1 = prob.fun(x + h * z, t)
            curv.append(float(z @ (g1 - g0)) / (h * np.count_nonzero(mask)))
    finally:
        prob.single = single
    if lmax0 is not None:  # BFGS starts at x at the same t: its first evaluation (memo)
        prob.memo = (x.tobytes(), (t, prob.gscale), f0, g0.copy(), lmax0)
    if not (np.isfinite(f0) and np.isfinite(f1) and curv[0] > 0 and curv[1] > 0):
        return None  # a nonconvex or overflowing start: no measured ratio, identity
    return curv[0] / curv[1]


def _g_map(x: np.ndarray, lay: _Layout, fun) -> np.ndarray:
    """Apply the matrix function ``fun`` to the Hermitian G block of each real block."""
    x = x.copy()
    for gi, g in enumerate(lay.ggroups):
        sl = lay.slices[("g", gi)]
        lam, q = np.linalg.eigh(_herm(x[sl].reshape(len(g.blocks), g.k, g.k)))
        a = _fun_herm(q, fun(lam))
        x[sl] = (a.real + a.imag).ravel()  # inverse of _herm
    return x


def _g_internal(x: np.ndarray, lay: _Layout, scale: float) -> np.ndarray:
    """Map stored G parameters (``Gt``, linear) to the solver's (``Gt = scale sinh(X)``)."""
    return _g_map(x, lay, lambda lam: np.clip(np.arcsinh(lam / scale), -_XMAX, _XMAX))


def _g_external(x: np.ndarray, lay: _Layout, scale: float) -> np.ndarray:
    """Map the solver's G parameters (``Gt = scale sinh(X)``) to stored ones (linear)."""
    return _g_map(x, lay, lambda lam: scale * np.sinh(lam))


def _leading_pairs(tri, r: int, span: float | None = None):
    """Return the ``r`` largest eigenpairs (ascending) of a matrix from ``_tridiag``.

    LAPACK ``?stemr`` (MRRR, Dhillon, Parlett 2004) on the tridiagonal, eigenvectors back-
    transformed by the Householder reflectors (``?unmqr`` / ``?ormqr`` on the strictly lower
    part: ``Q = H(1) ... H(n-1)`` of ``?hetrd`` with ``lower``): the steps of ``?heevr``
    without its copy, scaling and workspace queries (at 168 channels 2.4 ms instead of
    3.7 ms per call). A failed step falls back to ``scipy.linalg.eigh``.

    With ``span``, only the eigenvectors of the eigenvalues above ``lam_max - span`` are
    back-transformed (the last columns; the back-transformation costs in proportion to
    them), and none when all ``r`` eigenvalues lie in that window (``v`` None: the caller
    asks for more).
    """
    h, c, d, e, tau, mqr = tri
    n = h.shape[0]

    def fallback():  # scipy's heevr driver
        lam, v = sla.eigh(h, subset_by_index=[n - r, n - 1], driver="evr",
                          check_finite=False)
        return lam, v if span is None else v[:, min(r - 1, np.count_nonzero(
            lam <= lam[-1] - span)):]

    if c is None:
        return fallback()
    stemr = sla.get_lapack_funcs("stemr", (d,))
    ee = np.zeros(n, dtype=d.dtype)
    ee[:-1] = e
    m, w, z, info = stemr(d, ee, 2, 0.0, 0.0, n - r + 1, n, compute_v=1,
                          lwork=18 * n, liwork=10 * n)
    if info != 0 or m != r:
        return fallback()
    w = w[:r].copy()
    j0 = 0
    if span is not None:
        if r < n and not w[0] < w[-1] - span:
            return w, None
        # (the top one always: a single-precision lam_max far out, on a trial step, can
        # exceed span / eps_32)
        j0 = min(r - 1, int(np.count_nonzero(w <= w[-1] - span)))
    v = np.zeros((n, r - j0), dtype=c.dtype, order="F")
    v[:] = z[:, j0:r]
    if n > 1:
        cq, _, info = mqr("L", "N", c[1:, :n - 1], tau, v[1:], lwork=max(1, 64 * (r - j0)))
        if info != 0:
            return fallback()
        v[1:] = cq
    return w, v


def _conj_form(mt: np.ndarray) -> bool:
    """Whether :meth:`_Problem.hmatrix` forms ``conj(H)`` (zherk route) for this ``Mt``."""
    return np.iscomplexobj(mt) and mt.flags.c_contiguous


def _ct(a: np.ndarray) -> np.ndarray:
    """Conjugate transpose of the last two axes."""
    return np.swapaxes(a.conj(), -1, -2)


def _frechet_herm(q: np.ndarray, phi: np.ndarray, z: np.ndarray) -> np.ndarray:
    """``Q (Phi o (Q^H Z Q)) Q^H``: the gradient through a matrix function of Hermitian blocks.

    For ``F = f(S)``, ``S = Q diag(l) Q^H``, and ``Phi`` the divided differences of ``f`` at
    the eigenvalues ``l`` (Daleckii-Krein), this maps the gradient ``Z`` with respect to
    ``F`` to the one with respect to ``S``; stacked over the leading axis.
    """
    qh = _ct(q)
    return q @ (phi * (qh @ z @ q)) @ qh


def _fun_herm(v: np.ndarray, f: np.ndarray) -> np.ndarray:
    """``V diag(f) V^H`` for stacked eigenvector matrices ``V`` and values ``f``."""
    return (v * f[..., None, :]) @ _ct(v)


@dataclass
class UpperResult:
    """Internal result of the upper-bound solver (unnormalised)."""

    upper: float
    x: np.ndarray
    dl: np.ndarray
    dr: np.ndarray
    g: np.ndarray
    dhat_l: np.ndarray
    dhat_r: np.ndarray
    gtilde: np.ndarray
    nfev: int
    stages: int
    exhausted: bool = False  # the iteration budget ran out before the last stage ended
    nfev_start: int = 0  # evaluations of the cold start's complex relaxation
    # D/G curvature ratio of the BFGS metric (see _metric), in the units of a linear Gt
    ratio: float | None = None


def _dense_scalings(prob: _Problem, x: np.ndarray):
    st, lay = prob.st, prob.lay
    s, dh, gt = prob.unpack(x)
    dhl = np.zeros((st.n_q, st.n_q), dtype=complex)
    dhr = np.zeros((st.n_p, st.n_p), dtype=complex)
    es = np.exp(s)
    for j, b in enumerate(lay.scalar_blocks):
        r, c = st.rows(b), st.cols(b)
        dhl[r, r] = es[j]
        dhr[c, c] = es[j]
    for g, d in zip(lay.dgroups, dh, strict=True):
        for mi in range(len(g.blocks)):
            dhl[np.ix_(g.idx_q[mi], g.idx_q[mi])] = d[mi]
            dhr[np.ix_(g.idx_p[mi], g.idx_p[mi])] = d[mi]
    gtl = np.zeros((st.n_p, st.n_q), dtype=complex)
    for g, gg in zip(lay.ggroups, gt, strict=True):
        for mi in range(len(g.blocks)):
            gtl[np.ix_(g.idx_p[mi], g.idx_q[mi])] = gg[mi]
    return dhl, dhr, gtl


def _start(prob: _Problem, m, st, lay, tol, maxiter, target, smoothing, both, warm):
    """Cold starting scalings: Osborne balancing, then the complex relaxation's D.

    Returns the start, the quasi-Newton iterations the relaxation used, its evaluations and
    the D/G curvature ratio measured at the Osborne start (None if not measured).
    """
    x = prob.osborne()
    used = nfev = 0
    ratio = None
    if (not warm and lay.ggroups and maxiter >= _PROBE_MIN_ITER and both and smoothing):
        # the relaxation pays where the D/G curvature ratio is below 1 (the nearly rank-
        # deficient spacecraft loops); where it is above (G steps scaled up by _metric)
        # the real problem from the Osborne start did better without it (168 x 168
        # repeated real: 221 evaluations to 1.4e-4 of a tight bound, 396 with it)
        lam0 = prob.lam_max(x)
        if np.isfinite(lam0) and lam0 > 0:
            t0 = smoothing[0] * lam0
            ratio = _curvature_ratio(prob, x, t0)
            if ratio is not None and ratio >= 1.0:
                return x, used, nfev, ratio
    if not warm and lay.ggroups and maxiter > 0 and both:
        # cold start with real blocks: solve the complex relaxation (D only, half the
        # parameters) first and start from its D with G = 0. It is never worse than the
        # Osborne start and on the nearly rank-deficient spacecraft loops much better
        # (152 channels at 299 rad/s after 1500 iterations: 1.71 instead of 10.2).
        cplx = parse_blocks([[abs(int(a)), int(b)] if st.kind[i] == REAL else [a, b]
                             for i, (a, b) in enumerate(st.raw)])
        rc = upper_bound(m, cplx, tol=tol, maxiter=max(1, maxiter // 4), target=target,
                         smoothing=smoothing, _both=False)
        used = min(rc.nfev, maxiter // 4)
        nfev = rc.nfev
        xc = np.zeros(lay.nparam)
        xc[:rc.x.size] = rc.x  # same layout for the scalar and matrix D parameters
        if prob.lam_max(xc) < prob.lam_max(x):
            x = xc
    return x, used, nfev, ratio


def upper_bound(m: np.ndarray, st: Structure, *, x0: np.ndarray | None = None,
                tol: float = 1e-4, maxiter: int = 400, target: float = 0.0,
                smoothing: tuple[float, ...] = (1e-2, 1e-4, 1e-6, 1e-8, 1e-10),
                ratio0: float | None = None, _both: bool = True) -> UpperResult:
    """Minimise lambda_max of (1) over the D,G scalings; see the module docstring.

    Parameters
    ----------
    m : ndarray
        The matrix ``M`` (``n_q x n_p``).
    st : Structure
        Parsed block structure.
    x0 : ndarray, optional
        Warm start (scaling parameters of a previous, nearby problem).
    tol : float
        Relative tolerance on the bound between smoothing stages.
    maxiter : int
        Total L-BFGS iterations allowed.
    target : float
        Stop as soon as the bound is below ``target * (1 + tol)`` (a known lower bound).
    smoothing : tuple of float
        Relative smoothing temperatures of the continuation.
    ratio0 : float, optional
        D/G curvature ratio of the BFGS metric (``UpperResult.ratio`` of a neighbouring
        solve, with ``x0``); measured here (two evaluations) when None.

    Returns
    -------
    UpperResult
        Bound and certificate (FTD and YND forms).
    """
    if _both and x0 is not None and m.shape[0] * m.shape[1] <= 1600 and maxiter > 0:
        # small problems: a warm start far from the optimum can leave the quasi-Newton
        # method in a badly scaled region (huge G); solve from both starts, keep the best
        warm = upper_bound(m, st, x0=x0, tol=tol, maxiter=maxiter, target=target,
                           smoothing=smoothing, ratio0=ratio0, _both=False)
        cold = upper_bound(m, st, x0=None, tol=tol, maxiter=min(maxiter, 150), target=target,
                           smoothing=smoothing, _both=False)
        return warm if warm.upper <= cold.upper else cold
    scale = float(np.max(np.abs(m))) if m.size else 0.0
    lay = _layout(st)
    if scale == 0.0:
        prob = _Problem(m, st, lay)
        x = prob.osborne(1)
        dhl, dhr, gtl = _dense_scalings(prob, x)
        z = np.zeros_like(gtl)
        return UpperResult(0.0, x, dhl.conj().T @ dhl, dhr.conj().T @ dhr, z, dhl, dhr, z, 0, 0)
    mn = m / scale
    prob = _Problem(mn, st, lay)
    warm = x0 is not None and x0.shape == (lay.nparam,)
    tgt2 = (target / scale) ** 2
    xw, l_warm = None, np.inf
    nfev_start = 0
    ratio = ratio0
    if warm:
        xw = _g_internal(x0, lay, scale)  # Gt scales like M
        l_warm = prob.lam_max(xw)
        if np.isfinite(l_warm) and l_warm > 0 and lay.ggroups:
            # the G scale of the parametrisation: the neighbour's bound (same lambda_max)
            prob.gscale = float(np.sqrt(l_warm))
            prob._lam_cache.clear()
            xw = _g_internal(x0, lay, scale * prob.gscale)
    if warm and target > 0 and l_warm <= tgt2 * (1 + tol) ** 2:
        # the neighbour's scalings already prove the target: no start to compare
        x = xw
    else:
        x, used_c, nfev_start, ratio_c = _start(prob, m, st, lay, tol, maxiter, target,
                                                smoothing, _both, warm)
        ratio = ratio_c if ratio is None else ratio
        maxiter = max(1, maxiter - used_c) if used_c else maxiter
        if warm and l_warm < prob.lam_max(x):
            x = xw
            # a warm start is already close: skip the coarse smoothing stages (keeping
            # them was tried: better on some isolated points, worse in robstab's sweeps)
            fine = tuple(e for e in smoothing if e <= 1e-3)
            smoothing = fine or smoothing[-1:]
    best_l = prob.lam_max(x)
    if lay.ggroups and np.isfinite(best_l) and best_l > 0 and not np.any(x[_g_mask(lay)]):
        prob.gscale = float(np.sqrt(best_l))  # G = 0: the scale changes no bound
    prob._lam_cache.clear()
    best_x = x.copy()
    used = 0
    stages = 0
    exhausted = False
    metric = None
    if lay.nparam and best_l > 0 and not (target > 0 and best_l <= tgt2 * (1 + tol) ** 2):
        h_prev, t_prev = None, 1.0  # the last BFGS's inverse Hessian and temperature
        for eps in smoothing:
            if used >= maxiter:
                break
            stages += 1
            h_carry = None
            while True:  # one stage: retempered while the bound falls (see _RETEMPER)
                t = eps * max(abs(best_l), 1e-12)
                fresh = False
                if maxiter >= _PROBE_MIN_ITER and h_carry is None and stages > 1:
                    # a later stage re-measures the ratio where it starts, in the solver's
                    # own units (G grown far out, smaller t): on spacecraft A at 0.365
                    # rad/s (bench_dg) the stage-1 ratio kept G small, the stages stalled
                    # at 0.1079; re-measured: 0.1030 (main: 0.1038)
                    # (taken when it moved by more than _REMEASURE: a small change only
                    # perturbed converging cases, 60 x 60 mixed: 841 evaluations, not 740)
                    rx = _curvature_ratio(prob, x, t)
                    old = 1.0 if metric is None else float(metric[_g_mask(lay)][0])
                    if rx is not None and abs(np.log(max(rx, 1.0) / old)) > np.log(_REMEASURE):
                        metric = _metric_of(lay, rx)
                        fresh = True
                if stages > 1 and h_carry is None and not fresh and h_prev is not None:
                    # a later stage continues with the last inverse Hessian, scaled by
                    # t_new / t_old (the curvature of the smoothed maximum grows like 1 / t
                    # across the eigenvalue cluster) instead of the diagonal metric again
                    # (bench_dg: 168 x 168 cold start 235 -> 173 evaluations and tighter,
                    # 5.6e-5 instead of 1.6e-4 of the tight bound; spacecraft A at 0.365
                    # rad/s 0.1030 -> 0.1018; 20 / 60 mixed AB13MD cases 415 / 746 -> 354 /
                    # 661 evaluations; unscaled: 564 evaluations on the 168 x 168 case).
                    # Not where the ratio was re-measured (a new metric starts afresh).
                    h_carry = h_prev.scaled(t / t_prev)
                if stages == 1 and h_carry is None:
                    if ratio is None and maxiter >= _PROBE_MIN_ITER:
                        ratio = _curvature_ratio(prob, x, t)
                        # kept in the units of a linear Gt (curvatures scale as gscale^2)
                        ratio = None if ratio is None else ratio * prob.gscale ** 2
                    metric = (None if ratio is None
                              else _metric_of(lay, ratio / prob.gscale ** 2))
                prob.single = eps >= _SINGLE_EPS and prob.single_ok(x, t)
                state = {"stop": False, "retemper": False}
                l_stage = best_l

                def stop(state=state, l_stage=l_stage):
                    lm = prob.last_lmax
                    if prob.last_single and (lm <= 0 or lm <= tgt2 * (1 + tol) ** 2):
                        # confirmed in double precision: single-precision eigenvalues are
                        # accurate against t (single_ok), not against the target's tol
                        # (a rank-one real case stopped 1.06e-4 above a target 1e-9 away)
                        lm = prob.lam_max(prob.last_x)
                    if lm <= 0 or (target > 0 and lm <= tgt2 * (1 + tol) ** 2):
                        state["stop"] = True
                    elif lm < _RETEMPER * l_stage:
                        state["retemper"] = True
                    return state["stop"] or state["retemper"]

                bout: dict = {}
                x, nit = bfgs(lambda v, t=t: prob.fun(v, t), x, maxiter - used, stop,
                               fdec=max(1e-5 * t, 0.05 * tol * abs(best_l)), metric=metric,
                               h0=h_carry, out=bout)
                used += nit
                h_prev, t_prev = bout["h"], t
                exhausted = used >= maxiter and not state["stop"]
                if prob.last_x is x and not prob.last_single:
                    lam = prob.last_lmax  # x's own double-precision evaluation
                else:
                    lam = prob.lam_max(x)
                if lam < best_l:
                    best_l, best_x = lam, x.copy()
                if not (state["stop"] or state["retemper"]) and best_l < _RETEMPER_END * l_stage:
                    state["retemper"] = True  # see _RETEMPER_END
                if state["stop"] or best_l <= 0 or not state["retemper"] or used >= maxiter:
                    break
                h_carry = bout["h"]
            if state["stop"] or best_l <= 0:
                break
    upper_n = float(np.sqrt(max(best_l, 0.0)))
    dhl, dhr, gtl = _dense_scalings(prob, best_x)
    best_x = _g_external(best_x, lay, scale * prob.gscale)  # Gt of M itself (warm starts)
    # undo the normalisation: M = scale * Mn, so beta and Gt scale by ``scale``
    gtl = gtl * scale
    dl = dhl.conj().T @ dhl
    dr = dhr.conj().T @ dhr
    g = dhr.conj().T @ gtl @ dhl
    return UpperResult(upper_n * scale, best_x, dl, dr, g, dhl, dhr, gtl, prob.nfev, stages,
                       exhausted and maxiter > 0, nfev_start, ratio)


def ftd_lmi(m: np.ndarray, dl: np.ndarray, dr: np.ndarray, g: np.ndarray,
            beta: float) -> np.ndarray:
    """Left side of (FTD): ``M^H D_l M + j (G M - M^H G^H) - beta^2 D_r``."""
    t = 1j * (g @ m)
    return m.conj().T @ dl @ m + t + t.conj().T - beta ** 2 * dr


def ynd_matrix(m: np.ndarray, dhat: np.ndarray, gtilde: np.ndarray, beta: float) -> np.ndarray:
    """Form the matrix of the YND singular value test for a square structure.

    Returns ``(I + Gh^2)^-1/4 (Dy M Dy^-1 / beta - j Gh) (I + Gh^2)^-1/4`` with
    ``Gh = Gt / beta`` and ``Dy = (I + Gh^2)^1/4 Dh``: its largest singular value is at most
    1 exactly when (FTD) holds (Young, Newlin, Doyle 1995, eq. 10).
    """
    gh = gtilde / beta
    gh = 0.5 * (gh + gh.conj().T)
    lam, v = np.linalg.eigh(gh)
    q4 = (v * (1 + lam ** 2) ** 0.25) @ v.conj().T
    qm4 = (v * (1 + lam ** 2) ** -0.25) @ v.conj().T
    dy = q4 @ dhat
    a = dy @ m @ np.linalg.inv(dy) / beta
    return qm4 @ (a - 1j * gh) @ qm4
