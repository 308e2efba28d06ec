"""Least-squares orthogonal-distance fits of geometric elements (thesis 4.5).

Lines, planes, circles (in 3D or in a given plane), spheres, cylinders and cones
are fitted to probed points by minimising the sum of squared orthogonal
distances (eq 4.44) with Gauss-Newton steps solved by QR (eq 4.45 and the text
after it), exact analytic Jacobians and a robust start (SVD or an algebraic
fit).  Every ``fit_*`` takes one point set of shape (n, 3) or M sets of shape
(M, n, 3) in metres and returns a frozen result; for M sets every array
attribute gains a leading M axis (scalars become (M,) arrays).  The batched
path is the same code as the single one, so a set's result does not depend on
the other sets.

Conventions
-----------
Parameterisation
    At each iteration the data are moved into a local frame in which the
    current estimate is canonical (axis or normal along z, centre or axis point
    at the origin) and the step is taken in *local parameters* that are zero
    there: offsets ``x0, y0, z0`` (m) and tilts ``a, b`` (rad, the x and y
    components of the perturbed unit normal/axis ``(a, b, 1)/|.|``).  The
    reported ``covariance`` is in these local parameters at the solution, in
    the frame ``frame`` (columns = local x, y, z axes in the input coordinates;
    origin = the reported point/centre), with names ``parameter_names`` and
    units ``parameter_units``.  It is ``s^2 (J^T J)^-1`` with
    ``s^2 = sum(residuals^2) / dof``; with ``dof == 0`` it is NaN (not
    estimable), never silently.
Residuals
    Signed orthogonal distances in metres, positive outside (away from the axis
    or centre, along the normal of a plane).  A line has two residual
    components per point; ``residuals`` holds their length (>= 0).  A 3D
    circle has an in-plane part (``residuals``: distance from the axis of the
    circle minus the radius) and an out-of-plane part (``out_of_plane``: signed
    height above the circle's plane); the fit minimises the sum of both
    squared, i.e. the squared distances to the circle as a curve in space.  A
    circle in a given plane is fitted to the points projected on that plane;
    ``out_of_plane`` then is the signed distance of each point to the given
    plane (not fitted).
Form error
    ``max(residuals) - min(residuals)`` (flatness, roundness, sphericity,
    cylindricity, cone form); for a line, straightness as the diameter of the
    cylinder about the fitted line that holds all points: ``2 max(residuals)``.
Orientation
    A direction, normal or axis has no sign in the data.  It is chosen so that
    its dot product with ``hint`` (keyword of each fit) is positive, or without
    a hint so that its component of largest magnitude is positive.  A cone's
    axis always points from the apex into the opening (radius grows along it).
Convergence
    A set converges when the largest component of its Gauss-Newton step is at
    most ``xtol`` (lengths in units of the set's RMS spread about its centroid,
    angles in radians); it is then frozen.  ``iterations`` counts the steps
    taken; ``converged`` is False when ``max_iter`` was reached or the Jacobian
    became rank deficient, and a ``RuntimeWarning`` says how many sets failed.
    The 3D circle and the warm-started cylinder solve their steps from normal
    equations in closed form and, once a step is below
    :data:`~avcmm_drake.metrology.fitting_core.CHORD_REACH`, try the next one
    with the factor they already have (a chord step, see
    :func:`~avcmm_drake.metrology.fitting_core.gauss_newton`): same fixed
    point, covariance from a factor at most ``CHORD_REACH`` from the solution.
    The 3D circle and the warm-started cylinder also take the residuals of a set
    that converged with a step of at most ``CHORD_REACH`` from its last
    evaluation to first order (``d + J p``: the neglected term is below 1e-16
    of the size, the rounding of the residuals) instead of evaluating them
    once more.
    Circles start from Kasa's centre with the mean distance from it as radius
    (the least-squares radius for that centre), which for probed patterns is
    already at the solution to rounding: nearly every set converges in one step.
Batches and Monte Carlo
    Sets are processed in blocks of ``CHUNK`` (cache-sized); every array has
    the set axis last inside, so each operation is vectorised over the sets.
    Quantities shared by all sets (the given plane of a circle, the identity
    frame of a sphere) are returned as read-only broadcast views.  For trials
    that perturb one nominal pattern pass ``start=`` the nominal fit: all sets
    then start there (for cylinders and cones this replaces the multi-start
    and is about 60 times faster; for 4-point circles the default start is
    already at the solution to rounding, one step confirms it).  A circle can
    be fitted in one given plane for all sets or in one plane per set
    (``normal`` of shape (M, 3)).  Tip compensation is
    :func:`compensate_tip`; constructions and alignments are in
    :mod:`~avcmm_drake.metrology.constructions` and
    :mod:`~avcmm_drake.metrology.alignment`.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace
from typing import Any

import numpy as np

from avcmm_drake.metrology.fitting_core import (
    RANK_RTOL,
    GNOutcome,
    PointSets,
    as_point_sets,
    covariance_from_T,
    frames_from_axis,
    gauss_newton,
    plane_normals,
    principal_axes,
    qr_lstsq,
    spread_values,
    warn_nonconverged,
)

__all__ = [
    "LineFit",
    "PlaneFit",
    "CircleFit",
    "SphereFit",
    "CylinderFit",
    "ConeFit",
    "fit_line",
    "fit_plane",
    "fit_circle",
    "fit_sphere",
    "fit_cylinder",
    "fit_cone",
    "compensate_tip",
]

XTOL = 1e-10
MAX_ITER = 100
SCREEN_ITER = 8  # multi-start screening iterations (cylinder, cone)


# --------------------------------------------------------------------------- results


@dataclass(frozen=True)
class _Fit:
    """Fields common to every fit result (see the module docstring)."""

    residuals: Any
    form_error: Any
    covariance: Any
    parameter_names: tuple
    parameter_units: tuple
    frame: Any
    dof: int
    iterations: Any
    converged: Any


@dataclass(frozen=True)
class LineFit(_Fit):
    """Least-squares line: ``point`` (m, the foot of the centroid) and unit ``direction``.

    ``residuals`` are point-to-line distances (m, >= 0); ``form_error`` is the
    straightness ``2 max(residuals)``.  Covariance parameters
    ``(x0, y0, a, b)``: offset of the point (m) and tilt of the direction (rad)
    along the frame's x and y axes; the frame's z axis is ``direction``.

    Examples
    --------
    >>> import numpy as np
    >>> fit = fit_line([[0, 0, 0], [1, 0, 0], [2, 0, 0]], hint=[1, 0, 0])
    >>> fit.direction.round(12).tolist(), bool(fit.converged)
    ([1.0, 0.0, 0.0], True)
    """

    point: Any
    direction: Any


@dataclass(frozen=True)
class PlaneFit(_Fit):
    """Least-squares plane: ``point`` (m, the foot of the centroid) and unit ``normal``.

    ``residuals`` are signed distances along ``normal`` (m); ``form_error`` is
    the flatness.  Covariance parameters ``(z0, a, b)``: shift along the normal
    (m) and tilts of the normal (rad); the frame's z axis is ``normal``.

    Examples
    --------
    >>> fit = fit_plane([[0, 0, 1], [1, 0, 1], [0, 1, 1], [1, 1, 1]])
    >>> fit.normal.round(12).tolist(), float(fit.point[2])
    ([0.0, 0.0, 1.0], 1.0)
    """

    point: Any
    normal: Any


@dataclass(frozen=True)
class CircleFit(_Fit):
    """Least-squares circle: ``center`` (m), unit plane ``normal``, ``radius`` (m).

    ``residuals`` are in-plane radial deviations (m), ``out_of_plane`` the
    signed heights above the plane (m); ``form_error`` is the roundness.
    Covariance parameters: ``(x0, y0, z0, a, b, radius)`` for a 3D fit,
    ``(x0, y0, radius)`` for a fit in a given plane, offsets along the frame's
    axes (z = ``normal``).

    Examples
    --------
    >>> import numpy as np
    >>> t = np.radians([0, 90, 180, 270])
    >>> pts = np.c_[0.01 * np.cos(t), 0.01 * np.sin(t), np.zeros(4)]
    >>> fit = fit_circle(pts, normal=[0, 0, 1], plane_point=[0, 0, 0])
    >>> round(float(fit.radius), 12), fit.covariance.shape
    (0.01, (3, 3))
    """

    center: Any
    normal: Any
    radius: Any
    out_of_plane: Any


@dataclass(frozen=True)
class SphereFit(_Fit):
    """Least-squares sphere: ``center`` (m) and ``radius`` (m).

    ``form_error`` is the sphericity.  Covariance parameters
    ``(x0, y0, z0, radius)`` along the input axes (``frame`` is the identity).

    Examples
    --------
    >>> pts = [[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1]]
    >>> round(float(fit_sphere(pts).radius), 12)
    1.0
    """

    center: Any
    radius: Any


@dataclass(frozen=True)
class CylinderFit(_Fit):
    """Least-squares cylinder: ``point`` on the ``axis`` (foot of the centroid), ``radius``.

    Lengths in m; ``form_error`` is the cylindricity.  Covariance parameters
    ``(x0, y0, a, b, radius)``; the frame's z axis is ``axis``.

    Examples
    --------
    >>> import numpy as np
    >>> t = np.radians([0, 72, 144, 216, 288, 36])
    >>> pts = np.c_[np.cos(t), np.sin(t), [0, 0, 0, 1, 1, 1]]  # unit radius about z
    >>> round(float(fit_cylinder(pts).radius), 12)
    1.0
    """

    point: Any
    axis: Any
    radius: Any


@dataclass(frozen=True)
class ConeFit(_Fit):
    """Least-squares cone: ``apex`` (m), unit ``axis`` (apex to opening), ``half_angle`` (rad).

    Also ``point`` (foot of the centroid on the axis) and ``radius`` (m, the
    cone's radius there), which are better conditioned than the apex for small
    half-angles.  ``form_error`` is the range of the residuals.  Covariance
    parameters ``(x0, y0, a, b, radius, half_angle)`` at ``point``; the frame's
    z axis is ``axis``.

    Examples
    --------
    >>> import numpy as np
    >>> t = np.radians(np.arange(0, 360, 45))
    >>> h = np.tile([1.0, 2.0], 4)
    >>> pts = np.c_[h * np.cos(t), h * np.sin(t), h]  # 45 deg cone, apex at 0
    >>> fit = fit_cone(pts)
    >>> round(float(np.degrees(fit.half_angle)), 9), bool(np.abs(fit.apex).max() < 1e-12)
    (45.0, True)
    """

    apex: Any
    axis: Any
    half_angle: Any
    point: Any
    radius: Any


# --------------------------------------------------------------------------- helpers


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.sqrt(np.sum(v * v, axis=0))


def _local(X: np.ndarray, p: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Coordinates of X (3, n, M) in the frames (R, p): R^T (X - p)."""
    D = X - p[:, None, :]
    # Written out (einsum's generic loop is several times slower on these strided (3, 3, M)
    # frames) into one output and one scratch row: fresh temporaries of this size cost
    # more in page faults than the arithmetic.
    Y = np.empty_like(D)
    t = np.empty(D.shape[1:])
    for k in range(3):
        yk = Y[k]
        np.multiply(R[0, k], D[0], out=yk)
        yk += np.multiply(R[1, k], D[1], out=t)
        yk += np.multiply(R[2, k], D[2], out=t)
    return Y


def _radial(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """sqrt(x^2 + y^2) of normalised coordinates (of order 1: no overflow to guard against).

    ``np.hypot`` rounds the same to an ulp but is about 8 times slower: it was the
    largest single cost of the 3D circle, cylinder and cone iterations.
    """
    return np.sqrt(x * x + y * y)


def _S(a: np.ndarray) -> np.ndarray:
    """Sum over the points (first axis) of (n, M): ``add.reduce`` skips ``np.sum``'s wrapper."""
    return np.add.reduce(a, axis=0)


def _SP(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Sum over the points of ``a * b`` for (n, M) arrays, without the product's temporary."""
    return np.einsum("ij,ij->j", a, b)


def _apply(R: np.ndarray, v: np.ndarray) -> np.ndarray:
    """R v for frames (3, 3, M) and local vectors (3, M)."""
    return R[:, 0] * v[0] + R[:, 1] * v[1] + R[:, 2] * v[2]


def _tilted_axis(R: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return _unit(_apply(R, np.stack([a, b, np.ones_like(a)])))


def _vector3(name: str, value, func: str) -> np.ndarray:
    v = np.asarray(value, dtype=float)
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise ValueError(f"{func}: {name} must be a finite 3-vector; got {value!r}")
    if name in ("hint", "normal") and not np.any(v):
        raise ValueError(f"{func}: {name} must be a non-zero vector; got {value!r}")
    return v


def _orientation_sign(v: np.ndarray, hint) -> np.ndarray:
    """Sign (M,) that orients the unit vectors v (3, M) by ``hint`` or the largest component."""
    if hint is not None:
        s = np.sign(np.einsum("im,i->m", v, hint))
    else:
        big = np.argmax(np.abs(v), axis=0)
        s = np.sign(v[big, np.arange(v.shape[1])])
    return np.where(s == 0, 1.0, s)


def _flip_frame(R: np.ndarray, sign: np.ndarray) -> np.ndarray:
    """Rotate frames by pi about their x axis where sign < 0 (z and y reverse)."""
    f = np.stack([np.ones_like(sign), sign, sign])  # (3, M) column factors
    return R * f[None, :, :]


def _check_rank(func: str, ps: PointSets, sv: np.ndarray, k: int, what: str, need: str):
    """Raise if the centred points of some set span fewer than k dimensions."""
    bad = sv[k - 1] <= RANK_RTOL * sv[0]
    if bad.any():
        i = int(np.argmax(bad))
        raise ValueError(f"{func}: {ps.name(i)} are {what}; {need}")


def _out(a: np.ndarray, ps: PointSets):
    """Move the set axis (last) to the front, drop padding; drop the axis for a single set."""
    a = np.moveaxis(a, -1, 0)[: ps.size]
    if ps.batched:
        # A quantity shared by all sets (zero stride) stays a broadcast view; a block's
        # arrays are copied once, when the blocks are joined.
        return a if a.strides[0] == 0 or ps.part else np.ascontiguousarray(a)
    a = a[0]
    if a.ndim == 0:
        return a.item()
    return np.ascontiguousarray(a)


def _finish(
    cls,
    func: str,
    ps: PointSets,
    out: GNOutcome,
    names: tuple,
    units: tuple,
    frame: np.ndarray,
    flip: np.ndarray | None,
    flip_signs: tuple | None,
    residuals: np.ndarray,
    form_error: np.ndarray,
    max_iter: int,
    geometry: dict,
):
    """Build the result: covariance in physical units, layout, convergence warning."""
    L = np.array([1.0 if u == "rad" else 0.0 for u in units])
    factor = np.where(L[:, None] > 0, 1.0, ps.scale[None, :])  # (k, M)
    if flip is not None:
        factor = factor * np.where(flip[None, :] < 0, np.array(flip_signs, float)[:, None], 1.0)
    cov, dof = covariance_from_T(out.T, out.d, factor)
    b = ps
    geo = {key: _out(val, b) for key, val in geometry.items()}
    return cls(
        residuals=_out(residuals, b),
        form_error=_out(form_error, b),
        covariance=_out(cov, b),
        parameter_names=names,
        parameter_units=units,
        frame=_out(frame, b),
        dof=dof,
        iterations=_out(out.iterations, b),
        converged=_out(out.converged, b),
        **geo,
    )


def _start_arrays(func: str, start, cls, ps: PointSets, attrs: tuple) -> list | None:
    """Attributes of a warm-start result as (3, M)/(M,) arrays, or None."""
    if start is None:
        return None
    if not isinstance(start, cls):
        raise ValueError(f"{func}: start must be a {cls.__name__}; got {type(start).__name__}")
    M = ps.scale.size  # internal sets (a single set is padded to two)
    vals = []
    for a in attrs:
        v = np.asarray(getattr(start, a), dtype=float)
        single_ndim = 1 if a in ("point", "center", "normal", "direction", "axis", "apex") else 0
        if v.ndim == single_ndim:
            v = np.broadcast_to(v[..., None], v.shape + (M,)) if single_ndim else np.full(M, v)
        elif v.ndim == single_ndim + 1 and v.shape[0] == ps.size:
            v = np.moveaxis(v, 0, -1)
            if M > ps.size:
                v = np.repeat(v, M, axis=-1)
        else:
            raise ValueError(
                f"{func}: start.{a} has shape {v.shape}; expected one set or M={ps.size} sets"
            )
        if not np.all(np.isfinite(v)):
            raise ValueError(f"{func}: start.{a} contains NaN or inf")
        vals.append(np.array(v, dtype=float))
    return vals


def _norm_point(p: np.ndarray, ps: PointSets) -> np.ndarray:
    return (p - ps.centroid) / ps.scale


def _phys_point(p: np.ndarray, ps: PointSets) -> np.ndarray:
    return ps.centroid + p * ps.scale


def _kasa(U: np.ndarray, V: np.ndarray):
    """Algebraic circle through 2D points (n, M): centre (2, M) and radius (M,)."""
    J = np.stack([2.0 * U, 2.0 * V, np.ones_like(U)])
    p, _, ok = qr_lstsq(J, -(U * U + V * V))
    r2 = p[2] + p[0] ** 2 + p[1] ** 2
    return p[:2], np.sqrt(np.maximum(r2, 1e-300)), ok


def _circle_start(U: np.ndarray, V: np.ndarray):
    """Start of a circle fit from 2D points (n, M): Kasa's centre and, for it, the least-squares radius.

    For a given centre the geometric least-squares radius is the mean distance of
    the points from it, in closed form.  Kasa's algebraic radius is biased by about
    (residual)^2 / radius, its centre far less: for probed patterns (4 points on a
    bore, 1 µm noise) the first Gauss-Newton step is then at rounding level instead
    of about 1e-10 of the size, and nearly every set converges in that one step.
    Through 3 points Kasa's circle is exact and so is this start.
    """
    c, _, ok = _kasa(U, V)
    du, dv = U - c[0], V - c[1]
    return c, np.add.reduce(_radial(du, dv), axis=0) / U.shape[0], ok


CHUNK = 16384  # sets per vectorised block: keeps temporaries in cache
MULTISTART_CHUNK = 256  # sets per block when each set carries 34 starts


def _chunked(
    func: str, points, min_points: int, start, xtol: float, max_iter: int, body, chunk=None
):
    """Run ``body(point_sets, start)`` on blocks of at most ``chunk`` sets and join them."""
    if not (np.isfinite(xtol) and xtol > 0):
        raise ValueError(f"{func}: xtol must be a finite number > 0; got {xtol!r}")
    if isinstance(max_iter, bool) or not isinstance(max_iter, (int, np.integer)) or max_iter < 1:
        raise ValueError(f"{func}: max_iter must be an integer >= 1; got {max_iter!r}")
    chunk = CHUNK if chunk is None else chunk
    try:
        arr = np.asarray(points, dtype=float)
    except (TypeError, ValueError) as e:
        raise ValueError(f"{func}: points must be numbers, an array (n, 3) in metres; {e}") from None
    if arr.ndim != 3 or arr.shape[0] <= chunk:
        res = body(as_point_sets(func, arr, min_points), start)
        warn_nonconverged(func, np.atleast_1d(res.converged), max_iter)
        return res
    M = arr.shape[0]
    batched_start = start is not None and np.ndim(getattr(start, "converged", None)) == 1
    if batched_start and np.shape(start.converged)[0] != M:
        raise ValueError(
            f"{func}: start holds {np.shape(start.converged)[0]} sets; expected one set or M={M}"
        )
    parts = []
    for i in range(0, M, chunk):
        sl = slice(i, i + chunk)
        st = _slice_result(start, sl) if batched_start else start
        parts.append(body(as_point_sets(func, arr[sl], min_points, offset=i, part=True), st))
    res = _concat_results(parts)
    warn_nonconverged(func, res.converged, max_iter)
    return res


def _slice_result(res, sl: slice):
    """The sets ``sl`` of a batched result."""
    return replace(
        res,
        **{
            f.name: getattr(res, f.name)[sl]
            for f in fields(res)
            if isinstance(getattr(res, f.name), np.ndarray)
        },
    )


def _concat_results(parts: list):
    """Join batched results of consecutive blocks of sets."""
    first = parts[0]
    M = sum(len(p.converged) for p in parts)

    def join(name):
        arrs = [getattr(p, name) for p in parts]
        a0 = arrs[0]
        if all(a.strides[0] == 0 and np.array_equal(a[0], a0[0]) for a in arrs):
            return np.broadcast_to(a0[0], (M,) + a0.shape[1:])  # shared by all sets
        return np.concatenate(arrs)

    return replace(
        first,
        **{
            f.name: join(f.name)
            for f in fields(first)
            if isinstance(getattr(first, f.name), np.ndarray)
        },
    )


# --------------------------------------------------------------------------- line


def fit_line(
    points, *, hint=None, start: LineFit | None = None, xtol: float = XTOL, max_iter: int = MAX_ITER
) -> LineFit:
    """Least-squares line in 3D (orthogonal distances).

    Parameters
    ----------
    points : array_like, (n, 3) or (M, n, 3), m
        At least 2 distinct points per set.
    hint : array_like (3,), optional
        The direction is oriented to have a positive dot product with it.
    start : LineFit, optional
        Warm start (one set, applied to all, or M sets).
    xtol, max_iter : convergence control (module docstring).

    Returns
    -------
    LineFit

    Raises
    ------
    ValueError
        Bad shape, fewer than 2 points, NaN/inf, all points coincident.
    """
    func = "fit_line"
    hint = None if hint is None else _vector3("hint", hint, func)

    def body(ps, start):
        X = ps.X
        M = ps.scale.size
        st = _start_arrays(func, start, LineFit, ps, ("point", "direction"))
        if st is None:
            _, axes = principal_axes(X)
            state = {"p": np.zeros((3, M)), "R": frames_from_axis(axes[:, 0])}
        else:
            state = {"p": _norm_point(st[0], ps), "R": frames_from_axis(_unit(st[1]))}
        n = X.shape[1]

        def evaluate(s, X):
            Y = _local(X, s["p"], s["R"])
            d = np.concatenate([Y[0], Y[1]])
            z, o = np.zeros_like(Y[0]), np.ones_like(Y[0])
            J = [
                np.concatenate([-o, z]),
                np.concatenate([z, -o]),
                np.concatenate([-Y[2], z]),
                np.concatenate([z, -Y[2]]),
            ]
            return d, J

        def update(s, p):
            R = s["R"]
            pt = s["p"] + _apply(R, np.stack([p[0], p[1], np.zeros_like(p[0])]))
            u = _tilted_axis(R, p[2], p[3])
            pt = pt - np.sum(pt * u, axis=0) * u  # foot of the centroid (the origin)
            return {"p": pt, "R": frames_from_axis(u)}

        out = gauss_newton(state, X, evaluate, update, xtol=xtol, max_iter=max_iter)
        R = out.state["R"]
        sign = _orientation_sign(R[:, 2], hint)
        R = _flip_frame(R, sign)
        dist = np.hypot(out.d[:n], out.d[n:]) * ps.scale
        return _finish(
            LineFit,
            func,
            ps,
            out,
            ("x0", "y0", "a", "b"),
            ("m", "m", "rad", "rad"),
            R,
            sign,
            (1, -1, -1, 1),
            dist,
            2.0 * dist.max(axis=0),
            max_iter,
            {"point": _phys_point(out.state["p"], ps), "direction": R[:, 2]},
        )

    return _chunked(func, points, 2, start, xtol, max_iter, body)


# --------------------------------------------------------------------------- plane


def fit_plane(
    points,
    *,
    hint=None,
    start: PlaneFit | None = None,
    xtol: float = XTOL,
    max_iter: int = MAX_ITER,
) -> PlaneFit:
    """Least-squares plane (orthogonal distances).

    Parameters
    ----------
    points : array_like, (n, 3) or (M, n, 3), m
        At least 3 non-collinear points per set.
    hint : array_like (3,), optional
        The normal is oriented to have a positive dot product with it (pass
        the outward surface normal to use :func:`compensate_tip`).
    start : PlaneFit, optional
        Warm start (one set, applied to all, or M sets).
    xtol, max_iter : convergence control (module docstring).

    Returns
    -------
    PlaneFit

    Raises
    ------
    ValueError
        Bad shape, fewer than 3 points, NaN/inf, coincident or collinear points.
    """
    func = "fit_plane"
    hint = None if hint is None else _vector3("hint", hint, func)

    def body(ps, start):
        X = ps.X
        M = ps.scale.size
        sv, axes = principal_axes(X)
        _check_rank(func, ps, sv, 2, "collinear", "a plane needs 3 non-collinear points")
        st = _start_arrays(func, start, PlaneFit, ps, ("point", "normal"))
        if st is None:
            state = {"p": np.zeros((3, M)), "R": frames_from_axis(axes[:, 2])}
        else:
            state = {"p": _norm_point(st[0], ps), "R": frames_from_axis(_unit(st[1]))}

        def evaluate(s, X):
            Y = _local(X, s["p"], s["R"])
            return Y[2], [-np.ones_like(Y[2]), Y[0], Y[1]]

        def update(s, p):
            R = s["R"]
            pt = s["p"] + R[:, 2] * p[0]
            u = _tilted_axis(R, p[1], p[2])
            pt = np.sum(pt * u, axis=0) * u
            return {"p": pt, "R": frames_from_axis(u)}

        out = gauss_newton(state, X, evaluate, update, xtol=xtol, max_iter=max_iter)
        sign = _orientation_sign(out.state["R"][:, 2], hint)
        R = _flip_frame(out.state["R"], sign)
        res = out.d * ps.scale * sign
        return _finish(
            PlaneFit,
            func,
            ps,
            out,
            ("z0", "a", "b"),
            ("m", "rad", "rad"),
            R,
            sign,
            (-1, -1, 1),
            res,
            res.max(axis=0) - res.min(axis=0),
            max_iter,
            {"point": _phys_point(out.state["p"], ps), "normal": R[:, 2]},
        )

    return _chunked(func, points, 3, start, xtol, max_iter, body)


# --------------------------------------------------------------------------- circle


def fit_circle(
    points,
    *,
    normal=None,
    plane_point=None,
    hint=None,
    start: CircleFit | None = None,
    xtol: float = XTOL,
    max_iter: int = MAX_ITER,
) -> CircleFit:
    """Least-squares circle in 3D, or in a given plane.

    Parameters
    ----------
    points : array_like, (n, 3) or (M, n, 3), m
        At least 3 non-collinear points per set.
    normal, plane_point : array_like (3,) or (M, 3), optional
        Give both to fit in the plane through ``plane_point`` (m) with normal
        ``normal`` (any length): the points are projected on it and a 2D circle
        (3 parameters) is fitted; ``normal`` of the result is the unit normal
        (oriented by ``hint`` if given, else as passed).  With (M, 3) each
        point set has its own plane (e.g. a part frame aligned per Monte Carlo
        trial).  Without them the plane is estimated too (6 parameters,
        in-plane and out-of-plane residuals, see the module docstring).
    hint : array_like (3,), optional
        Orientation of the normal of a 3D fit.
    start : CircleFit, optional
        Warm start (one set, applied to all, or M sets); for Monte Carlo
        trials that perturb one pattern, pass the fit of the nominal pattern.
    xtol, max_iter : convergence control (module docstring).

    Returns
    -------
    CircleFit

    Raises
    ------
    ValueError
        Bad shape, fewer than 3 points, NaN/inf, coincident or collinear points
        (collinear after projection for a given plane), only one of
        ``normal``/``plane_point``.
    """
    func = "fit_circle"
    if (normal is None) != (plane_point is None):
        raise ValueError(
            f"{func}: give both normal and plane_point for a circle in a given plane, or neither; "
            f"got normal={normal!r}, plane_point={plane_point!r}"
        )
    hint = None if hint is None else _vector3("hint", hint, func)

    if normal is not None:
        nrm_all = _plane_arg("normal", normal, points, func)
        if np.any(np.linalg.norm(nrm_all, axis=-1) == 0):
            raise ValueError(f"{func}: normal must be a non-zero vector; got {normal!r}")
        nrm_all = nrm_all / np.linalg.norm(nrm_all, axis=-1, keepdims=True)
        q_all = _plane_arg("plane_point", plane_point, points, func)

    def body(ps, start):
        if normal is not None:
            return _fit_circle_in_plane(
                func,
                ps,
                _per_set(nrm_all, ps),
                _per_set(q_all, ps),
                hint,
                start,
                xtol,
                max_iter,
            )
        return _fit_circle_3d(func, ps, hint, start, xtol, max_iter)

    return _chunked(func, points, 3, start, xtol, max_iter, body)


def _plane_arg(name: str, value, points, func: str) -> np.ndarray:
    """A given-plane argument: one finite 3-vector, or one per point set (M, 3)."""
    v = np.asarray(value, dtype=float)
    pts_shape = np.shape(points)
    if v.shape == (3,) or (len(pts_shape) == 3 and v.shape == (pts_shape[0], 3)):
        if not np.all(np.isfinite(v)):
            raise ValueError(f"{func}: {name} contains NaN or inf")
        return v
    raise ValueError(
        f"{func}: {name} must have shape (3,) or (M, 3) with M the number of point sets; "
        f"got shape {v.shape}"
    )


def _per_set(v: np.ndarray, ps: PointSets) -> np.ndarray:
    """A (3,) argument as is, or the rows of an (M, 3) argument for this block, as (3, M)."""
    if v.ndim == 1:
        return v
    rows = v[ps.offset : ps.offset + ps.size].T
    return np.repeat(rows, ps.scale.size // ps.size, axis=1) if ps.scale.size > ps.size else rows


def _fit_circle_in_plane(func, ps, nv, q, hint, start, xtol, max_iter):
    """Circle in given planes: nv, q are (3,) (one plane for all sets) or (3, M)."""
    M = ps.scale.size
    shared = nv.ndim == 1
    if shared:
        if hint is not None and nv @ hint < 0:
            nv = -nv
        R1 = np.broadcast_to(frames_from_axis(nv[:, None]), (3, 3, M))  # one plane frame
        nv = np.broadcast_to(nv[:, None], (3, M))
    else:
        if hint is not None:
            nv = nv * _orientation_sign(nv, hint)
        R1 = frames_from_axis(np.ascontiguousarray(nv))
    q = np.broadcast_to(q[:, None], (3, M)) if q.ndim == 1 else q
    # Plane coordinates of the points about the projected centroid, scaled.
    c3 = ps.centroid
    h_c = np.sum(nv * (c3 - q), axis=0)  # centroid height above the plane
    if shared:
        U = np.einsum("i,inm->nm", R1[:, 0, 0], ps.X)
        V = np.einsum("i,inm->nm", R1[:, 1, 0], ps.X)
        H = np.einsum("i,inm->nm", nv[:, 0], ps.X)
    else:
        U = np.einsum("im,inm->nm", R1[:, 0], ps.X)
        V = np.einsum("im,inm->nm", R1[:, 1], ps.X)
        H = np.einsum("im,inm->nm", nv, ps.X)
    # Collinearity in the plane: 2x2 scatter eigenvalues in closed form.
    suu, svv, suv = np.sum(U * U, 0), np.sum(V * V, 0), np.sum(U * V, 0)
    tr, det = suu + svv, suu * svv - suv * suv
    disc = np.sqrt(np.maximum(tr * tr / 4 - det, 0.0))
    lmax, lmin = tr / 2 + disc, np.maximum(tr / 2 - disc, 0.0)
    bad = np.sqrt(lmin) <= RANK_RTOL * np.sqrt(lmax)
    if bad.any():
        i = int(np.argmax(bad))
        raise ValueError(
            f"{func}: {ps.name(i)} are collinear after projection on the given plane; "
            "a circle needs 3 non-collinear points"
        )
    st = _start_arrays(func, start, CircleFit, ps, ("center", "radius"))
    if st is None:
        c, r, _ = _circle_start(U, V)
    else:
        cn = _norm_point(st[0], ps)
        c = np.stack([np.sum(R1[:, 0] * cn, axis=0), np.sum(R1[:, 1] * cn, axis=0)])
        r = st[1] / ps.scale

    def evaluate(s, X):
        du, dv = X[0] - s["c"][0], X[1] - s["c"][1]
        rho = np.sqrt(du * du + dv * dv)
        return rho - s["r"], [-du / rho, -dv / rho, -np.ones_like(rho)]

    def update(s, p):
        return {"c": s["c"] + p[:2], "r": s["r"] + p[2]}

    out = gauss_newton(
        {"c": c, "r": r}, np.stack([U, V]), evaluate, update, xtol=xtol, max_iter=max_iter
    )
    cu, cv = out.state["c"]
    # Centre in the plane: projected centroid plus the in-plane offset.
    center = (c3 - h_c * nv) + ps.scale * (R1[:, 0] * cu + R1[:, 1] * cv)
    res = out.d * ps.scale
    return _finish(
        CircleFit,
        func,
        ps,
        out,
        ("x0", "y0", "radius"),
        ("m", "m", "m"),
        R1,
        None,
        None,
        res,
        res.max(axis=0) - res.min(axis=0),
        max_iter,
        {
            "center": center,
            "normal": R1[:, 2],
            "radius": out.state["r"] * ps.scale,
            "out_of_plane": H * ps.scale + h_c,
        },
    )


def _fit_circle_3d(func, ps, hint, start, xtol, max_iter):
    X = ps.X
    M = ps.scale.size
    n = X.shape[1]
    nrm, sv = plane_normals(X)
    _check_rank(func, ps, sv, 2, "collinear", "a circle needs 3 non-collinear points")
    st = _start_arrays(func, start, CircleFit, ps, ("center", "normal", "radius"))
    if st is None:
        R = frames_from_axis(nrm)
        U, V = (R[0, k] * X[0] + R[1, k] * X[1] + R[2, k] * X[2] for k in (0, 1))  # in the plane
        c2, r, _ = _circle_start(U, V)
        state = {"c": _apply(R, np.stack([c2[0], c2[1], np.zeros(M)])), "R": R, "r": r}
    else:
        state = {
            "c": _norm_point(st[0], ps),
            "R": frames_from_axis(_unit(st[1])),
            "r": st[2] / ps.scale,
        }

    S, SP = _S, _SP
    last = {}  # the terms of the last evaluation, for advance

    def terms(s, X):
        x, y, z = _local(X, s["c"], s["R"])
        rho = _radial(x, y)
        ux, uy = x / rho, y / rho
        last["t"] = t = (x, y, z, ux, uy, rho - s["r"], z * ux, z * uy)
        return t

    def grad(x, y, z, ux, uy, e, zux, zuy):
        return np.stack([
            -SP(ux, e), -SP(uy, e), -S(z), SP(x, z) - SP(zux, e), SP(y, z) - SP(zuy, e), -S(e)
        ])

    def gradient(s, X):
        return None, grad(*terms(s, X))

    def normal(s, X):
        # Jacobian columns (local x0, y0, z0, a, b, r) over the stacked residuals
        # [rho - r; z]: [-ux; 0], [-uy; 0], [0; -1], [-z ux; x], [-z uy; y], [-1; 0].
        # Their inner products in closed form are far cheaper than forming J (2n rows).
        t = terms(s, X)
        x, y, z, ux, uy, e, zux, zuy = t
        n_pts = np.full(x.shape[1], float(x.shape[0]))
        s_uxuy, s_zuxuy = SP(ux, uy), SP(zux, uy)
        N = np.empty((6, 6, x.shape[1]))
        rows = (
            (SP(ux, ux), s_uxuy, 0.0, SP(zux, ux), s_zuxuy, S(ux)),
            (None, SP(uy, uy), 0.0, s_zuxuy, SP(zuy, uy), S(uy)),
            (None, None, n_pts, -S(x), -S(y), 0.0),
            (None, None, None, SP(zux, zux) + SP(x, x), SP(zux, zuy) + SP(x, y), S(zux)),
            (None, None, None, None, SP(zuy, zuy) + SP(y, y), S(zuy)),
            (None, None, None, None, None, n_pts),
        )
        for i, row in enumerate(rows):
            for j in range(i, 6):
                N[i, j] = N[j, i] = row[j]
        return np.concatenate([e, z]), N, grad(*t)

    def update(s, p):
        R = s["R"]
        c = s["c"] + _apply(R, p[:3])
        u = _tilted_axis(R, p[3], p[4])
        return {
            "c": c,
            "R": frames_from_axis(u),
            "r": s["r"] + p[5],
        }

    def residual(s, X):
        x, y, z = _local(X, s["c"], s["R"])
        return np.concatenate([_radial(x, y) - s["r"], z])

    def advance(p, cols):
        # d + J p from the last evaluation (columns above): in-plane and out-of-plane parts.
        x, y, z, ux, uy, e, zux, zuy = (a if cols is None else a[:, cols] for a in last["t"])
        d_in = e - p[5] - ux * p[0] - uy * p[1] - zux * p[3] - zuy * p[4]
        d_out = z - p[2] + x * p[3] + y * p[4]
        return np.concatenate([d_in, d_out])

    out = gauss_newton(
        state, X, None, update, xtol=xtol, max_iter=max_iter, normal=normal, residual=residual,
        gradient=gradient, advance=advance,
    )
    sign = _orientation_sign(out.state["R"][:, 2], hint)
    R = _flip_frame(out.state["R"], sign)
    res = out.d[:n] * ps.scale
    return _finish(
        CircleFit,
        func,
        ps,
        out,
        ("x0", "y0", "z0", "a", "b", "radius"),
        ("m", "m", "m", "rad", "rad", "m"),
        R,
        sign,
        (1, -1, -1, -1, 1, 1),
        res,
        res.max(axis=0) - res.min(axis=0),
        max_iter,
        {
            "center": _phys_point(out.state["c"], ps),
            "normal": R[:, 2],
            "radius": out.state["r"] * ps.scale,
            "out_of_plane": out.d[n:] * ps.scale * sign,
        },
    )


# --------------------------------------------------------------------------- sphere


def fit_sphere(
    points, *, start: SphereFit | None = None, xtol: float = XTOL, max_iter: int = MAX_ITER
) -> SphereFit:
    """Least-squares sphere (orthogonal distances).

    Parameters
    ----------
    points : array_like, (n, 3) or (M, n, 3), m
        At least 4 points per set, not all in one plane.
    start : SphereFit, optional
        Warm start (one set, applied to all, or M sets).
    xtol, max_iter : convergence control (module docstring).

    Returns
    -------
    SphereFit

    Raises
    ------
    ValueError
        Bad shape, fewer than 4 points, NaN/inf, coincident, collinear or
        coplanar points.
    """
    func = "fit_sphere"

    def body(ps, start):
        X = ps.X
        M = ps.scale.size
        sv, _ = principal_axes(X)
        _check_rank(func, ps, sv, 2, "collinear", "a sphere needs 4 points not in one plane")
        _check_rank(func, ps, sv, 3, "coplanar", "a sphere needs 4 points not in one plane")
        st = _start_arrays(func, start, SphereFit, ps, ("center", "radius"))
        if st is None:
            J = np.concatenate([2.0 * X, np.ones((1,) + X.shape[1:])])
            p, _, _ = qr_lstsq(J, -np.sum(X * X, axis=0))
            c = p[:3]
            r = np.sqrt(np.maximum(p[3] + np.sum(c * c, axis=0), 1e-300))
        else:
            c, r = _norm_point(st[0], ps), st[1] / ps.scale

        def evaluate(s, X):
            D = X - s["c"][:, None, :]
            rho = np.sqrt(np.sum(D * D, axis=0))
            return rho - s["r"], [*(-D / rho), -np.ones_like(rho)]

        def update(s, p):
            return {"c": s["c"] + p[:3], "r": s["r"] + p[3]}

        out = gauss_newton({"c": c, "r": r}, X, evaluate, update, xtol=xtol, max_iter=max_iter)
        res = out.d * ps.scale
        frame = np.broadcast_to(np.eye(3)[:, :, None], (3, 3, M))  # read-only view
        return _finish(
            SphereFit,
            func,
            ps,
            out,
            ("x0", "y0", "z0", "radius"),
            ("m", "m", "m", "m"),
            frame,
            None,
            None,
            res,
            res.max(axis=0) - res.min(axis=0),
            max_iter,
            {"center": _phys_point(out.state["c"], ps), "radius": out.state["r"] * ps.scale},
        )

    return _chunked(func, points, 4, start, xtol, max_iter, body)


# --------------------------------------------------------------------------- cylinder, cone


def _candidate_axes(axes: np.ndarray) -> list[np.ndarray]:
    """Start axes (3, M): the principal directions and tilts between them.

    Unevenly sampled or partial cylinders, and cone patches (whose generator,
    not axis, is a principal direction), have the axis away from the
    principal directions; the candidates sample the three great circles
    through pairs of principal directions every 15 deg.
    """
    cands = [axes[:, j] for j in range(3)]
    for i, j in ((0, 1), (0, 2), (1, 2)):
        for deg in (15, 30, 45, 60, 75):
            t = np.radians(deg)
            for s in (1.0, -1.0):
                cands.append(_unit(np.cos(t) * axes[:, i] + s * np.sin(t) * axes[:, j]))
    return cands


def _cyl_start(X: np.ndarray, ax: np.ndarray) -> dict:
    """Cylinder start for a given axis (3, M): circle fitted algebraically across it."""
    M = X.shape[-1]
    R = frames_from_axis(ax)
    Y = _local(X, np.zeros((3, M)), R)
    c2, r, _ = _kasa(Y[0], Y[1])
    return {"p": _apply(R, np.stack([c2[0], c2[1], np.zeros(M)])), "R": R, "r": r}


def _cone_start(X: np.ndarray, ax: np.ndarray) -> dict:
    """Cone start for a given axis: rho^2 = linear in (centre, h, h^2) by least squares."""
    M = X.shape[-1]
    R = frames_from_axis(ax)
    Y = _local(X, np.zeros((3, M)), R)
    J = np.stack([2 * Y[0], 2 * Y[1], np.ones_like(Y[0]), Y[2], Y[2] ** 2])
    q, _, _ = qr_lstsq(J, -(Y[0] ** 2 + Y[1] ** 2))
    r0 = np.sqrt(np.maximum(q[2] + q[0] ** 2 + q[1] ** 2, 1e-300))
    p0 = _apply(R, np.stack([q[0], q[1], np.zeros(M)]))
    return {"p": p0, "R": R, "r": r0, "alpha": np.arctan(q[3] / (2 * r0))}


def _quadric_axis(X: np.ndarray) -> np.ndarray | None:
    """Axis of the algebraic quadric through the points, or None if n < 9.

    The quadric ``x^T A x + b^T x + c = 0`` of least algebraic residual (last
    right singular vector of the 10-column design matrix) of a cylinder has
    ``A`` with eigenvalues proportional to (1, 1, 0), of a cone (1, 1,
    -tan^2): the axis is the eigenvector of the isolated eigenvalue.
    """
    n = X.shape[1]
    if n < 9:
        return None
    x, y, z = X
    D = np.stack([x * x, y * y, z * z, 2 * x * y, 2 * x * z, 2 * y * z, x, y, z, np.ones_like(x)])
    _, _, vh = np.linalg.svd(np.transpose(D, (2, 1, 0)), full_matrices=False)
    v = vh[:, -1, :]
    A = np.stack(
        [
            np.stack([v[:, 0], v[:, 3], v[:, 4]], -1),
            np.stack([v[:, 3], v[:, 1], v[:, 5]], -1),
            np.stack([v[:, 4], v[:, 5], v[:, 2]], -1),
        ],
        1,
    )
    w, V = np.linalg.eigh(A)
    low = (w[:, 1] - w[:, 0]) >= (w[:, 2] - w[:, 1])
    ax = np.where(low[:, None], V[:, :, 0], V[:, :, 2])
    return np.ascontiguousarray(ax.T)


def _robust_fit(X, axes, start_fn, evaluate, update, valid, xtol, max_iter) -> GNOutcome:
    """Multi-start fit from the candidate axes and the algebraic quadric's axis.

    Phase 1 runs every start for SCREEN_ITER iterations side by side; phase 2
    continues, per set, the two starts with the least sum of squares among the
    valid ones, and the better converged one is kept (:func:`_best_of`).
    """
    M = X.shape[-1]
    cands = _candidate_axes(axes)
    qa = _quadric_axis(X)
    if qa is not None:
        cands.append(qa)
    C = len(cands)
    starts = [start_fn(X, ax) for ax in cands]
    Xc = np.concatenate([X] * C, axis=-1)
    state = {key: np.concatenate([st[key] for st in starts], axis=-1) for key in starts[0]}
    k1 = min(SCREEN_ITER, max_iter)
    o1 = gauss_newton(state, Xc, evaluate, update, xtol=xtol, max_iter=k1, alive=valid)
    ok = (valid(o1.state) & np.all(np.isfinite(o1.d), axis=0)).reshape(C, M)
    rss = np.sum(o1.d * o1.d, axis=0).reshape(C, M)
    order = np.argsort(np.where(ok & np.isfinite(rss), rss, np.inf), axis=0, kind="stable")
    keep = order[: min(2, C)]  # (K, M) candidate indices per set
    cols = (keep * M + np.arange(M)).reshape(-1)  # columns of Xc, K blocks of M
    state2 = {key: v[..., cols] for key, v in o1.state.items()}
    o2 = gauss_newton(
        state2, Xc[..., cols], evaluate, update, xtol=xtol, max_iter=max_iter - k1, alive=valid
    )
    it1 = o1.iterations[cols]

    def part(a, c):
        return a[..., c * M : (c + 1) * M]

    outs = [
        GNOutcome(
            state={key: part(v, c) for key, v in o2.state.items()},
            d=part(o2.d, c),
            T=part(o2.T, c),
            iterations=part(o2.iterations + it1, c),
            # A start converged in phase 1 stays converged (its state is frozen).
            converged=part(o2.converged | o1.converged[cols], c),
        )
        for c in range(keep.shape[0])
    ]
    return _best_of(outs, [valid(x.state) for x in outs])


def _best_of(outs: list[GNOutcome], valid: list[np.ndarray]) -> GNOutcome:
    """Per set, the converged valid candidate with the least sum of squares."""
    rss = np.stack([np.sum(o.d * o.d, axis=0) for o in outs])
    ok = np.stack([o.converged & v for o, v in zip(outs, valid, strict=True)])
    rss = np.where(np.isfinite(rss), rss, np.inf)
    score = np.where(ok, rss, np.inf)
    pick = np.where(ok.any(axis=0), np.argmin(score, axis=0), np.argmin(rss, axis=0))
    M = pick.size

    def sel(arrs):
        A = np.stack(arrs)  # (C, ..., M)
        idx = pick.reshape((1,) * (A.ndim - 1) + (M,))
        return np.take_along_axis(A, idx, axis=0)[0]

    state = {key: sel([o.state[key] for o in outs]) for key in outs[0].state}
    return GNOutcome(
        state=state,
        d=sel([o.d for o in outs]),
        T=sel([o.T for o in outs]),
        iterations=sel([o.iterations for o in outs]),
        converged=sel([o.converged for o in outs]),
    )


def _cyl_evaluate(s, X):
    Y = _local(X, s["p"], s["R"])
    rho = _radial(Y[0], Y[1])
    ux, uy = Y[0] / rho, Y[1] / rho
    J = [-ux, -uy, -ux * Y[2], -uy * Y[2], -np.ones_like(rho)]
    return rho - s["r"], J


class _CylinderRows:
    """Evaluations of the warm-started cylinder (normal equations, gradient, residuals) in reused rows.

    One object per block of sets.  Each evaluation writes the unit radial
    directions ux, uy of the points (over their local coordinates x, y), the
    axial coordinates z, the residuals e and z ux, z uy into ``rows`` (7, n, M)
    in place (the last row is scratch) instead of some 25 fresh temporaries of
    that size (1.5 MB each for 12 points and 16384 sets: allocating and
    faulting them in costs as much as the arithmetic).  Only the first ``Ms``
    columns are used when fewer sets are evaluated.  The rows of the last
    evaluation stay until the next one: :meth:`advance` reads them.  Jacobian
    columns (x0, y0, a, b, r) as in :func:`_cyl_evaluate`: -ux, -uy, -z ux,
    -z uy, -1.
    """

    def __init__(self, n: int, M: int):
        self.rows = np.empty((7, n, M))

    def _terms(self, s, X, full=True):
        """Fill the rows for the sets of X (3, n, Ms) at state s; returns their views."""
        Ms = X.shape[-1]
        rows = self.rows[..., :Ms]
        ux, uy, z, e, zux, zuy, t = rows
        R, p = s["R"], s["p"]
        q = R[0] * p[0] + R[1] * p[1] + R[2] * p[2]  # R^T p (3, Ms): Y = R^T X - R^T p
        for k, out in enumerate((ux, uy, z) if full else (ux, uy)):  # x, y, z first
            np.multiply(X[0], R[0, k], out=out)
            out += np.multiply(X[1], R[1, k], out=t)
            out += np.multiply(X[2], R[2, k], out=t)
            out -= q[k]
        # rho = sqrt(x^2 + y^2) of normalised coordinates (order 1: no overflow to guard
        # against; np.hypot rounds the same to an ulp and is about 8 times slower).
        np.multiply(ux, ux, out=e)
        e += np.multiply(uy, uy, out=t)
        np.sqrt(e, out=e)
        if full:
            ux /= e
            uy /= e
            np.multiply(z, ux, out=zux)
            np.multiply(z, uy, out=zuy)
        e -= s["r"]
        return rows

    def residual(self, s, X):
        """Residuals (n, Ms) at state s (a new array)."""
        return self._terms(s, X, full=False)[3].copy()

    def gradient(self, s, X):
        """Residuals (a view of the rows) and J^T d (5, Ms)."""
        ux, uy, _, e, zux, zuy, _ = self._terms(s, X)
        return e, -np.stack([_SP(ux, e), _SP(uy, e), _SP(zux, e), _SP(zuy, e), _S(e)])

    def normal(self, s, X):
        """Residuals (a view of the rows), J^T J (5, 5, Ms) and J^T d (5, Ms), in closed form.

        The inner products of the columns ux, uy, z ux, z uy, 1 are 13 sums over the
        points (sum z ux uy once for both places), far cheaper than factorising J itself.
        """
        e, g = self.gradient(s, X)
        ux, uy, _, _, zux, zuy, _ = self.rows[..., : X.shape[-1]]
        cols = (ux, uy, zux, zuy)
        N = np.empty((5, 5, X.shape[-1]))
        for i, a in enumerate(cols):
            for j in range(i, 4):
                if (i, j) == (1, 2):
                    N[1, 2] = N[2, 1] = N[0, 3]  # sum uy z ux = sum ux z uy
                else:
                    N[i, j] = N[j, i] = _SP(a, cols[j])
            N[i, 4] = N[4, i] = _S(a)
        N[4, 4] = float(X.shape[1])
        return e, N, g

    def advance(self, p, cols=None):
        """Residuals after the step p from the last evaluation, to first order: d + J p.

        ``cols`` selects columns of the last evaluation (None: all of them); p is
        (5, len(cols)).  The second-order term is of order |p|^2 (normalised units):
        gauss_newton uses this only for steps of at most CHORD_REACH (1e-8), where
        it is at most 1e-16, at the rounding of the residuals themselves.
        """
        Ms = p.shape[-1]
        rows = self.rows[..., :Ms] if cols is None else self.rows[..., cols]
        ux, uy, _, e, zux, zuy, t = rows
        d = e - p[4]
        for a, pk in ((ux, p[0]), (uy, p[1]), (zux, p[2]), (zuy, p[3])):
            d -= np.multiply(a, pk, out=t)
        return d


def _cyl_normal(s, X):
    """:meth:`_CylinderRows.normal` in rows of its own (tests and one-off calls)."""
    return _CylinderRows(X.shape[1], X.shape[-1]).normal(s, X)


def _cyl_gradient(s, X):
    return _CylinderRows(X.shape[1], X.shape[-1]).gradient(s, X)


def _cyl_residual(s, X):
    return _CylinderRows(X.shape[1], X.shape[-1]).residual(s, X)


def _cyl_valid(s):
    """Finite radius between 0 and 1e4 times the data spread (beyond: a plane, not a start)."""
    return np.isfinite(s["r"]) & (s["r"] > 0) & (s["r"] < 1e4)


def _cone_valid(s):
    """Cylinder conditions and a half-angle strictly inside (0, 90 deg) in magnitude."""
    a = np.abs(s["alpha"])
    return _cyl_valid(s) & (a > 1e-9) & (a < np.pi / 2 - 1e-9)


def _cyl_update(s, p):
    R = s["R"]
    rx, ry = R[:, 0], R[:, 1]
    pt = s["p"] + (rx * p[0] + ry * p[1])
    u = rx * p[2]
    u += ry * p[3]
    u += R[:, 2]
    u /= np.sqrt(u[0] * u[0] + u[1] * u[1] + u[2] * u[2])
    pt -= (pt[0] * u[0] + pt[1] * u[1] + pt[2] * u[2]) * u  # the axis point nearest the centroid
    return {
        "p": pt,
        "R": frames_from_axis(u),
        "r": s["r"] + p[4],
    }


def fit_cylinder(
    points,
    *,
    hint=None,
    start: CylinderFit | None = None,
    xtol: float = XTOL,
    max_iter: int = MAX_ITER,
) -> CylinderFit:
    """Least-squares cylinder (orthogonal distances).

    Without ``start`` the fit is multi-started from 33 axes (the principal
    directions of the points and tilts between them) and, with 9 or more
    points, the axis of the algebraic quadric through them, each with a circle
    fitted algebraically across it; after 8 screening iterations the two best
    starts of each set continue and the converged solution with the least sum
    of squares is kept.  For Monte Carlo trials of one pattern pass the fit of
    the nominal pattern as ``start`` (about 60 times faster).  On short arcs
    (about 20 deg) sampled by few points (<= 10) the data hardly determine the
    element: fits may stop unconverged (reported) or, rarely, in a local
    minimum; more points or a ``start`` near the nominal element help.

    Parameters
    ----------
    points : array_like, (n, 3) or (M, n, 3), m
        At least 5 points per set, not collinear.
    hint : array_like (3,), optional
        The axis is oriented to have a positive dot product with it.
    start : CylinderFit, optional
        Warm start (one set, applied to all, or M sets).
    xtol, max_iter : convergence control (module docstring).

    Returns
    -------
    CylinderFit

    Raises
    ------
    ValueError
        Bad shape, fewer than 5 points, NaN/inf, coincident or collinear points.
    """
    func = "fit_cylinder"
    hint = None if hint is None else _vector3("hint", hint, func)

    def body(ps, start):
        X = ps.X
        if start is None:
            sv, axes = principal_axes(X)  # the multi-start's axes
        else:
            sv = spread_values(X)  # the rank test alone
        _check_rank(func, ps, sv, 2, "collinear", "a cylinder needs points off one line")
        st = _start_arrays(func, start, CylinderFit, ps, ("point", "axis", "radius"))
        if st is not None:
            state = {
                "p": _norm_point(st[0], ps),
                "R": frames_from_axis(_unit(st[1])),
                "r": st[2] / ps.scale,
            }
            rows = _CylinderRows(X.shape[1], X.shape[-1])
            out = gauss_newton(
                state, X, None, _cyl_update, xtol=xtol, max_iter=max_iter, normal=rows.normal,
                residual=rows.residual, gradient=rows.gradient, advance=rows.advance,
            )
            if np.shares_memory(out.d, rows.rows):  # residuals of the closing evaluation
                out.d = out.d.copy()
        else:
            out = _robust_fit(
                X, axes, _cyl_start, _cyl_evaluate, _cyl_update, _cyl_valid, xtol, max_iter
            )
        sign = _orientation_sign(out.state["R"][:, 2], hint)
        R = _flip_frame(out.state["R"], sign)
        res = out.d * ps.scale
        return _finish(
            CylinderFit,
            func,
            ps,
            out,
            ("x0", "y0", "a", "b", "radius"),
            ("m", "m", "rad", "rad", "m"),
            R,
            sign,
            (1, -1, -1, 1, 1),
            res,
            res.max(axis=0) - res.min(axis=0),
            max_iter,
            {
                "point": _phys_point(out.state["p"], ps),
                "axis": R[:, 2],
                "radius": out.state["r"] * ps.scale,
            },
        )

    return _chunked(
        func,
        points,
        5,
        start,
        xtol,
        max_iter,
        body,
        None if start is not None else MULTISTART_CHUNK,
    )


def _cone_evaluate(s, X):
    Y = _local(X, s["p"], s["R"])
    # np.hypot kept here (not _radial): single and batched fits agree only to rounding
    # (numpy's sums over the points round differently for different numbers of sets),
    # and with _radial's rounding the cone test patterns' slowly converging sets stop
    # one iteration apart; the cone is not on a Monte Carlo hot path.
    rho = np.hypot(Y[0], Y[1])
    ux, uy = Y[0] / rho, Y[1] / rho
    ca, sa = np.cos(s["alpha"]), np.sin(s["alpha"])
    d = rho * ca - Y[2] * sa - s["r"] * ca
    J = [
        -ca * ux,
        -ca * uy,
        -ca * ux * Y[2] - sa * Y[0],
        -ca * uy * Y[2] - sa * Y[1],
        -np.broadcast_to(ca, rho.shape),
        -rho * sa - Y[2] * ca + s["r"] * sa,
    ]
    return d, J


def _cone_update(s, p):
    R = s["R"]
    pt = s["p"] + _apply(R, np.stack([p[0], p[1], np.zeros_like(p[0])]))
    u = _tilted_axis(R, p[2], p[3])
    r = s["r"] + p[4]
    alpha = s["alpha"] + p[5]
    t = -np.sum(pt * u, axis=0)  # move the point to the foot of the centroid
    pt = pt + t * u
    r = r + t * np.tan(alpha)
    return {
        "p": pt,
        "R": frames_from_axis(u),
        "r": r,
        "alpha": alpha,
    }


def fit_cone(
    points, *, start: ConeFit | None = None, xtol: float = XTOL, max_iter: int = MAX_ITER
) -> ConeFit:
    """Least-squares cone (orthogonal distances to one nappe).

    Without ``start`` the fit is multi-started as :func:`fit_cylinder` is,
    each start with an algebraic cone across its axis (``rho^2`` linear in
    the centre, ``h`` and ``h^2``); the converged solution with the least sum
    of squares and a half-angle in (0, 90 deg) is kept.  For Monte Carlo
    trials of one pattern pass the fit of the nominal pattern as ``start``.
    The caveat of :func:`fit_cylinder` on short, sparsely sampled arcs applies
    (in a check of 60 ten-point 20 deg cone patches, one ended in a local minimum).

    Parameters
    ----------
    points : array_like, (n, 3) or (M, n, 3), m
        At least 6 points per set, not collinear and not in one plane.
    start : ConeFit, optional
        Warm start (one set, applied to all, or M sets).
    xtol, max_iter : convergence control (module docstring).

    Returns
    -------
    ConeFit

    Raises
    ------
    ValueError
        Bad shape, fewer than 6 points, NaN/inf, coincident, collinear or coplanar
        points (a plane is the degenerate cone of half-angle 90 deg, its apex at infinity).
    """
    func = "fit_cone"

    def body(ps, start):
        X = ps.X
        sv, axes = principal_axes(X)
        _check_rank(func, ps, sv, 2, "collinear", "a cone needs points off one line")
        _check_rank(func, ps, sv, 3, "coplanar", "a cone needs points not in one plane")
        st = _start_arrays(func, start, ConeFit, ps, ("point", "axis", "radius", "half_angle"))
        if st is not None:
            state = {
                "p": _norm_point(st[0], ps),
                "R": frames_from_axis(_unit(st[1])),
                "r": st[2] / ps.scale,
                "alpha": st[3].copy(),
            }
            out = gauss_newton(state, X, _cone_evaluate, _cone_update, xtol=xtol, max_iter=max_iter)
        else:
            out = _robust_fit(
                X, axes, _cone_start, _cone_evaluate, _cone_update, _cone_valid, xtol, max_iter
            )
        s = out.state
        sign = np.where(s["alpha"] < 0, -1.0, 1.0)
        R = _flip_frame(s["R"], sign)
        alpha = np.abs(s["alpha"])
        axis = R[:, 2]
        point = _phys_point(s["p"], ps)
        radius = s["r"] * ps.scale
        apex = point - radius / np.tan(alpha) * axis
        res = out.d * ps.scale
        return _finish(
            ConeFit,
            func,
            ps,
            out,
            ("x0", "y0", "a", "b", "radius", "half_angle"),
            ("m", "m", "rad", "rad", "m", "rad"),
            R,
            sign,
            (1, -1, -1, 1, 1, -1),
            res,
            res.max(axis=0) - res.min(axis=0),
            max_iter,
            {"apex": apex, "axis": axis, "half_angle": alpha, "point": point, "radius": radius},
        )

    return _chunked(
        func,
        points,
        6,
        start,
        xtol,
        max_iter,
        body,
        None if start is not None else MULTISTART_CHUNK,
    )


# --------------------------------------------------------------------------- tip compensation


def compensate_tip(result, tip_radius: float, side: str | None = None, *, toward_material=None):
    """Surface feature from a feature fitted to stylus tip centres.

    Conventions (the tip centre stays ``tip_radius`` off the surface, on the
    side away from the material):

    - circle, sphere, cylinder: ``side="inner"`` for a hole/bore/inside of a
      ring (material outside the tip): surface radius = tip-centre radius +
      ``tip_radius``; ``side="outer"`` for a boss/shaft/ball (material inside):
      radius - ``tip_radius``.  Centre, axis and normal are unchanged.
    - cone: the surface is offset by ``tip_radius`` along its normals, so the
      half-angle and axis stay; the radius at ``point`` changes by
      ``tip_radius / cos(half_angle)`` (+ inner, - outer) and the apex moves by
      ``tip_radius / sin(half_angle)`` along the axis (- inner, + outer).
    - plane: ``normal`` is taken as the *outward* surface normal (pointing out
      of the material toward the probe; orient it with ``fit_plane(..., hint=)``):
      the surface is the tip-centre plane moved by ``tip_radius`` against the
      normal.  ``toward_material`` (a vector) overrides this; ``side`` must be None.
    - line (e.g. an edge line probed on a face): ``toward_material`` is
      required, a vector whose component normal to the line points into the
      material; the line moves by ``tip_radius`` along that component.

    Residuals, form error, covariance and convergence data are those of the
    fit (the offset is exact for these elements, so they are unchanged).
    Batched results are compensated set by set.

    Parameters
    ----------
    result : LineFit, PlaneFit, CircleFit, SphereFit, CylinderFit or ConeFit
    tip_radius : float
        Effective stylus tip radius in m, >= 0.
    side : {"inner", "outer"} or None
    toward_material : array_like (3,), optional

    Returns
    -------
    Result of the same type describing the surface.

    Raises
    ------
    ValueError
        Negative or non-finite tip radius, a ``side`` missing for a size
        element or given for a plane/line, a missing or parallel
        ``toward_material`` for a line, a compensated radius <= 0.

    Examples
    --------
    >>> import numpy as np
    >>> t = np.radians([0, 90, 180, 270])
    >>> tips = np.c_[0.019 * np.cos(t), 0.019 * np.sin(t), np.zeros(4)]
    >>> bore = fit_circle(tips, normal=[0, 0, 1], plane_point=[0, 0, 0])
    >>> round(float(compensate_tip(bore, 0.001, "inner").radius), 12)
    0.02
    """
    r_tip = float(tip_radius)
    if not np.isfinite(r_tip) or r_tip < 0:
        raise ValueError(
            f"compensate_tip: tip_radius must be finite and >= 0 m; got {tip_radius!r}"
        )
    sized = (CircleFit, SphereFit, CylinderFit, ConeFit)
    if isinstance(result, sized):
        if side not in ("inner", "outer"):
            raise ValueError(
                f"compensate_tip: side must be 'inner' or 'outer' for a {type(result).__name__}; "
                f"got {side!r}"
            )
        if toward_material is not None:
            raise ValueError("compensate_tip: toward_material applies to planes and lines only")
        sgn = 1.0 if side == "inner" else -1.0
        if isinstance(result, ConeFit):
            alpha = np.asarray(result.half_angle)
            radius = np.asarray(result.radius) + sgn * r_tip / np.cos(alpha)
            shift = -sgn * r_tip / np.sin(alpha)
            apex = np.asarray(result.apex) + np.asarray(shift)[..., None] * np.asarray(result.axis)
            _check_positive(radius, "radius at point")
            return replace(result, radius=_like(result.radius, radius), apex=apex)
        radius = np.asarray(result.radius) + sgn * r_tip
        _check_positive(radius, "radius")
        return replace(result, radius=_like(result.radius, radius))
    if not isinstance(result, (PlaneFit, LineFit)):
        raise ValueError(f"compensate_tip: cannot compensate a {type(result).__name__}")
    if side is not None:
        raise ValueError(
            f"compensate_tip: side must be None for a {type(result).__name__} "
            f"(use toward_material); got {side!r}"
        )
    if isinstance(result, PlaneFit):
        nrm = np.asarray(result.normal)
        if toward_material is None:
            move = -nrm
        else:
            w = _vector3("toward_material", toward_material, "compensate_tip")
            dot = np.sum(nrm * w, axis=-1)
            if np.any(dot == 0):
                raise ValueError("compensate_tip: toward_material is parallel to the plane")
            move = np.sign(dot)[..., None] * nrm
        return replace(result, point=np.asarray(result.point) + r_tip * move)
    if toward_material is None:
        raise ValueError("compensate_tip: toward_material is required for a LineFit")
    w = _vector3("toward_material", toward_material, "compensate_tip")
    u = np.asarray(result.direction)
    perp = w - np.sum(u * w, axis=-1)[..., None] * u
    norm = np.linalg.norm(perp, axis=-1)
    if np.any(norm <= 1e-12 * np.linalg.norm(w)):
        raise ValueError("compensate_tip: toward_material is parallel to the line")
    return replace(result, point=np.asarray(result.point) + r_tip * perp / norm[..., None])


def _like(template, value):
    return float(value) if np.ndim(template) == 0 else value


def _check_positive(radius, what):
    if np.any(np.asarray(radius) <= 0):
        raise ValueError(
            f"compensate_tip: compensated {what} is <= 0 (min {np.min(radius)!r} m); "
            "check side and tip_radius"
        )
