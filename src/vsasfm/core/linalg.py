"""Linear algebra of the laws, allocation-free.

The pseudo-inverse of (9)
-------------------------
``numpy.linalg.pinv`` (LAPACK SVD) is far too slow for a 1 kHz tick. :func:`pinv_solve_ws`
computes the same ``J^+ rhs`` by Householder QR of ``J`` (m x n, m >= n) and back
substitution, which is the unique least-squares solution when ``J`` has full column rank.
Full rank *in the sense of the rcond cut-off* is certified cheaply: with ``R`` the
triangular factor, ``kappa_2(J) <= kappa_F(R) = |R|_F |R^-1|_F``; when
``kappa_F(R) * rcond < 0.1`` every singular value exceeds ``10 rcond s_max``, so NumPy
keeps all of them and both results are the same. Otherwise (near-singular or rank
deficient ``J``, or ``m < n``: a redundant robot) a one-sided Jacobi SVD (Hestenes) is used
with exactly NumPy's rule: singular values ``s_i > rcond * max(s)`` are inverted, the
others dropped.

:func:`_min_norm_chol_into` is the minimum-norm solution of a short wide system through
the Cholesky factor of ``T T^T`` (the gathering law's 5 x n task).
"""

from __future__ import annotations

import math

import numpy as np

from .layout import jit, jit_inline


@jit
def _qr_solve(J, rhs, rcond, A, b, v, Rinv, x):
    """Least squares by Householder QR; False when not certified full rank (see module)."""
    m, n = J.shape
    for i in range(m):
        b[i] = rhs[i]
        for j in range(n):
            A[i, j] = J[i, j]
    for k in range(n):
        nrm2 = 0.0
        for i in range(k, m):
            nrm2 += A[i, k] * A[i, k]
        nrm = math.sqrt(nrm2)
        if not (nrm > 0.0) or not math.isfinite(nrm):
            return False
        alpha = -nrm if A[k, k] >= 0.0 else nrm
        v[k] = A[k, k] - alpha
        vn2 = v[k] * v[k]
        for i in range(k + 1, m):
            v[i] = A[i, k]
            vn2 += v[i] * v[i]
        A[k, k] = alpha
        f0 = 2.0 / vn2
        for j in range(k + 1, n):
            d = 0.0
            for i in range(k, m):
                d += v[i] * A[i, j]
            f = f0 * d
            for i in range(k, m):
                A[i, j] -= f * v[i]
        d = 0.0
        for i in range(k, m):
            d += v[i] * b[i]
        f = f0 * d
        for i in range(k, m):
            b[i] -= f * v[i]
    # certificate: kappa_F(R) rcond < 0.1
    nR = 0.0
    nRi = 0.0
    for j in range(n):
        Rinv[j, j] = 1.0 / A[j, j]
        nR += A[j, j] * A[j, j]
        nRi += Rinv[j, j] * Rinv[j, j]
        for i in range(j - 1, -1, -1):
            acc = 0.0
            for k in range(i + 1, j + 1):
                acc += A[i, k] * Rinv[k, j]
            Rinv[i, j] = -acc / A[i, i]
            nR += A[i, j] * A[i, j]
            nRi += Rinv[i, j] * Rinv[i, j]
    if not (math.sqrt(nR * nRi) * rcond < 0.1):
        return False
    for i in range(n - 1, -1, -1):
        acc = b[i]
        for k in range(i + 1, n):
            acc -= A[i, k] * x[k]
        x[i] = acc / A[i, i]
    return True


