"""Batched Gauss-Newton engine behind :mod:`avcmm_drake.metrology.fitting` (thesis 4.5).

Internal module.  Everything here works on arrays with the Monte Carlo set axis
*last* (shape ``(..., M)``), so that each vectorised operation runs over M
contiguous numbers; this is what makes 10^6 small fits in one call fast.

The least-squares step solves ``J p = -d`` by an orthogonal factorisation
``J = Q T`` (eq 4.44-4.45): modified Gram-Schmidt on the augmented matrix
``[J, d]`` (Björck 1967), which is backward stable for least squares and gives
``Q^T d`` without forming Q.  ``T`` is kept for the parameter covariance.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import Callable

import numpy as np

__all__ = [
    "PointSets",
    "as_point_sets",
    "frames_from_axis",
    "qr_lstsq",
    "cholesky_lstsq",
    "gauss_newton",
    "chord_step",
    "principal_axes",
    "plane_normals",
    "spread_values",
]

#: Smallest ratio of the k-th singular value of the centred points to the
#: largest one that still counts as spread in k dimensions (rounding of data at
#: 1 m is ~1e-16 m; the scatter-matrix route squares it to ~1e-8 in this ratio).
RANK_RTOL = 1e-7


@dataclass(frozen=True)
class PointSets:
    """Validated, normalised point sets with the set axis last.

    Attributes
    ----------
    X : (3, n, M) centred and scaled coordinates (dimensionless).
    centroid : (3, M) centroid of each set in metres.
    scale : (M,) RMS distance of each set's points from its centroid in metres.
    batched : whether the caller passed (M, n, 3).
    offset : index of the first set in the caller's array (for messages).
    size : number of real sets.  A lone set is duplicated (internal M = 2) so
        that every reduction over the point axis runs in the same order as in
        a batch, which makes single and batched fits agree to rounding.
    part : the sets are one block of several whose results are joined (copied)
        afterwards, so a block's result arrays may stay views.
    """

    X: np.ndarray
    centroid: np.ndarray
    scale: np.ndarray
    batched: bool
    offset: int = 0
    size: int = 0
    part: bool = False

    def name(self, i: int) -> str:
        """Caller's name of set ``i`` of this chunk, for error messages."""
        return set_name(i + self.offset, self.batched)


def as_point_sets(func: str, points, min_points: int, offset: int = 0, part: bool = False) -> PointSets:
    """Validate ``points`` of shape (n, 3) or (M, n, 3) and normalise them.

    Raises
    ------
    ValueError
        Wrong shape, too few points, NaN/inf, or all points of a set coincident.
    """
    try:
        arr = np.asarray(points, dtype=float)
    except (TypeError, ValueError) as e:
        raise ValueError(f"{func}: points must be numbers, an array (n, 3) in metres; {e}") from None
    if arr.ndim not in (2, 3) or arr.shape[-1] != 3:
        raise ValueError(
            f"{func}: points must have shape (n, 3) or (M, n, 3); got shape {arr.shape}"
        )
    batched = arr.ndim == 3
    if not batched:
        arr = arr[None]
    if arr.shape[0] == 0:
        raise ValueError(f"{func}: points has M=0 point sets; expected at least one")
    n = arr.shape[1]
    if n < min_points:
        raise ValueError(f"{func}: needs at least {min_points} points per set; got n={n}")
    size = arr.shape[0]
    if size == 1:
        arr = np.concatenate([arr, arr])
    X = np.transpose(arr, (2, 1, 0)).copy(order="C")  # (3, n, M), a copy: worked on in place
    with np.errstate(invalid="ignore", over="ignore"):
        centroid = X.mean(axis=1)
    # A NaN or inf coordinate makes its set's centroid NaN or inf (a finite centroid
    # proves finite points): the points themselves are searched only then.
    if not np.isfinite(centroid).all():
        finite = np.isfinite(arr)
        if not finite.all():
            bad = np.argwhere(~finite)[0]
            where = f"points[{bad[0] + offset}, {bad[1]}]" if batched else f"points[{bad[1]}]"
            raise ValueError(f"{func}: points contains NaN or inf (first at {where})")
    X -= centroid[:, None, :]
    scale = np.sqrt(np.einsum("inm,inm->m", X, X) / n)  # RMS distance from the centroid
    # All points coincident to rounding: spread below 1e-12 of the distance from the origin.
    tiny = scale <= 1e-12 * np.maximum(np.sqrt(np.sum(centroid**2, axis=0)), 1e-300)
    if tiny.any():
        i = int(np.argmax(tiny))
        raise ValueError(f"{func}: all points of {set_name(i + offset, batched)} are coincident")
    X /= scale
    return PointSets(
        X=X, centroid=centroid, scale=scale, batched=batched, offset=offset, size=size, part=part
    )


