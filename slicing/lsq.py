"""Bounded sparse least squares for the width solve: an active set over Jacobi (or 2x2 block)
preconditioned conjugate gradients, written out so it stays fast on a busy machine.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp


def bounded_lsq(A, b, W, x0, lower, upper, pairs=None):
    """min |W (A x - b)|² with lower <= x <= upper, by clamping and re-solving (an active set)."""
    Aw = sp.diags(W) @ A
    M = (Aw.T @ Aw).tocsr()
    y = Aw.T @ (W * b)
    x = x0.copy()
    free = lower < upper
    for _ in range(8):
        x = _solve(M, y, x, free, pairs)
        low, high = free & (x < lower), free & (x > upper)
        if not (low.any() or high.any()):
            break
        x[low], x[high] = lower[low], upper[high]
        free &= ~(low | high)
    return x


def _solve(M, y, x, free, pairs=None):
    """Solve M x = y for the free entries with the others held at their values: fixed rows and
    columns become identity rows (cheap diagonal scalings, no sub-matrix slicing)."""
    if not free.any():
        return x
    fixed = np.where(free, 0.0, x)
    Mf = _held(M, free)
    rhs = np.where(free, y - M @ fixed, x)
    sol = _pcg(Mf, rhs, x, _block_jacobi(Mf, pairs))
    return np.where(free, sol, x)


def _held(M, free):
    """M with the rows and columns of the entries not free replaced by the identity's: the
    entries zeroed in place (no sparse products: a solve makes up to eight of these)."""
    M = M.tocsr()
    rows = np.repeat(np.arange(M.shape[0]), np.diff(M.indptr))
    data = M.data * (free[rows] & free[M.indices])
    return (sp.csr_matrix((data, M.indices, M.indptr), shape=M.shape)
            + sp.diags((~free).astype(np.float64))).tocsr()


def _block_jacobi(M, pairs):
    """Preconditioner: the inverse of M's diagonal, with the 2x2 blocks (w_p, s_p) of the points
    that may shift (pairs: their width and shift unknowns) inverted whole: a bead seen from one
    side only fixes w_p/2 + s_p but not each, and the plain diagonal cannot see that."""
    diag = M.diagonal().clip(1e-12)
    if pairs is None:
        return lambda r: r / diag
    i, j = pairs
    a, d = diag[i], diag[j]
    b = np.asarray(M[i, j]).ravel()
    det = a * d - b * b
    det = np.where(np.abs(det) > 1e-12 * a * d, det, a * d)

    def apply(r):
        z = r / diag
        z[i] = (d * r[i] - b * r[j]) / det
        z[j] = (a * r[j] - b * r[i]) / det
        return z
    return apply


def _pcg(M, b, x, precondition, rtol: float = 1e-7, maxiter: int = 500):
    """Jacobi-preconditioned conjugate gradients. Written out so the vector products are plain
    element-wise sums: BLAS's threaded dot spins badly when the machine is busy (10x slower)."""
    x = x.copy()   # updated in place below (the same sums as x + alpha p, without a new array each)
    r = b - M @ x
    z = precondition(r)
    p = z.copy()
    rz = float(np.sum(r * z))
    stop = rtol * float(np.sqrt(np.sum(b * b)))
    for _ in range(maxiter):
        if np.sqrt(np.sum(r * r)) <= stop:
            break
        q = M @ p
        alpha = rz / float(np.sum(p * q))
        x += alpha * p
        r -= alpha * q
        z = precondition(r)
        rz_new = float(np.sum(r * z))
        p *= rz_new / rz
        p += z
        rz = rz_new
    return x