@jit
def _jacobi_pinv_solve(J, rhs, rcond, A, V, x):
    """``pinv(J, rcond) @ rhs`` by one-sided Jacobi SVD, NumPy's cut-off ``s > rcond s_max``."""
    m, n = J.shape
    for i in range(m):
        for j in range(n):
            A[i, j] = J[i, j]
    for i in range(n):
        for j in range(n):
            V[i, j] = 1.0 if i == j else 0.0
    for _sweep in range(80):
        rotated = False
        for p in range(n - 1):
            for qq in range(p + 1, n):
                a = 0.0
                bb = 0.0
                c = 0.0
                for i in range(m):
                    a += A[i, p] * A[i, p]
                    bb += A[i, qq] * A[i, qq]
                    c += A[i, p] * A[i, qq]
                if c == 0.0 or abs(c) <= 1e-15 * math.sqrt(a * bb):
                    continue
                rotated = True
                zeta = (bb - a) / (2.0 * c)
                t = (1.0 if zeta >= 0.0 else -1.0) / (abs(zeta) + math.sqrt(1.0 + zeta * zeta))
                cs = 1.0 / math.sqrt(1.0 + t * t)
                sn = cs * t
                for i in range(m):
                    ap = A[i, p]
                    aq = A[i, qq]
                    A[i, p] = cs * ap - sn * aq
                    A[i, qq] = sn * ap + cs * aq
                for i in range(n):
                    ap = V[i, p]
                    aq = V[i, qq]
                    V[i, p] = cs * ap - sn * aq
                    V[i, qq] = sn * ap + cs * aq
        if not rotated:
            break
    smax = 0.0
    for j in range(n):
        acc = 0.0
        for i in range(m):
            acc += A[i, j] * A[i, j]
        if acc > smax:
            smax = acc
    cutoff = rcond * math.sqrt(smax)
    for i in range(n):
        x[i] = 0.0
    for j in range(n):
        s2 = 0.0
        d = 0.0
        for i in range(m):
            s2 += A[i, j] * A[i, j]
            d += A[i, j] * rhs[i]
        if math.sqrt(s2) > cutoff:
            f = d / s2
            for i in range(n):
                x[i] += f * V[i, j]


@jit
def pinv_solve_ws(J, rhs, rcond, A, b, v, Rinv, V, x):
    """``x = pinv(J, rcond) @ rhs``; returns 0 (QR path) or 1 (Jacobi SVD path)."""
    m, n = J.shape
    if m >= n and _qr_solve(J, rhs, rcond, A, b, v, Rinv, x):
        return 0
    _jacobi_pinv_solve(J, rhs, rcond, A, V, x)
    return 1


@jit
def pinv_solve(J, rhs, rcond):
    """Allocating convenience form of :func:`pinv_solve_ws`: ``(x, path)``."""
    m, n = J.shape
    x = np.empty(n)
    path = pinv_solve_ws(J, rhs, rcond, np.empty((m, n)), np.empty(m), np.empty(m),
                         np.empty((n, n)), np.empty((n, n)), x)
    return x, path


@jit_inline
def _min_norm_chol_into(T, b, rcond, M, x):
    """``x = T^T (T T^T)^-1 b`` (the minimum-norm solution of ``T x = b``, T m x n with
    m <= 5) through the Cholesky factor of ``T T^T`` kept in ``M`` (at least (m + 1) x m:
    the factor, then the intermediate vector in row m). ``rcond < 0``: ``M`` already holds
    the factor. Returns False (``x`` untouched) when a pivot falls below ``rcond^2`` times
    the largest diagonal entry: ``T`` is then (nearly) rank deficient and the caller uses
    the pseudo-inverse instead."""
    m, n = T.shape
    if rcond >= 0.0:
        dmax = 0.0
        for i in range(m):
            for k in range(i + 1):
                acc = 0.0
                for j in range(n):
                    acc += T[i, j] * T[k, j]
                M[i, k] = acc
            if M[i, i] > dmax:
                dmax = M[i, i]
        tol = rcond * rcond * dmax
        if not dmax > 0.0:
            return False
        for k in range(m):
            d = M[k, k]
            for p in range(k):
                d -= M[k, p] * M[k, p]
            if not d > tol:
                return False
            d = math.sqrt(d)
            M[k, k] = d
            for i in range(k + 1, m):
                acc = M[i, k]
                for p in range(k):
                    acc -= M[i, p] * M[k, p]
                M[i, k] = acc / d
    y = M[m]
    for i in range(m):  # L y = b
        acc = b[i]
        for p in range(i):
            acc -= M[i, p] * y[p]
        y[i] = acc / M[i, i]
    for i in range(m - 1, -1, -1):  # L^T y = y
        acc = y[i]
        for p in range(i + 1, m):
            acc -= M[p, i] * y[p]
        y[i] = acc / M[i, i]
    for j in range(n):
        acc = 0.0
        for i in range(m):
            acc += T[i, j] * y[i]
        x[j] = acc
    return True