def set_name(i: int, batched: bool) -> str:
    """Human name of point set ``i`` for error messages."""
    return f"points[{i}]" if batched else "points"


def principal_axes(X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Principal axes of centred point sets.

    Parameters
    ----------
    X : (3, n, M) centred points.

    Returns
    -------
    sv : (3, M) singular values of each (n, 3) set, descending, from the
        eigenvalues of the 3x3 scatter matrix (accurate to ~1e-8 of the largest,
        enough for rank tests at :data:`RANK_RTOL`).
    axes : (3, 3, M) unit principal directions, column j belonging to ``sv[j]``.

    Notes
    -----
    The 3x3 eigenproblems are solved in closed form, vectorised over the sets,
    several times faster than a LAPACK call per set: trigonometric eigenvalues
    locate the eigenvector of the best-separated eigenvalue (the cross product
    of two rows of ``C - lambda I``), the second comes from the other end of the
    spectrum orthogonalised against it (any perpendicular where the two are
    degenerate), and the eigenvalues are then the Rayleigh quotients of the
    vectors, accurate to the rounding of C (the trigonometric values alone lose
    up to half the digits near a double eigenvalue).  Sets with non-finite
    results are solved by ``numpy.linalg.eigh``.
    """
    C = _scatter(X)
    with np.errstate(invalid="ignore", divide="ignore"):
        w, axes = _sym3_eig(C)
    hard = ~(np.all(np.isfinite(axes), axis=(0, 1)) & np.all(np.isfinite(w), axis=0))
    if hard.any():
        wl, vl = np.linalg.eigh(np.moveaxis(C[:, :, hard], -1, 0))  # ascending
        w[:, hard] = wl[:, ::-1].T
        axes[:, :, hard] = np.transpose(vl[:, :, ::-1], (1, 2, 0))
    sv = np.sqrt(np.clip(w, 0.0, None))
    return np.ascontiguousarray(sv), np.ascontiguousarray(axes)


def _scatter(X: np.ndarray) -> np.ndarray:
    """Scatter matrices (3, 3, M) of centred points X (3, n, M)."""
    C = np.empty((3, 3, X.shape[-1]))
    for i in range(3):
        for j in range(i, 3):
            C[i, j] = C[j, i] = np.einsum("nm,nm->m", X[i], X[j])  # no product temporary
    return C


def plane_normals(X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Normals of the best-fit planes of centred point sets, and whether they span a plane.

    Cheaper than :func:`principal_axes` where only the direction of least
    spread is needed (the start of a 3D circle): one trigonometric eigenvalue
    and one null vector per set.  The rank decision is exact to the precision
    of :func:`principal_axes`: sets whose second invariant of the scatter matrix
    puts them anywhere near collinear are decided by it.

    Parameters
    ----------
    X : (3, n, M) centred points.

    Returns
    -------
    normal : (3, M) unit vectors (sign arbitrary).
    sv : (3, M) singular values where :func:`principal_axes` was consulted,
        else the first two set to 1 and the third to 0 (clearly of rank 2).
    """
    C = _scatter(X)
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        normal = _null_vector(C, _least_eigenvalue(C))
    near = _near_collinear(C) | ~np.all(np.isfinite(normal), axis=0)
    sv = np.zeros((3, C.shape[-1]))
    sv[:2] = 1.0
    if near.any():
        svn, axn = principal_axes(np.ascontiguousarray(X[..., near]))
        sv[:, near] = svn
        normal[:, near] = axn[:, 2]
    return normal, sv


def _least_eigenvalue(C: np.ndarray) -> np.ndarray:
    """Smallest eigenvalue (M,) of symmetric positive semi-definite C (3, 3, M).

    Nearly planar sets (the points of a circle) have lambda_3 << lambda_2: Newton's
    method on the characteristic polynomial from 0 then converges at once (the
    first step is det / c2, relative error about lambda_3 / lambda_2, squared by
    each further step), far cheaper than the trigonometric solution.  Where
    lambda_3 is not below 1e-4 of c2 / tr (<= lambda_2), or the set is near
    collinear, the trigonometric value is used.
    """
    a11, a22, a33 = C[0, 0], C[1, 1], C[2, 2]
    a12, a13, a23 = C[0, 1], C[0, 2], C[1, 2]
    tr = a11 + a22 + a33
    c2 = (a11 * a22 - a12 * a12) + (a11 * a33 - a13 * a13) + (a22 * a33 - a23 * a23)
    det = a11 * (a22 * a33 - a23 * a23) - a12 * (a12 * a33 - a23 * a13) + a13 * (a12 * a23 - a22 * a13)
    lam = det / c2
    for _ in range(2):
        lam = lam - (((lam - tr) * lam + c2) * lam - det) / ((3.0 * lam - 2.0 * tr) * lam + c2)
    # Newton's value stands where the set is not near collinear (c2 clear of zero), the
    # value is non-negative to rounding and small against lambda_2.
    slow = ~((c2 > 1e-10 * tr * tr) & (lam >= -1e-14 * tr) & (lam * tr < 1e-4 * c2))
    if slow.any():
        lam = np.where(slow, _sym3_values(C)[0][2], lam)
    return lam


def _near_collinear(C: np.ndarray) -> np.ndarray:
    """Sets (M,) whose scatter matrix C (3, 3, M) puts them anywhere near collinear.

    lambda_2 >= c2 / (2 lambda_1) >= c2 / (2 tr) with c2 the second invariant; below
    1e-10 tr^2 the careful route (:func:`principal_axes`) must decide.
    """
    a11, a22, a33 = C[0, 0], C[1, 1], C[2, 2]
    a12, a13, a23 = C[0, 1], C[0, 2], C[1, 2]
    tr = a11 + a22 + a33
    c2 = (a11 * a22 - a12 * a12) + (a11 * a33 - a13 * a13) + (a22 * a33 - a23 * a23)
    return ~(c2 > 1e-10 * tr * tr)


def spread_values(X: np.ndarray) -> np.ndarray:
    """Singular values (3, M) as :func:`plane_normals` returns them, for the rank test alone.

    Sets clearly spread in two or more dimensions get (1, 1, 0) without any
    eigenproblem; the others (near collinear) their values from
    :func:`principal_axes`.
    """
    C = _scatter(X)
    near = _near_collinear(C)
    sv = np.zeros((3, C.shape[-1]))
    sv[:2] = 1.0
    if near.any():
        sv[:, near] = principal_axes(np.ascontiguousarray(X[..., near]))[0]
    return sv


def _sym3_values(C: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Trigonometric eigenvalues (3, M), descending, of symmetric C (3, 3, M), and ``r``."""
    a11, a22, a33 = C[0, 0], C[1, 1], C[2, 2]
    a12, a13, a23 = C[0, 1], C[0, 2], C[1, 2]
    q = (a11 + a22 + a33) / 3.0
    b11, b22, b33 = a11 - q, a22 - q, a33 - q
    p2 = (b11 * b11 + b22 * b22 + b33 * b33 + 2.0 * (a12 * a12 + a13 * a13 + a23 * a23)) / 6.0
    p = np.sqrt(p2)
    det = b11 * (b22 * b33 - a23 * a23) - a12 * (a12 * b33 - a23 * a13) + a13 * (a12 * a23 - b22 * a13)
    r = np.where(p > 0, np.clip(det / (2.0 * p2 * p), -1.0, 1.0), 1.0)
    phi = np.arccos(r) / 3.0
    l1 = q + 2.0 * p * np.cos(phi)
    l3 = q + 2.0 * p * np.cos(phi + 2.0 * np.pi / 3.0)
    return np.stack([l1, 3.0 * q - l1 - l3, l3]), r


def _sym3_eig(C: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Eigenvalues (3, M), descending, and unit eigenvectors (3, 3, M) of symmetric C (3, 3, M)."""
    (l1, l2, l3), _ = _sym3_values(C)
    top = (l1 - l2) >= (l2 - l3)  # the largest eigenvalue is the best separated
    va = _null_vector(C, np.where(top, l1, l3))
    vb = _null_vector(C, np.where(top, l3, l1))
    vb = vb - np.sum(vb * va, axis=0) * va
    nb = np.sqrt(np.sum(vb * vb, axis=0))
    degenerate = ~(nb > 0.5)  # the other two coincide: any perpendicular will do
    if degenerate.any():
        vb[:, degenerate] = frames_from_axis(np.ascontiguousarray(va[:, degenerate]))[:, 0]
        nb[degenerate] = 1.0
    vb /= nb
    v1 = np.where(top, va, vb)
    v3 = np.where(top, vb, va)
    v2 = cross3(v3, v1)
    V = np.stack([v1, v2, v3], axis=1)
    CV = C[:, 0, None] * V[0][None] + C[:, 1, None] * V[1][None] + C[:, 2, None] * V[2][None]
    w = np.sum(V * CV, axis=0)  # Rayleigh quotients
    order = np.argsort(-w, axis=0, kind="stable")
    cols = np.arange(C.shape[-1])
    return w[order, cols], V[:, order, cols]


def _null_vector(C: np.ndarray, lam: np.ndarray) -> np.ndarray:
    """Unit vector spanning the null space of C - lam I (3, M): the largest cross product of two rows."""
    a, b, c = C[0, 0] - lam, C[1, 1] - lam, C[2, 2] - lam
    d, e, f = C[0, 1], C[0, 2], C[1, 2]
    # Rows r0 = (a, d, e), r1 = (d, b, f), r2 = (e, f, c); their cross products, written out.
    x01, y01, z01 = d * f - e * b, e * d - a * f, a * b - d * d
    x02, y02, z02 = d * c - e * f, e * e - a * c, a * f - d * e
    x12, y12, z12 = b * c - f * f, f * e - d * c, d * f - b * e
    n01 = x01 * x01 + y01 * y01 + z01 * z01
    n02 = x02 * x02 + y02 * y02 + z02 * z02
    n12 = x12 * x12 + y12 * y12 + z12 * z12
    use02 = n02 > n01
    x, y, z, n = (np.where(use02, u, v) for u, v in ((x02, x01), (y02, y01), (z02, z01), (n02, n01)))
    use12 = n12 > n
    x, y, z, n = (np.where(use12, u, v) for u, v in ((x12, x), (y12, y), (z12, z), (n12, n)))
    return np.stack([x, y, z]) / np.sqrt(n)


def frames_from_axis(z: np.ndarray) -> np.ndarray:
    """Right-handed orthonormal frames whose third axis is the unit vector ``z``.

    Parameters
    ----------
    z : (3, M) unit vectors.

    Returns
    -------
    (3, 3, M) rotation matrices R with columns (x, y, z): ``R[:, 2] == z``.
    The first axis is the normalised cross product of z with the coordinate
    axis least aligned with it, so the frame is a smooth function of z locally.
    """
    z0, z1, z2 = z[0], z[1], z[2]
    a0, a1, a2 = np.abs(z0), np.abs(z1), np.abs(z2)
    # The picked axis e is argmin |z_k| (the first on ties); x = e x z has one zero component.
    e0 = (a0 <= a1) & (a0 <= a2)
    e1 = ~e0 & (a1 <= a2)
    e2 = ~(e0 | e1)
    R = np.empty((3, 3) + z.shape[1:])
    x0, x1, x2 = R[0, 0], R[1, 0], R[2, 0]
    # Sets about one nominal element all pick the same axis: its formulas alone, with the
    # zero component left out of the sums (the values are those of the general case).
    if e0.all():  # x = (0, -z2, z1) / norm
        nx = np.sqrt(z2 * z2 + z1 * z1)
        x0[...] = 0.0
        np.divide(-z2, nx, out=x1)
        np.divide(z1, nx, out=x2)
        np.subtract(z1 * x2, z2 * x1, out=R[0, 1])
        np.multiply(-z0, x2, out=R[1, 1])
        np.multiply(z0, x1, out=R[2, 1])
    elif e1.all():  # x = (z2, 0, -z0) / norm
        nx = np.sqrt(z2 * z2 + z0 * z0)
        np.divide(z2, nx, out=x0)
        x1[...] = 0.0
        np.divide(-z0, nx, out=x2)
        np.multiply(z1, x2, out=R[0, 1])
        np.subtract(z2 * x0, z0 * x2, out=R[1, 1])
        np.multiply(-z1, x0, out=R[2, 1])
    elif e2.all():  # x = (-z1, z0, 0) / norm
        nx = np.sqrt(z1 * z1 + z0 * z0)
        np.divide(-z1, nx, out=x0)
        np.divide(z0, nx, out=x1)
        x2[...] = 0.0
        np.multiply(-z2, x1, out=R[0, 1])
        np.multiply(z2, x0, out=R[1, 1])
        np.subtract(z0 * x1, z1 * x0, out=R[2, 1])
    else:
        c0 = np.where(e1, z2, np.where(e2, -z1, 0.0))
        c1 = np.where(e0, -z2, np.where(e2, z0, 0.0))
        c2 = np.where(e0, z1, np.where(e1, -z0, 0.0))
        nx = np.sqrt(c0 * c0 + c1 * c1 + c2 * c2)
        for c, out in ((c0, x0), (c1, x1), (c2, x2)):
            np.divide(c, nx, out=out)
        # Written into the rows of R (stacking (3, M) columns costs more than the arithmetic).
        np.subtract(z1 * x2, z2 * x1, out=R[0, 1])
        np.subtract(z2 * x0, z0 * x2, out=R[1, 1])
        np.subtract(z0 * x1, z1 * x0, out=R[2, 1])
    R[:, 2] = z
    return R


def cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross products of (3, M) vectors, written out (``np.cross(..., axis=0)`` moves axes and is slow)."""
    return np.stack([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def qr_lstsq(J, d: np.ndarray, rank_rtol: float = 1e-12):
    """Least-squares step ``p`` minimising ``|J p + d|`` for every set, by QR.

    Parameters
    ----------
    J : sequence of k arrays (m, M), or (k, m, M): the Jacobian, column j in ``J[j]``.
    d : (m, M) residuals.
    rank_rtol : a column whose remaining norm is below ``rank_rtol`` times its
        original norm (or exactly zero) marks the set rank deficient.

    Returns
    -------
    p : (k, M) step (zero for rank-deficient sets).
    T : (k, k, M) upper-triangular factor, ``J = Q T``.
    ok : (M,) bool, False where J is rank deficient.
    """
    k = len(J)
    A = list(J)
    b = -d
    M = d.shape[-1]
    T = np.zeros((k, k, M))
    qtb = np.zeros((k, M))
    ok = np.ones(M, dtype=bool)
    for j in range(k):
        rjj = np.sqrt(_colsum(A[j], A[j]))
        orig = rjj if j == 0 else np.sqrt(_colsum(J[j], J[j]))
        bad = (rjj <= rank_rtol * orig) | (rjj == 0.0)
        if bad.any():
            ok &= ~bad
            rjj = np.where(bad, 1.0, rjj)
        T[j, j] = rjj
        q = A[j] / rjj
        for col in range(j + 1, k):
            t = _colsum(q, A[col])
            T[j, col] = t
            A[col] = A[col] - t * q
        t = _colsum(q, b)
        qtb[j] = t
        b = b - t * q
    p = back_substitute(T, qtb)
    p[:, ~ok] = 0.0
    return p, T, ok


def cholesky_lstsq(N: np.ndarray, g: np.ndarray, rank_rtol: float = 1e-7):
    """Least-squares step from the normal equations ``N p = -g`` (``N = J^T J``, ``g = J^T d``).

    For fits whose normal matrix has a closed form far cheaper than ``J``
    itself (the 3D circle): Cholesky ``N = T^T T`` vectorised over the sets.
    ``T`` equals the triangular factor of :func:`qr_lstsq` (both have a
    positive diagonal), so the covariance is the same.  The Gauss-Newton fixed
    point, and so the fitted element, does not depend on how the step is
    solved; only rank deficiency is detected more coarsely, at ``rank_rtol``
    (default 1e-7, the square root of the precision the normal equations keep).

    Parameters
    ----------
    N : (k, k, M) symmetric positive semi-definite.
    g : (k, M).

    Returns
    -------
    p : (k, M) step (zero for rank-deficient sets), T : (k, k, M), ok : (M,) bool.
    """
    k = N.shape[0]
    M = N.shape[-1]
    L = np.zeros((k, k, M))
    ok = np.ones(M, dtype=bool)
    # Element by element on (M,) rows: np.sum over the short (j, M) slices costs more in
    # call overhead and temporaries than the arithmetic.
    for j in range(k):
        s = N[j, j].copy()
        for col in range(j):
            s -= L[j, col] * L[j, col]
        bad = (s <= rank_rtol**2 * N[j, j]) | ~(s > 0.0)
        if bad.any():
            ok &= ~bad
            s = np.where(bad, 1.0, s)
        L[j, j] = np.sqrt(s)
        inv = 1.0 / L[j, j]
        for i in range(j + 1, k):
            acc = N[i, j].copy()
            for col in range(j):
                acc -= L[i, col] * L[j, col]
            L[i, j] = acc * inv
    y = np.empty((k, M))
    for i in range(k):  # forward: L y = -g
        acc = -g[i]
        for col in range(i):
            acc = acc - L[i, col] * y[col]
        y[i] = acc / L[i, i]
    T = np.transpose(L, (1, 0, 2))  # a view: copying it costs more than the solve
    p = back_substitute(T, y)
    p[:, ~ok] = 0.0
    return p, T, ok


def _colsum(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Sum over the first axis of a * b, for (m, M) arrays, without a temporary."""
    a = np.broadcast_to(a, b.shape) if a.shape != b.shape else a
    b = np.broadcast_to(b, a.shape) if b.shape != a.shape else b
    return np.einsum("ij,ij->j", a, b)


def back_substitute(T: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Solve ``T x = y`` for upper-triangular T of shape (k, k, M), y (k, ...M)."""
    k = T.shape[0]
    x = np.zeros_like(y)
    for j in range(k - 1, -1, -1):
        s = y[j].copy()
        for col in range(j + 1, k):
            s -= T[j, col] * x[col]
        x[j] = s / T[j, j]
    return x


def covariance_from_T(
    T: np.ndarray, d: np.ndarray, factor: np.ndarray | None = None
) -> tuple[np.ndarray, int]:
    """Parameter covariance ``s^2 (T^T T)^-1`` with ``s^2 = |d|^2 / (m - k)``.

    Returns the (k, k, M) covariance and the degrees of freedom ``m - k``; with
    zero degrees of freedom the covariance is not estimable and is NaN.  With
    ``factor`` (k, M), element (i, j) is multiplied by ``factor[i] * factor[j]``
    (a change of parameter units, e.g. normalised to metres).
    ``(T^T T)^-1 = U U^T`` with ``U = T^-1`` (upper triangular, by back
    substitution on its upper triangle only), written out element by element:
    einsum's generic loop is slow on (k, k, M).
    """
    k = T.shape[0]
    m = d.shape[0]
    dof = m - k
    M = T.shape[-1]
    if dof > 0:
        s2 = np.sum(d * d, axis=0) / dof
    else:
        s2 = np.full(M, np.nan)
    U = [[None] * k for _ in range(k)]
    tmp = np.empty(M)
    for i in range(k - 1, -1, -1):
        inv = 1.0 / T[i, i]
        U[i][i] = inv
        for j in range(i + 1, k):
            acc = T[i, i + 1] * U[i + 1][j]
            for col in range(i + 2, j + 1):
                acc += np.multiply(T[i, col], U[col][j], out=tmp)
            acc *= inv
            U[i][j] = np.negative(acc, out=acc)
    cov = np.empty((k, k, M))
    if factor is not None:
        s2 = factor * s2  # (k, M): row i carries factor[i] * s2
    for i in range(k):
        for j in range(i, k):
            acc = cov[i, j]
            np.multiply(U[i][j], U[j][j], out=acc)
            for col in range(j + 1, k):
                acc += np.multiply(U[i][col], U[j][col], out=tmp)
            acc *= s2[i] if factor is not None else s2
            if factor is not None:
                acc *= factor[j]
            cov[j, i] = acc
    return cov, dof


@dataclass
class GNOutcome:
    """State and diagnostics after Gauss-Newton (internal)."""

    state: dict
    d: np.ndarray
    T: np.ndarray
    iterations: np.ndarray
    converged: np.ndarray


#: A chord step (see :func:`gauss_newton`) is tried only from a state at most this
#: far (largest component, normalised units) from the state of the factor it
#: reuses: the covariance then comes from a factor within that distance of the
#: solution, a relative change of about that order (1e-8 is far below the
#: statistical precision of any covariance of a few points).
CHORD_REACH = 1e-8


def chord_step(T: np.ndarray, g: np.ndarray) -> np.ndarray:
    """Step ``p`` solving ``T^T T p = -g`` (a Gauss-Newton step with a factor ``T`` kept from before).

    Parameters
    ----------
    T : (k, k, M) upper-triangular factors (``J^T J = T^T T``).
    g : (k, M) gradients ``J^T d`` at the current state.

    Returns
    -------
    (k, M) steps.
    """
    k = T.shape[0]
    y = np.empty_like(g)
    for i in range(k):  # forward: T^T y = -g
        acc = -g[i]
        for j in range(i):
            acc = acc - T[j, i] * y[j]
        y[i] = acc / T[i, i]
    return back_substitute(T, y)


def gauss_newton(
    state: dict,
    X: np.ndarray,
    evaluate: Callable[[dict, np.ndarray], tuple[np.ndarray, list]],
    update: Callable[[dict, np.ndarray], dict],
    *,
    xtol: float,
    max_iter: int,
    alive: Callable[[dict], np.ndarray] | None = None,
    normal: Callable[[dict, np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray]] | None = None,
    residual: Callable[[dict, np.ndarray], np.ndarray] | None = None,
    gradient: Callable[[dict, np.ndarray], tuple[np.ndarray, np.ndarray]] | None = None,
    advance: Callable[[np.ndarray, np.ndarray | None], np.ndarray] | None = None,
) -> GNOutcome:
    """Gauss-Newton iterations vectorised over the set axis.

    ``evaluate(state, X)`` returns the residuals d (m, M) and the Jacobian
    columns (k arrays (m, M)) with respect to local parameters that are zero at
    the current estimate; ``update(state, p)`` returns the state after the step
    p (k, M).  Both see only the sets still iterating (the last axis of every
    state array and of X is the set axis).  A set stops, frozen, when the
    largest step component is at most ``xtol`` (converged), when its Jacobian
    is rank deficient, or when ``alive(state)`` turns False; so a set's result
    does not depend on the other sets in the batch.

    With ``normal`` given, ``normal(state, X)`` returns the residuals d, the
    normal matrix ``J^T J`` (k, k, M) and ``J^T d`` (k, M) instead, and the
    steps are solved by :func:`cholesky_lstsq` (``evaluate`` is then unused).
    With ``residual(state, X)`` (residuals only) as well, the closing
    evaluation is skipped when every set converged: the factor ``T`` of each
    set's last step is kept (its state differs from the final one by at most
    ``xtol``, a relative change of that order in the covariance) and only the
    residuals are computed at the final state.

    With ``gradient(state, X)`` (returning d and ``J^T d``, cheaper than the
    normal matrix) and ``residual`` as well, a set whose last step was at most
    :data:`CHORD_REACH` first tries a *chord step*: the Gauss-Newton step
    solved with the factor of that last step (:func:`chord_step`) instead of a
    new one.  It differs from the full step by a relative amount of the order
    of the last step, so where it is at most ``xtol`` the set has converged
    exactly as with the full step (it is applied, and counts as an iteration);
    otherwise the full step is taken.  For trials about a pattern this replaces
    the last, verifying evaluation of the normal matrix and its factorisation
    by a gradient and two triangular solves.  The fixed point (the fitted
    element) is the same; the kept factor is from a state at most
    ``CHORD_REACH`` from the solution.

    With ``advance(p, cols)`` as well (residuals after the step ``p`` from the
    last ``normal`` or ``gradient`` evaluation, to first order, ``d + J p``, for
    its columns ``cols`` or all of them), a set that converges with a step of at
    most ``CHORD_REACH`` gets its final residuals so, instead of a closing
    evaluation at the final state: the neglected term is of order ``|p|^2 <=
    1e-16`` (normalised units), the rounding of the residuals themselves.
    """

    def step(sub, Xs):
        if normal is None:
            d, J = evaluate(sub, Xs)
            p, T, ok = qr_lstsq(J, d)
        else:
            d, N, g = normal(sub, Xs)
            p, T, ok = cholesky_lstsq(N, g)
        return d, p, T, ok

    state = {key: np.array(v, dtype=float) for key, v in state.items()}
    M = X.shape[-1]
    converged = np.zeros(M, dtype=bool)
    iterations = np.zeros(M, dtype=np.int64)
    idx = np.arange(M)
    keep_T = normal is not None and residual is not None
    chord = keep_T and gradient is not None
    T_last = None
    near = np.zeros(M, dtype=bool)  # chord: the last step was at most CHORD_REACH
    lin = keep_T and advance is not None
    d_fin = None  # lin: final residuals of the sets converged with a step <= CHORD_REACH
    have = np.zeros(M, dtype=bool)
    for _ in range(max_iter):
        if idx.size == 0:
            break
        if chord and near[idx].any():
            idx, d_fin = _chord_iteration(state, X, idx, near, T_last, gradient, update, alive,
                                          xtol, converged, iterations,
                                          advance if lin else None, d_fin, have)
            if idx.size == 0:
                break
        full = idx.size == M  # no gathering while every set iterates
        if full:
            sub, Xs = state, X
        else:
            # A lone set is doubled so that reductions run as for a batch (bitwise equality).
            cols = idx if idx.size > 1 else np.r_[idx, idx]
            sub, Xs = {key: v[..., cols] for key, v in state.items()}, X[..., cols]
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            # Non-finite values mark the set failed (ok False) below; never returned silently.
            d, p, T, ok = step(sub, Xs)
        ok &= np.all(np.isfinite(p), axis=0)
        p[:, ~ok] = 0.0
        new = update(sub, p)
        n_act = idx.size
        ok, p = ok[:n_act], p[:, :n_act]
        tgt = idx[ok]
        if full and ok.all():
            state = new
        else:
            for key, v in new.items():
                state[key][..., tgt] = v[..., :n_act][..., ok]
        iterations[tgt] += 1
        pmax = np.max(np.abs(p), axis=0)
        small = pmax <= xtol
        converged[idx[ok & small]] = True
        if lin:
            fin = np.flatnonzero(ok & small & (pmax <= CHORD_REACH))
            if full and fin.size == M:  # every set at once (4-point circles): no gathering
                d_fin = advance(p, None)
                have[:] = True
            elif fin.size:
                c = fin if fin.size > 1 else np.r_[fin, fin]
                r = advance(p[:, c], c)[:, : fin.size]
                if d_fin is None:
                    d_fin = np.empty(r.shape[:-1] + (M,))
                d_fin[:, idx[fin]] = r
                have[idx[fin]] = True
        if keep_T:
            if T_last is None:
                T_last = np.empty(T.shape[:2] + (M,))
            done = ok if chord else ok & small  # chord: every set's factor may be reused
            if full and done.all():
                T_last = T
            else:
                T_last[..., idx[done]] = T[..., :n_act][..., done]
        keep = ok & ~small
        if chord:
            near[idx] = keep & (pmax <= CHORD_REACH)
        if alive is not None:
            keep &= alive({key: v[..., :n_act] for key, v in new.items()})
        idx = idx[keep]
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        if keep_T and converged.all():
            T, ok = T_last, converged
            if have.all():
                d = d_fin
            elif not have.any():
                d = residual(state, X)
            else:
                d = d_fin
                miss = np.flatnonzero(~have)
                cols = miss if miss.size > 1 else np.r_[miss, miss]
                d[:, miss] = residual({key: v[..., cols] for key, v in state.items()},
                                      X[..., cols])[:, : miss.size]
        else:
            d, _, T, ok = step(state, X)
    converged &= ok & np.all(np.isfinite(d), axis=0)
    return GNOutcome(state=state, d=d, T=T, iterations=iterations, converged=converged)


def _chord_iteration(state, X, idx, near, T_last, gradient, update, alive, xtol, converged, iterations,
                     advance=None, d_fin=None, have=None):
    """One chord step for the active sets ``idx`` that are ``near``; returns the sets still active.

    Sets whose chord step is at most ``xtol`` take it and converge; the others
    (and the sets not near) stay active for a full step in the same iteration.
    When the candidates are at least half of all sets the step is computed for
    all of them (gathering would cost more) and taken only by the candidates.
    With ``advance`` the converging sets' final residuals go into ``d_fin``
    (allocated here when None) where the chord step is at most CHORD_REACH, and
    ``have`` marks them.  Returns (the sets still active, d_fin).
    """
    M = X.shape[-1]
    cand = idx[near[idx]]
    whole = 2 * cand.size >= M
    if whole:
        sub, Xs, Ts = state, X, T_last
    else:
        cols = cand if cand.size > 1 else np.r_[cand, cand]  # a lone set doubled, as for full steps
        sub, Xs, Ts = {key: v[..., cols] for key, v in state.items()}, X[..., cols], T_last[..., cols]
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        _, g = gradient(sub, Xs)
        q = chord_step(Ts, g)
        take = np.all(np.isfinite(q), axis=0) & (np.max(np.abs(q), axis=0) <= xtol)
        if whole:
            mask = np.zeros(M, dtype=bool)
            mask[cand] = True
            take &= mask
        else:
            take = take[: cand.size]
        if take.any():
            new = update(sub, q)
            n_c = take.size
            if alive is not None:
                take &= alive({key: v[..., :n_c] for key, v in new.items()})
    near[cand] = False
    if not take.any():
        return idx, d_fin
    if advance is not None:
        fin = take & (np.max(np.abs(q), axis=0)[: take.size] <= CHORD_REACH)
        if fin.any():
            r = advance(q, None)  # every evaluated column: a gather would cost more
            if d_fin is None:
                d_fin = np.empty(r.shape[:-1] + (M,))
            if whole:
                np.copyto(d_fin, r, where=fin)
            else:
                sel = np.flatnonzero(fin)
                d_fin[:, cand[sel]] = r[:, sel]
            have[cand[fin] if not whole else fin] = True
    if whole:
        for key, v in new.items():
            state[key] = np.where(take, v, state[key])
        tgt = np.flatnonzero(take)
    else:
        tgt = cand[take]
        for key, v in new.items():
            state[key][..., tgt] = v[..., :n_c][..., take]
    iterations[tgt] += 1
    converged[tgt] = True
    gone = np.zeros(M, dtype=bool)
    gone[tgt] = True
    return idx[~gone[idx]], d_fin


def warn_nonconverged(func: str, converged: np.ndarray, max_iter: int) -> None:
    """Report sets that did not converge (never hidden)."""
    bad = int(np.count_nonzero(~converged))
    if bad:
        warnings.warn(
            f"{func}: {bad} of {converged.size} point sets did not converge within "
            f"max_iter={max_iter} Gauss-Newton iterations; see result.converged",
            RuntimeWarning,
            stacklevel=3,
        )
