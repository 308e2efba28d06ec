"""The 21 parametric geometric errors of a Cartesian CMM and their kinematic chains.

Thesis 4.4.1.1 (eq 4.5-4.35), after Pahk et al. (1998).  Numpy only.

Conventions (the Drake plant follows these)
-------------------------------------------
* Machine coordinates M are fixed to the body that carries the workpiece: the
  base/table for the moving bridge (type a) and the moving horizontal arm (c);
  the moving Y table for the fixed bridge (b) and fixed horizontal arm (d); the
  X-Y cross table for the column CMM (e).  The axis readouts ``(x, y, z)`` are
  the nominal coordinates of the probe-head reference point in M, and the
  nominal tip centre is ``p_MT = (x, y, z) + probe_offset`` with
  ``probe_offset = (X_p, Y_p, Z_p)`` of eq 4.5.
* Kinematic trees (Fig 4.3), listed from the base outwards:

  ================================  ======================  =====================
  ``kinematic_type``                tool side (to probe)    work side (to M)
  ================================  ======================  =====================
  ``moving_bridge`` (a)             Y -> X -> Z             (M = base)
  ``fixed_bridge`` (b)              X -> Z                  Y
  ``fixed_horizontal_arm`` (d)      X -> Z                  Y
  ``moving_horizontal_arm`` (c)     X -> Z -> Y             (M = base)
  ``column`` (e)                    Z                       X -> Y
  ================================  ======================  =====================

* Pose of carriage j in its parent: ``X_nominal(q_j) * E_j`` where
  ``X_nominal(q_j)`` is the pure translation ``s_j q_j e_j`` (``s_j = -1`` for an
  axis on the work side, which moves the workpiece: y for b/d, x and y for e;
  ``s_j = +1`` otherwise) and ``E_j = [R_j | t_j]`` is the error transform of
  that carriage (a point p of the child maps to ``s_j q_j e_j + t_j + R_j p`` in
  the parent).  This reproduces the thesis's ``T_j`` and ``L_j`` of eq 4.6-4.11,
  4.16-4.18, 4.23-4.25 and 4.30-4.32 exactly (``L_j = s_j q_j e_j + t_j``,
  ``T_j ~ R_j``):

  - ``R_j = Rz(ez_j) @ Ry(ey_j) @ Rx(ex_j)`` (exact rotations about the parent's
    fixed x, then y, then z axes; Drake's ``RollPitchYaw(ex_j, ey_j, ez_j)``).
    To first order ``R_j = I + [eps_j]x``, the matrices of eq 4.6-4.8.
  - ``t_j = s_j d_j(j) e_j + sum_{i != j} d_i(j) e_i + squareness``: the
    positional error acts along the direction of travel ``s_j e_j`` (so it is an
    error of the readout q_j; hence ``-delta_y(Y)`` in eq 4.17 and
    ``-delta_x(X)`` in eq 4.30), the straightness errors along the fixed
    directions e_i.  Squareness terms (eq 4.9, 4.11): the X carriage carries
    ``-sxy * x`` in y, the Z carriage ``-sxz * z`` in x and ``-syz * z`` in y
    (q_j is the readout, for every type).
  - Tool side: ``p_B = X_1 X_2 ... X_k probe_offset`` (B = base).  Work side:
    ``X_BM = W_1 ... W_m`` and ``p_MT = X_BM^-1 p_B`` (eq 4.15 and 4.29).
  - In a multibody plant, ``E_j`` is the pose of the carriage body in a frame
    that moves with the prismatic joint (after the joint);
    :func:`carriage_error_poses` with ``placement="before_joint"`` gives the
    equivalent pose for a frame between the parent and the joint.

* The volumetric error is actual minus nominal tip centre in M.  Its first-order
  expansion in the 21 components is :func:`sensitivity`; the thesis's printed
  equations 4.12-4.14, 4.19-4.21, 4.26-4.28 and 4.33-4.35 agree with it term by
  term (transcribed independently in the tests): no printed sign or term
  contradicts its chain.  A consequence of the thesis's L vectors worth knowing:
  the same squareness value enters with opposite signs on different types
  (``dY = -sxy * x`` for a-d, ``+sxy * x`` for e, whose X axis moves the workpiece).

Component names (:data:`COMPONENTS`): ``d<i>_<j>`` is delta_i(j), the
translation error in direction i of the axis-j carriage (m); ``e<i>_<j>`` is
epsilon_i(j), its rotation about i (rad); ``sxy sxz syz`` are the squareness
errors (rad).

Correlation modes of :class:`ParametricErrors`
----------------------------------------------
``independent`` (the thesis, 5.5.4.1): every contact draws every component
from the normal distribution of the tables at its axis position (the draws of a
contact are keyed by its axis readouts, so evaluating contacts one by one or in
a batch gives the same values; two contacts at bit-identical readouts share them).
``per_machine`` (the physical default): each trial draws one realization of
each error function along its axis, a Gaussian process with the tabulated mean
and standard deviation and squared-exponential correlation of length
``correlation_length`` (m), sampled on the table's grid and interpolated like
the tables; one squareness value per trial.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping

import numpy as np

from avcmm_drake.metrology.errors._gp import (
    SeededRealization,
    blocks,
    check_coverage,
    draw_realization,
    interp_weights,
    point_normals,
    se_sqrt,
    validate_grid,
)
from avcmm_drake.metrology.errors.base import ContactBatch

__all__ = [
    "COMPONENTS",
    "KINEMATIC_TYPES",
    "ParametricErrors",
    "ParametricTables",
    "carriage_error_poses",
    "sensitivity",
    "volumetric_error",
]

COMPONENTS: tuple[str, ...] = (
    "dx_x", "dy_x", "dz_x", "dx_y", "dy_y", "dz_y", "dx_z", "dy_z", "dz_z",
    "ex_x", "ey_x", "ez_x", "ex_y", "ey_y", "ez_y", "ex_z", "ey_z", "ez_z",
    "sxy", "sxz", "syz",
)  # fmt: skip
_INDEX = {name: k for k, name in enumerate(COMPONENTS)}
_AXES = ("x", "y", "z")
_AX = {"x": 0, "y": 1, "z": 2}
#: Components that vary along each axis, in table column order.
AXIS_COMPONENTS: dict[str, tuple[str, ...]] = {
    a: tuple(f"d{i}_{a}" for i in _AXES) + tuple(f"e{i}_{a}" for i in _AXES) for a in _AXES
}
SQUARENESS: tuple[str, ...] = ("sxy", "sxz", "syz")
# column indices (into COMPONENTS) of each axis's six components and of the squareness errors
_AXIS_COLS = {a: np.array([_INDEX[n] for n in AXIS_COMPONENTS[a]]) for a in _AXES}
_SQ_COLS = np.array([_INDEX[n] for n in SQUARENESS])
_AXIS_COLS_ALL = np.concatenate([_AXIS_COLS[a] for a in _AXES])  # the 18, axis after axis

# kinematic type -> (tool-side axes base->probe, work-side axes base->M)
_CHAINS: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    "moving_bridge": (("y", "x", "z"), ()),
    "fixed_bridge": (("x", "z"), ("y",)),
    "fixed_horizontal_arm": (("x", "z"), ("y",)),
    "moving_horizontal_arm": (("x", "z", "y"), ()),
    "column": (("z",), ("x", "y")),
}
KINEMATIC_TYPES: tuple[str, ...] = tuple(_CHAINS)

# (carriage axis, component, direction of the translation it multiplies by -q_axis)
_SQUARENESS_TERMS = (("x", "sxy", 1), ("z", "sxz", 0), ("z", "syz", 1))


def _chain(kinematic_type: str):
    if kinematic_type not in _CHAINS:
        raise ValueError(
            f"kinematic_type={kinematic_type!r} is unknown; expected one of {list(_CHAINS)}"
        )
    return _CHAINS[kinematic_type]


def _components_array(components: Mapping[str, object], shape: tuple[int, ...]) -> np.ndarray:
    """Dict of the 21 components -> array (*shape, 21), broadcasting each value."""
    if not isinstance(components, Mapping):
        raise TypeError(f"components must be a mapping of the 21 names; got {type(components)}")
    unknown = sorted(set(components) - set(COMPONENTS))
    if unknown:
        raise ValueError(f"components has unknown names {unknown}; expected names in COMPONENTS")
    missing = [k for k in COMPONENTS if k not in components]
    if missing:
        raise ValueError(f"components is missing {missing}; all 21 COMPONENTS are required")
    out = np.empty(shape + (21,))
    for k, name in enumerate(COMPONENTS):
        v = np.asarray(components[name], dtype=float)
        try:
            out[..., k] = np.broadcast_to(v, shape)
        except ValueError:
            raise ValueError(
                f"components[{name!r}] has shape {v.shape}; expected a scalar or {shape}"
            ) from None
    if not np.all(np.isfinite(out)):
        raise ValueError("components contains NaN or inf")
    return out


def _points(name: str, value) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim < 1 or arr.shape[-1] != 3:
        raise ValueError(f"{name} must have shape (..., 3); got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains NaN or inf")
    return arr


def _rotation_minus_identity(ex, ey, ez) -> np.ndarray:
    """``Rz(ez) Ry(ey) Rx(ex) - I`` without cancellation, shape (..., 3, 3).

    The product written out entry by entry, with ``cos(a) - 1 = -2 sin^2(a/2)`` (no cancellation
    on the diagonal), elementwise over the leading dimensions (no small matrix products).
    """
    ex, ey, ez = np.broadcast_arrays(np.asarray(ex, dtype=float), np.asarray(ey, dtype=float),
                                     np.asarray(ez, dtype=float))
    sa, sb, sc = np.sin(ex), np.sin(ey), np.sin(ez)
    c1a, c1b, c1c = (-2.0 * np.sin(0.5 * v) ** 2 for v in (ex, ey, ez))
    ca, cb, cc = 1.0 + c1a, 1.0 + c1b, 1.0 + c1c
    K = np.empty(ex.shape + (3, 3))
    sbsa, sbca = sb * sa, sb * ca
    K[..., 0, 0] = c1c + c1b + c1c * c1b
    K[..., 0, 1] = cc * sbsa - sc * ca
    K[..., 0, 2] = cc * sbca + sc * sa
    K[..., 1, 0] = sc * cb
    K[..., 1, 1] = sc * sbsa + c1c + c1a + c1c * c1a
    K[..., 1, 2] = sc * sbca - cc * sa
    K[..., 2, 0] = -sb
    K[..., 2, 1] = cb * sa
    K[..., 2, 2] = c1b + c1a + c1b * c1a
    return K


def _error_transform(axis: str, sign: float, c: np.ndarray, q: np.ndarray):
    """(R_j - I, t_j) of carriage ``axis`` from components c (..., 21) and readout q (...)."""
    j = _AX[axis]
    t = np.stack([c[..., _INDEX[f"d{i}_{axis}"]] for i in _AXES], axis=-1)
    t[..., j] *= sign
    for carriage, name, direction in _SQUARENESS_TERMS:
        if carriage == axis:
            t[..., direction] -= c[..., _INDEX[name]] * q
    K = _rotation_minus_identity(*(c[..., _INDEX[f"e{i}_{axis}"]] for i in _AXES))
    return K, t


def carriage_error_poses(
    kinematic_type: str,
    components: Mapping[str, object],
    xyz,
    placement: str = "after_joint",
):
    """Error transforms ``E_j = [R_j | t_j]`` of the three carriages.

    The pose of carriage j in its parent is ``X_nominal(q_j) * E_j`` (see the module
    docstring for the trees, signs and rotation order).  The squareness terms of
    ``t_j`` are proportional to the readout, hence ``xyz``.

    Parameters
    ----------
    kinematic_type : str
        One of :data:`KINEMATIC_TYPES`.
    components : mapping
        The 21 values (m, rad) by name; scalars or arrays broadcastable to ``xyz.shape[:-1]``.
    xyz : array_like, shape (..., 3)
        Axis readouts (m).
    placement : {"after_joint", "before_joint"}
        ``after_joint`` (default) returns ``E_j`` itself, the pose of the carriage in a
        frame that moves with the joint.  ``before_joint`` returns the equivalent
        ``E'_j = X_nominal E_j X_nominal^-1 = [R_j | t_j + (I - R_j) s_j q_j e_j]``
        for a frame between the parent and the joint, so that
        ``E'_j * X_nominal(q_j) == X_nominal(q_j) * E_j``; it depends on q_j.

    Returns
    -------
    dict
        ``{"x": (R, t), "y": (R, t), "z": (R, t)}`` with R of shape (..., 3, 3) and
        t of shape (..., 3), t in metres, expressed in the parent carriage frame.

    Examples
    --------
    >>> c = dict.fromkeys(COMPONENTS, 0.0) | {"dy_y": 1e-6, "sxz": 1e-5}
    >>> E = carriage_error_poses("fixed_bridge", c, [0.1, 0.2, 0.3])
    >>> E["y"][1].tolist()  # the table moves along -y: positional error along -y
    [0.0, -1e-06, 0.0]
    >>> bool(np.isclose(E["z"][1][0], -3e-6))
    True
    """
    if placement not in ("after_joint", "before_joint"):
        raise ValueError(
            f"placement={placement!r} is unknown; expected 'after_joint' or 'before_joint'"
        )
    tool, work = _chain(kinematic_type)
    q = _points("xyz", xyz)
    c = _components_array(components, q.shape[:-1])
    out = {}
    for axis in _AXES:
        sign = -1.0 if axis in work else 1.0
        K, t = _error_transform(axis, sign, c, q[..., _AX[axis]])
        if placement == "before_joint":
            # t + (I - R) s q e = t - K[:, j] s q
            t = t - K[..., :, _AX[axis]] * (sign * q[..., _AX[axis]])[..., None]
        out[axis] = (K + np.eye(3), t)
    return out


def volumetric_error(kinematic_type: str, components: Mapping[str, object], xyz, probe_offset):
    """Actual minus nominal tip centre in M, following the chain exactly.

    Parameters
    ----------
    kinematic_type : str
        One of :data:`KINEMATIC_TYPES`.
    components : mapping
        The 21 values (m, rad), scalars or arrays broadcastable to ``xyz.shape[:-1]``.
    xyz : array_like, shape (..., 3)
        Axis readouts (m).
    probe_offset : array_like, shape (3,) or (..., 3)
        Tip centre minus reference point (X_p, Y_p, Z_p) (m), in the last tool carriage.

    Returns
    -------
    ndarray, shape (..., 3)
        Volumetric error (m).

    Examples
    --------
    >>> c = dict.fromkeys(COMPONENTS, 0.0) | {"ey_x": 1e-5}
    >>> e = volumetric_error("moving_bridge", c, [0.2, 0.1, 0.3], [0.0, 0.0, -0.1])
    >>> np.round(e * 1e6, 6).tolist()  # µm; x: eq 4.12 (Z + Z_p) ey(X); z: second order
    [2.0, 0.0, -1e-05]
    """
    tool, work = _chain(kinematic_type)
    q = _points("xyz", xyz)
    p = np.broadcast_to(_points("probe_offset", probe_offset), q.shape)
    c = _components_array(components, q.shape[:-1])
    # Propagate the nominal point and its deviation separately (no cancellation).
    nominal = np.array(p)
    d = np.zeros(q.shape)
    for axis in reversed(tool):
        K, t = _error_transform(axis, 1.0, c, q[..., _AX[axis]])
        # p_parent = n + t + (I + K)(nominal + d)
        d = t + np.einsum("...ij,...j->...i", K, nominal + d) + d
        nominal[..., _AX[axis]] += q[..., _AX[axis]]
    for axis in work:
        K, t = _error_transform(axis, -1.0, c, q[..., _AX[axis]])
        nominal[..., _AX[axis]] += q[..., _AX[axis]]  # the point in the child: p - s q e
        # p_child = R^T (p_parent - n - t) = (I + K^T)(nominal + d - t)
        r = nominal + d - t
        d = np.einsum("...ji,...j->...i", K, r) + d - t
    return d


def sensitivity(kinematic_type: str, xyz, probe_offset) -> np.ndarray:
    """First-order volumetric error per component: ``error ~= S @ c``.

    The exact derivative of :func:`volumetric_error` at zero error.

    Parameters
    ----------
    kinematic_type : str
        One of :data:`KINEMATIC_TYPES`.
    xyz : array_like, shape (..., 3)
        Axis readouts (m).
    probe_offset : array_like, shape (3,) or (..., 3)
        (X_p, Y_p, Z_p) (m).

    Returns
    -------
    ndarray, shape (..., 3, 21)
        d error / d component, columns in :data:`COMPONENTS` order (m/m for
        translations, m/rad for angles).

    Examples
    --------
    >>> S = sensitivity("moving_bridge", [0.2, 0.1, 0.3], [0.0, 0.0, -0.1])
    >>> S[0, COMPONENTS.index("ey_x")].round(12).tolist()  # lever arm Z + Z_p
    0.2
    """
    tool, work = _chain(kinematic_type)
    q = _points("xyz", xyz)
    p = np.broadcast_to(_points("probe_offset", probe_offset), q.shape)
    S = np.zeros(q.shape[:-1] + (3, 21))

    def add(axis: str, sign: float, r: np.ndarray, factor: float):
        # d(t_j + eps_j x r) / dc, times factor (+1 tool side, -1 work side)
        for i in _AXES:
            # d(t_j)/d delta_i(j) = e_i (times s_j along the carriage's own axis)
            S[..., _AX[i], _INDEX[f"d{i}_{axis}"]] += factor * (sign if i == axis else 1.0)
        # d(eps x r)/d eps_i = e_i x r, written out (np.cross costs ~30 us per call on small
        # inputs): e_x x r = (0, -r_z, r_y), e_y x r = (r_z, 0, -r_x), e_z x r = (-r_y, r_x, 0).
        fr = factor * r
        ex, ey, ez = (_INDEX[f"e{i}_{axis}"] for i in _AXES)
        S[..., 1, ex] -= fr[..., 2]
        S[..., 2, ex] += fr[..., 1]
        S[..., 0, ey] += fr[..., 2]
        S[..., 2, ey] -= fr[..., 0]
        S[..., 0, ez] -= fr[..., 1]
        S[..., 1, ez] += fr[..., 0]
        for carriage, name, direction in _SQUARENESS_TERMS:
            if carriage == axis:
                S[..., direction, _INDEX[name]] -= factor * q[..., _AX[axis]]

    r = np.array(p)
    for axis in reversed(tool):
        add(axis, 1.0, r, 1.0)
        r[..., _AX[axis]] += q[..., _AX[axis]]
    for axis in work:
        r[..., _AX[axis]] += q[..., _AX[axis]]
        add(axis, -1.0, r, -1.0)
    return S


def _sensitivity_basis(kinematic_type: str) -> np.ndarray:
    """(7, 63) matrix B with ``sensitivity(xyz, probe_offset).reshape(-1, 63) == [1, p, q] @ B``.

    :func:`sensitivity` is affine in ``(probe_offset, xyz)``: each entry is a constant, ``±p_j``,
    ``±(p_j + q_j)`` or ``-q_j`` (one lever arm per entry).  Row 0 of B is its value at zero,
    row 1 + k its change for a unit ``p_k`` (k < 3) or ``q_{k-3}``, found by evaluating
    :func:`sensitivity` itself, so there is one implementation of the chain.  The product
    reproduces it exactly: the coefficients are 0 and ±1 and each entry sums at most two
    non-zero terms.
    """
    u = np.vstack([np.zeros(6), np.eye(6)])  # rows: zero, unit p_x..p_z, unit q_x..q_z
    S = sensitivity(kinematic_type, u[:, 3:], u[:, :3]).reshape(7, 63)
    B = np.vstack([S[0], S[1:] - S[0]])
    B.setflags(write=False)
    return B


# --------------------------------------------------------------------------- tables

_FORMAT = "avcmm-parametric-tables"
_UNITS = {"position": "m", "translation": "m", "rotation": "rad"}


@dataclass(frozen=True)
class ParametricTables:
    """Mean and standard deviation of the 21 components against axis position.

    Each of the 18 axis components is tabulated on its own axis grid; the three
    squareness errors are constants.  Values between nodes are interpolated
    linearly (``interpolation="linear"``, exact at the nodes) or taken from the
    nearest node (``"nearest"``, the thesis's "nearest interval" reading).

    Attributes
    ----------
    grid : dict axis -> (m_axis,) strictly increasing positions (m) of the readout.
    mean, std : dict axis -> (m_axis, 6) values of :data:`AXIS_COMPONENTS` [axis]
        (m for d*, rad for e*); ``std >= 0``.
    squareness_mean, squareness_std : (3,) ``sxy sxz syz`` (rad).
    interpolation : ``"linear"`` or ``"nearest"``.
    source : str, free text naming the file or provenance (used in messages).

    Examples
    --------
    >>> g = np.array([0.0, 0.5])
    >>> zeros = {a: np.zeros((2, 6)) for a in "xyz"}
    >>> t = ParametricTables({a: g for a in "xyz"}, zeros, zeros, np.zeros(3), np.zeros(3))
    >>> t.stats(np.array([[0.25, 0.0, 0.5]]))[0].shape
    (1, 21)
    """

    grid: Mapping[str, np.ndarray]
    mean: Mapping[str, np.ndarray]
    std: Mapping[str, np.ndarray]
    squareness_mean: np.ndarray
    squareness_std: np.ndarray
    interpolation: str = "linear"
    source: str = "ParametricTables"

    def __post_init__(self):
        src = self.source
        if self.interpolation not in ("linear", "nearest"):
            raise ValueError(
                f"{src}: interpolation={self.interpolation!r} is unknown; "
                "expected 'linear' or 'nearest'"
            )
        grid, mean, std = {}, {}, {}
        for a in _AXES:
            for name, d in (("grid", self.grid), ("mean", self.mean), ("std", self.std)):
                if a not in d:
                    raise ValueError(f"{src}: {name} has no entry for axis {a!r}")
            g = validate_grid(self.grid[a], f"{src}: grid of axis {a}")
            g.setflags(write=False)
            grid[a] = g
            for name, d, out in (("mean", self.mean, mean), ("std", self.std, std)):
                v = np.array(d[a], dtype=float)
                if v.shape != (g.size, 6):
                    raise ValueError(
                        f"{src}: {name} of axis {a} has shape {v.shape}; expected ({g.size}, 6) "
                        f"(grid nodes x {AXIS_COMPONENTS[a]})"
                    )
                _check_values(v, f"{src}: {name} of axis {a}", AXIS_COMPONENTS[a], name == "std")
                v.setflags(write=False)
                out[a] = v
        set_ = object.__setattr__
        set_(self, "grid", grid)
        set_(self, "mean", mean)
        set_(self, "std", std)
        for name in ("squareness_mean", "squareness_std"):
            v = np.array(getattr(self, name), dtype=float)
            if v.shape != (3,):
                raise ValueError(f"{src}: {name} has shape {v.shape}; expected (3,) (sxy sxz syz)")
            _check_values(v[None], f"{src}: {name}", SQUARENESS, name.endswith("std"))
            v.setflags(write=False)
            set_(self, name, v)
        # mean and std of the three axes side by side, (3, nodes of the longest grid, 12), so the
        # interpolation gathers all axes at once (rows past an axis's grid are never indexed)
        m_max = max(grid[a].size for a in _AXES)
        stack = np.zeros((3, m_max, 12))
        for k, a in enumerate(_AXES):
            stack[k, : grid[a].size, :6] = mean[a]
            stack[k, : grid[a].size, 6:] = std[a]
        stack.setflags(write=False)
        set_(self, "_stack", stack)

    def axis_weights(self, axis: str, q):
        """Interpolation nodes and weights of readout ``q`` (m) on the grid of ``axis``."""
        return interp_weights(
            self.grid[axis], q, f"{self.source}: axis {axis} position", self.interpolation
        )

    def stats(self, xyz) -> tuple[np.ndarray, np.ndarray]:
        """Interpolated mean and standard deviation of the 21 components.

        Parameters
        ----------
        xyz : array_like, shape (..., 3)
            Axis readouts (m).

        Returns
        -------
        mean, std : ndarrays of shape (..., 21), :data:`COMPONENTS` order.

        Raises
        ------
        ValueError
            If a readout is outside the travel tabulated for its axis.
        """
        q = _points("xyz", xyz)
        return self._stats(q, {a: self.axis_weights(a, q[..., _AX[a]]) for a in _AXES})

    def _stats(self, q: np.ndarray, weights) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`stats` of validated readouts ``q`` from their :meth:`axis_weights` (by axis)."""
        mean = np.empty(q.shape[:-1] + (21,))
        std = np.empty_like(mean)
        lead = q.shape[:-1]
        i0, i1 = np.empty(lead + (3,), dtype=np.intp), np.empty(lead + (3,), dtype=np.intp)
        w = np.empty(lead + (3,))
        for k, a in enumerate(_AXES):  # (..., 3) per axis, filled in place (np.stack is slow on a few)
            i0[..., k], i1[..., k], w[..., k] = weights[a]
        axis = np.arange(3)
        w = w[..., None]
        v = (1 - w) * self._stack[axis, i0] + w * self._stack[axis, i1]  # (..., 3, 12)
        mean[..., _AXIS_COLS_ALL] = v[..., :6].reshape(lead + (18,))
        std[..., _AXIS_COLS_ALL] = v[..., 6:].reshape(lead + (18,))
        mean[..., _SQ_COLS] = self.squareness_mean
        std[..., _SQ_COLS] = self.squareness_std
        return mean, std

    @classmethod
    def load(cls, path, interpolation: str = "linear") -> ParametricTables:
        """Read a table file (JSON, format ``avcmm-parametric-tables`` version 1).

        File layout (all SI)::

            {"format": "avcmm-parametric-tables", "version": 1,
             "units": {"position": "m", "translation": "m", "rotation": "rad"},
             "source": "...",
             "axes": {"x": {"position": [...],
                            "mean": {"dx_x": [...], ..., "ez_x": [...]},
                            "std":  {"dx_x": [...], ...}},
                      "y": {...}, "z": {...}},
             "squareness": {"mean": {"sxy": v, "sxz": v, "syz": v},
                            "std":  {"sxy": v, "sxz": v, "syz": v}}}

        Raises
        ------
        ValueError
            Naming the file and the field for a wrong format, unit, shape, a
            non-monotone grid, NaN/inf or a negative standard deviation.
        """
        path = Path(path)
        try:
            doc = json.loads(path.read_text())
        except json.JSONDecodeError as exc:
            raise ValueError(f"{path}: not valid JSON ({exc})") from None
        src = str(path)

        def field(obj, key, where):
            if not isinstance(obj, dict) or key not in obj:
                raise ValueError(f"{src}: field {where}{key!r} is missing")
            return obj[key]

        if field(doc, "format", "") != _FORMAT or field(doc, "version", "") != 1:
            raise ValueError(
                f"{src}: format={doc.get('format')!r} version={doc.get('version')!r}; "
                f"expected {_FORMAT!r} version 1"
            )
        units = field(doc, "units", "")
        for key, unit in _UNITS.items():
            if field(units, key, "units.") != unit:
                raise ValueError(
                    f"{src}: units.{key}={units[key]!r} is not supported; expected {unit!r}"
                )
        axes = field(doc, "axes", "")
        grid, mean, std = {}, {}, {}
        for a in _AXES:
            ax = field(axes, a, "axes.")
            grid[a] = _float_list(field(ax, "position", f"axes.{a}."), f"{src}: axes.{a}.position")
            for name, out in (("mean", mean), ("std", std)):
                block = field(ax, name, f"axes.{a}.")
                cols = []
                for comp in AXIS_COMPONENTS[a]:
                    where = f"{src}: axes.{a}.{name}.{comp}"
                    col = _float_list(field(block, comp, f"axes.{a}.{name}."), where)
                    if col.shape != grid[a].shape:
                        raise ValueError(
                            f"{where} has {col.size} values; expected {grid[a].size} "
                            f"(one per position of axis {a})"
                        )
                    cols.append(col)
                out[a] = np.stack(cols, axis=1)
        sq = field(doc, "squareness", "")
        sq_stats = []
        for name in ("mean", "std"):
            block = field(sq, name, "squareness.")
            sq_stats.append(
                [_float(field(block, n, f"squareness.{name}."), f"{src}: squareness.{name}.{n}")
                 for n in SQUARENESS]
            )  # fmt: skip
        return cls(grid, mean, std, np.array(sq_stats[0]), np.array(sq_stats[1]),
                   interpolation=interpolation, source=src)  # fmt: skip

    def to_json(self, source: str, generator: str) -> dict:
        """The file document of :meth:`load` (for generators)."""
        axes = {}
        for a in _AXES:
            axes[a] = {"position": self.grid[a].tolist()}
            for name, arr in (("mean", self.mean[a]), ("std", self.std[a])):
                axes[a][name] = {c: arr[:, k].tolist() for k, c in enumerate(AXIS_COMPONENTS[a])}
        sq = {
            "mean": dict(zip(SQUARENESS, self.squareness_mean.tolist(), strict=True)),
            "std": dict(zip(SQUARENESS, self.squareness_std.tolist(), strict=True)),
        }
        return {"format": _FORMAT, "version": 1, "units": dict(_UNITS), "source": source,
                "generator": generator, "axes": axes, "squareness": sq}  # fmt: skip


def _check_values(v: np.ndarray, where: str, names, nonnegative: bool):
    bad = ~np.isfinite(v)
    if np.any(bad):
        r, k = np.argwhere(bad)[0]
        raise ValueError(f"{where}: {names[k]} at node {r} is {v[r, k]}; expected a finite value")
    if nonnegative and np.any(v < 0):
        r, k = np.argwhere(v < 0)[0]
        raise ValueError(f"{where}: {names[k]} at node {r} is {v[r, k]}; expected >= 0")


def _float(value, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{where}={value!r} is not a number")
    if not np.isfinite(value):
        raise ValueError(f"{where}={value!r}; expected a finite number")
    return float(value)


def _float_list(value, where: str) -> np.ndarray:
    if not isinstance(value, list):
        raise ValueError(f"{where} must be a list of numbers; got {type(value).__name__}")
    return np.array([_float(v, f"{where}[{k}]") for k, v in enumerate(value)])


# --------------------------------------------------------------------------- contributor

#: Trials per block of random numbers; each block has its own spawned stream.
CHUNK_TRIALS = 8192
#: Realizations of at most this many trials keep their per_machine deviates (see
#: ``ParametricErrors._streams``), up to DRAW_CACHE_SIZE realizations (then the cache starts afresh).
DRAW_CACHE_TRIALS = 64
DRAW_CACHE_SIZE = 8


class ParametricErrors:
    """Volumetric error from the 21 parametric components (thesis 4.4.1.1, 5.5.4.1).

    Parameters
    ----------
    kinematic_type : str
        One of :data:`KINEMATIC_TYPES`.
    tables : ParametricTables
    correlation : {"per_machine", "independent"}
        See the module docstring.
    correlation_length : float
        Squared-exponential correlation length (m) of ``per_machine`` along each
        axis; ``np.inf`` makes each function a random constant offset.
    method : {"first_order", "exact"}
        ``first_order`` (default) evaluates ``S @ c`` with :func:`sensitivity`;
        ``exact`` follows the chain with :func:`volumetric_error`.  The neglected
        terms are products of two components (times a lever arm below 1 m), bounded
        by ``(sum_i |c_i|)^2 * 1 m`` per point; for components of ~5 µm and ~5 µrad
        the measured difference is ~5e-10 m on errors of ~3e-5 m (tests).

    Notes
    -----
    In ``per_machine`` mode the Gaussian-process sample is exact at the grid
    nodes and linearly interpolated between them, so its variance dips slightly
    between nodes (to ``(1 + rho) / 2`` of the tabulated variance at mid-pitch,
    rho the node-to-node correlation: 0.94 for 50 mm pitch and 0.1 m length).

    Examples
    --------
    >>> g = np.array([0.0, 0.5])
    >>> m = {a: np.zeros((2, 6)) for a in "xyz"}
    >>> s = {a: np.full((2, 6), 1e-6) for a in "xyz"}
    >>> t = ParametricTables({a: g for a in "xyz"}, m, s, np.zeros(3), np.zeros(3))
    >>> pe = ParametricErrors("moving_bridge", t, correlation="independent")
    >>> r = pe.sample(np.random.default_rng(1), 5)
    >>> pe.components(r, np.array([[0.1, 0.2, 0.3]])).shape
    (5, 1, 21)
    """

    name = "parametric"

    def __init__(
        self,
        kinematic_type: str,
        tables: ParametricTables,
        *,
        correlation: str = "per_machine",
        correlation_length: float = 0.1,
        method: str = "first_order",
    ):
        _chain(kinematic_type)
        if not isinstance(tables, ParametricTables):
            raise TypeError(f"tables must be a ParametricTables; got {type(tables).__name__}")
        if correlation not in ("per_machine", "independent"):
            raise ValueError(
                f"correlation={correlation!r} is unknown; expected 'per_machine' or 'independent'"
            )
        if method not in ("first_order", "exact"):
            raise ValueError(f"method={method!r} is unknown; expected 'first_order' or 'exact'")
        self.kinematic_type = kinematic_type
        self.tables = tables
        self.correlation = correlation
        self.correlation_length = float(correlation_length)
        self.method = method
        # sensitivity(kinematic_type, q, p) as one small matrix product (evaluated per batch)
        self._S_basis = _sensitivity_basis(kinematic_type)
        if correlation == "per_machine":
            self._sqrt = {a: se_sqrt(tables.grid[a], self.correlation_length) for a in _AXES}
        self._draw_cache: dict = {}

    def sample(self, rng: np.random.Generator, trials: int) -> SeededRealization:
        """Draw the seed of ``trials`` realizations from ``rng`` (a :class:`SeededRealization`)."""
        return draw_realization(rng, trials)

    @property
    def sources(self) -> tuple[str, ...]:
        """The file (or provenance) of the tables."""
        return (self.tables.source,)

    def check_coverage(self, contacts) -> None:
        """Raise ``ValueError`` (file, needed and covered range) if a contact's axes leave the tables."""
        check_coverage(tuple(self.tables.grid[a] for a in _AXES), contacts.axes, self.tables.source)

    def _plan(self, q: np.ndarray):
        """Per-axis interpolated means and the maps from normal deviates to contacts."""
        t = self.tables
        # q comes from a validated ContactBatch: the weights of each axis are found once, for
        # the interpolated statistics and for the Gaussian-process map.
        weights = {a: t.axis_weights(a, q[:, _AX[a]]) for a in _AXES}
        mean, std = t._stats(q, weights)
        if self.correlation == "independent":
            return mean, std
        plan = {}
        rows = np.arange(q.shape[0])
        for a in _AXES:
            i0, i1, w = weights[a]
            # value_k(q_n) = mean + sum_i A[k, n, i] z[t, i, k], with
            # A = W (n x m) . diag(std_k) . L (m x r)
            W = np.zeros((q.shape[0], t.grid[a].size))
            # one entry per row in each assignment (rows are distinct): np.add.at's sums
            W[rows, i0] += 1 - w
            W[rows, i1] += w
            A = np.einsum("nj,jk,ji->kin", W, t.std[a], self._sqrt[a])  # (6, r, n)
            plan[a] = (_AXIS_COLS[a], A)
        return mean, plan

    def _block_components(self, draws, trials: int, q: np.ndarray, plan) -> np.ndarray:
        """Components of one block; ``draws`` are the block's normal deviates (per_machine,
        from :meth:`_streams`) or its per-contact normals (independent, from :func:`point_normals`)."""
        mean, extra = plan
        if self.correlation == "independent":
            return mean + extra * draws
        c = np.empty((trials, q.shape[0], 21))
        c[:] = mean
        for a, z in zip(_AXES, draws, strict=False):
            cols, A = extra[a]
            c[..., cols] += np.matmul(z, A).transpose(1, 2, 0)
        t = self.tables
        sq = t.squareness_std * draws[3]
        c[..., _SQ_COLS] += sq[:, None, :]
        return c

    def _streams(self, realization: SeededRealization, q: np.ndarray):
        """``(start, stop, draws)`` per block of trials (see :meth:`_block_components`).

        per_machine: the block's deviates, in this order from its stream: (6, t, r) per axis x,
        y, z (r the rank of the axis's square root) and (t, 3) for the squareness.  They do not
        depend on the contacts, so for a realization of a few trials (the session machine and a
        repeat-method trial evaluate the same one at every contact) they are kept (up to
        :data:`DRAW_CACHE_SIZE` realizations, then afresh) and not drawn again.
        """
        if self.correlation == "independent":
            return point_normals(realization, CHUNK_TRIALS, q, 21)
        if realization.trials > DRAW_CACHE_TRIALS:
            return self._draw_blocks(realization)
        key = (realization.seed, realization.trials)
        cached = self._draw_cache.get(key)
        if cached is None:
            cached = tuple(self._draw_blocks(realization))
            if len(self._draw_cache) >= DRAW_CACHE_SIZE:
                self._draw_cache.clear()  # one C call: safe beside other threads
            self._draw_cache[key] = cached
        return cached

    def _draw_blocks(self, realization: SeededRealization):
        ranks = [self._sqrt[a].shape[1] for a in _AXES]
        for start, stop, rng in blocks(realization, CHUNK_TRIALS):
            t = stop - start
            draws = tuple(rng.standard_normal((6, t, r)) for r in ranks) + (rng.standard_normal((t, 3)),)
            for z in draws:
                z.setflags(write=False)
            yield start, stop, draws

    def components(self, realization: SeededRealization, axes) -> np.ndarray:
        """The 21 component values of each trial at each readout, (trials, n, 21).

        Parameters
        ----------
        realization : from :meth:`sample`.
        axes : (n, 3) axis readouts (m).
        """
        q = _points("axes", axes).reshape(-1, 3)
        out = np.empty((realization.trials, q.shape[0], 21))
        plan = self._plan(q)
        for start, stop, draws in self._streams(realization, q):
            out[start:stop] = self._block_components(draws, stop - start, q, plan)
        return out

    def evaluate(self, realization: SeededRealization, contacts: ContactBatch) -> np.ndarray:
        """Volumetric error of every contact in every trial, (trials, n, 3) metres."""
        q = contacts.axes
        p = contacts.probe_offset
        out = np.empty((realization.trials, contacts.n, 3))
        plan = self._plan(q)
        if self.method == "first_order":
            # sensitivity(self.kinematic_type, q, p), from the basis made at construction
            u = np.empty((q.shape[0], 7))
            u[:, 0], u[:, 1:4], u[:, 4:] = 1.0, p, q
            St = (u @ self._S_basis).reshape(-1, 3, 21).transpose(0, 2, 1)  # (n, 21, 3)
        for start, stop, draws in self._streams(realization, q):
            c = self._block_components(draws, stop - start, q, plan)
            if self.method == "first_order":
                out[start:stop] = np.matmul(c.transpose(1, 0, 2), St).transpose(1, 0, 2)
            else:
                comps = {k: c[..., i] for i, k in enumerate(COMPONENTS)}
                qq = np.broadcast_to(q, c.shape[:2] + (3,))
                out[start:stop] = volumetric_error(self.kinematic_type, comps, qq, p)
        return out
