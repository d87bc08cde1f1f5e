"""Eigenvalues of a real Hamiltonian matrix by a structure-preserving method.

For ``H = [[F, G], [Q, -F^T]]`` with ``G = G^T`` and ``Q = Q^T``, SLICOT ``MB03XD``
computes the eigenvalues from the symplectic URV decomposition and a periodic Schur
form (Benner, Mehrmann and Xu, *A numerically stable, structure preserving method for
computing the eigenvalues of real Hamiltonian or symplectic pencils*, Numer. Math. 78,
329-358, 1998). Compared with a general eigensolver on the ``2n x 2n`` matrix it

* works on ``n x n`` blocks, about twice as fast (the H-infinity norm's level-set test
  spends most of its time here; SLICOT ``AB13DD`` uses the same routine), and
* keeps the pairing ``(lambda, -lambda)`` exactly, so an eigenvalue on the imaginary
  axis stays on it instead of drifting by ``~sqrt(eps ||H||)``.

``MB03XD`` is compiled into slycot's extension module, which exports the Fortran symbol
without a Python wrapper; it is called here through :mod:`ctypes` (gfortran calling
convention: arguments by reference, hidden lengths of the character arguments last).
If the symbol is missing (another slycot build), :func:`hamiltonian_eigvals` falls back
to ``numpy.linalg.eigvals`` on the assembled matrix and says so in
:data:`BACKEND`.
"""

from __future__ import annotations

import ctypes

import numpy as np

__all__ = ["hamiltonian_eigvals", "BACKEND"]


def _load_mb03xd():
    try:
        import slycot._wrapper as wrapper

        fun = ctypes.CDLL(wrapper.__file__).mb03xd_
    except (ImportError, OSError, AttributeError):
        return None
    fun.restype = None
    # declared once, so that a call passes plain bytes and addresses (ints): building a
    # ctypes object per argument cost ~60 microseconds a call on 30-state systems
    ptr, char, length = ctypes.c_void_p, ctypes.c_char_p, ctypes.c_size_t
    fun.argtypes = [char] * 4 + [ptr] * 22 + [length] * 4
    return fun


_MB03XD = _load_mb03xd()
#: ``"slicot-mb03xd"`` when the structured solver is available, else ``"numpy-eigvals"``.
BACKEND = "slicot-mb03xd" if _MB03XD is not None else "numpy-eigvals"


def hamiltonian_eigvals(F: np.ndarray, G: np.ndarray, Q: np.ndarray,
                        *, structured: bool = True) -> np.ndarray:
    """Eigenvalues of ``H = [[F, G], [Q, -F^T]]`` with non-positive real part.

    Parameters
    ----------
    F, G, Q : numpy.ndarray
        Real ``n x n`` blocks; ``G`` and ``Q`` symmetric (only their upper and lower
        triangles are read by the structured solver).
    structured : bool, optional
        Use SLICOT ``MB03XD`` (default) when available; ``False`` forces the general
        eigensolver (used by the tests as the independent reference).

    Returns
    -------
    numpy.ndarray
        ``n`` complex eigenvalues, one of each pair ``(lambda, -lambda)``, mapped to
        ``Re <= 0`` (for a pair on the imaginary axis, as returned). (The
        general-solver fallback returns the ``Re <= 0`` half of its ``2n`` values, which
        can differ in count by round-off; callers use only ``|Im|`` of eigenvalues near
        the axis.)

    Raises
    ------
    ValueError
        If the blocks are not square of one size.

    Notes
    -----
    If the periodic QR algorithm of ``MB03XD`` does not converge (``INFO > 0``), the
    general eigensolver is used on the assembled matrix instead.
    """
    F = np.asarray(F, dtype=float)
    n = F.shape[0]
    for name, M in (("F", F), ("G", G), ("Q", Q)):
        if np.shape(M) != (n, n):
            raise ValueError(f"{name} must be {n} x {n}, got shape {np.shape(M)}")
    if n == 0:
        return np.zeros(0, dtype=complex)
    if not structured or _MB03XD is None:
        ev = np.linalg.eigvals(np.block([[F, G], [Q, -F.T]]))
        return ev[ev.real <= 0]
    a = np.array(F, dtype=float, order="F")
    # QG: lower triangle of Q in columns 1..n, upper triangle of G in columns 2..n+1
    qg = np.zeros((n, n + 1), order="F")
    qg[:, :n] = np.tril(Q)
    qg[:, 1:] += np.triu(G)
    ldwork = max(8 * n, 7 * n + n * n) + 64 * n
    # one buffer for T, WR, WI, SCALE, DWORK and a dummy (not referenced: JOB = 'E'),
    # one for the integers N, 1, LDWORK, ILO, INFO (Fortran INTEGER, by address)
    work = np.empty(n * n + 3 * n + ldwork + 1)
    t = work.ctypes.data                      # addresses: 8-byte doubles
    wr = t + 8 * n * n
    wi = wr + 8 * n
    scale = wi + 8 * n
    dwork = scale + 8 * n
    dummy = dwork + 8 * ldwork
    ints = np.array([n, 1, ldwork, 0, 0], dtype=np.intc)
    pn = ints.ctypes.data
    size = ints.itemsize
    p1, pld, pilo, pinfo = pn + size, pn + 2 * size, pn + 3 * size, pn + 4 * size
    _MB03XD(b"B", b"E", b"N", b"N", pn, a.ctypes.data, pn, qg.ctypes.data, pn, t, pn,
            dummy, p1, dummy, p1, dummy, p1, dummy, p1,
            wr, wi, pilo, scale, dwork, pld, pinfo, 1, 1, 1, 1)
    info = int(ints[4])
    if info < 0:  # pragma: no cover - argument error would be a bug here
        raise RuntimeError(f"MB03XD rejected argument {-info}")
    if info > 0:
        # the periodic QR algorithm did not converge: the general solver answers instead
        return hamiltonian_eigvals(F, G, Q, structured=False)
    ev = work[n * n:n * n + n] + 1j * work[n * n + n:n * n + 2 * n]
    # one member of each pair (lambda, -lambda) is returned; which one differs between
    # SLICOT releases (slycot 0.7's build mixes signs), so map them all to Re <= 0
    return np.where(ev.real > 0, -ev, ev)
