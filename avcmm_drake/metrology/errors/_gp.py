"""Grid helpers shared by the gridded error contributors (numpy only).

Two small tools:

* :func:`interp_weights` turns positions on a monotone 1-D grid into the two
  bracketing node indices and the linear weight (or the nearest node), with a
  clear error outside the grid.  Trilinear interpolation of a 3-D map and the
  per-axis interpolation of parametric tables are both built from it.
* :func:`draw_realization` / :func:`blocks` / :func:`point_normals`: a
  realization is a seed; the random numbers are regenerated per block of trials
  at evaluation (per point, keyed by its coordinates, for per-contact draws).
* :func:`se_sqrt` returns a (low-rank) square root ``L`` of the
  squared-exponential correlation matrix ``K_ij = exp(-(g_i - g_j)^2 / (2 l^2))``
  on a grid, so that ``L @ z`` with ``z ~ N(0, I)`` is a unit-variance
  Gaussian-process sample on the nodes (the ``per_machine`` correlation mode).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "SeededRealization",
    "blocks",
    "draw_realization",
    "interp_weights",
    "point_normals",
    "se_sqrt",
    "validate_grid",
]

#: Positions this far (m) outside a grid are clamped to its end instead of rejected.
GRID_TOLERANCE = 1e-9


def validate_grid(grid, where: str) -> np.ndarray:
    """Return ``grid`` as a float array after checking it is 1-D, finite, strictly increasing.

    Parameters
    ----------
    grid : array_like, shape (m,)
        Node positions (m).
    where : str
        Name of the field (and file) used in error messages.

    Raises
    ------
    ValueError
        If the grid is not 1-D with at least 2 nodes, not finite, or not strictly increasing.

    Examples
    --------
    >>> validate_grid([0.0, 0.05, 0.1], "x").tolist()
    [0.0, 0.05, 0.1]
    """
    g = np.asarray(grid, dtype=float)
    if g.ndim != 1 or g.size < 2:
        raise ValueError(f"{where} must be a 1-D grid of at least 2 nodes; got shape {g.shape}")
    if not np.all(np.isfinite(g)):
        raise ValueError(f"{where} contains NaN or inf")
    steps = np.diff(g)
    if np.any(steps <= 0):
        bad = int(np.argmax(steps <= 0))
        raise ValueError(
            f"{where} is not strictly increasing: node {bad + 1} = {g[bad + 1]!r} follows "
            f"{g[bad]!r}; expected a monotone grid"
        )
    return g


def check_coverage(grids, axes, source: str) -> None:
    """Raise before a run if contacts' axis readouts leave the data's grid.

    Parameters
    ----------
    grids : sequence of three (m,) arrays
        The node positions along x, y and z (m).
    axes : (n, 3) array
        The axis readouts the measurement needs (m).
    source : str
        The data's file or provenance, named in the message.

    Raises
    ------
    ValueError
        Naming the file, the range the measurement needs and the range covered, per axis,
        and the first contact outside.

    Examples
    --------
    >>> g = np.array([0.0, 0.1])
    >>> check_coverage([g, g, g], np.array([[0.05, 0.05, 0.05]]), "map.csv")
    >>> check_coverage([g, g, g], np.array([[0.05, 0.05, 0.05], [0.05, 0.15, 0.05]]), "map.csv")
    ... # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    ValueError: map.csv does not cover the measurement: it needs y 0.05..0.15 m, the data cover y 0..0.1 m (...)
    """
    q = np.asarray(axes, dtype=float).reshape(-1, 3)
    if q.shape[0] == 0:
        return
    for k, name in enumerate("xyz"):
        g = grids[k]
        lo, hi = float(g[0]), float(g[-1])
        outside = (q[:, k] < lo - GRID_TOLERANCE) | (q[:, k] > hi + GRID_TOLERANCE)
        if np.any(outside):
            c = int(np.argmax(outside))
            span = ", ".join(f"{n} {float(gr[0]):.6g}..{float(gr[-1]):.6g}" for n, gr in zip("xyz", grids, strict=True))
            raise ValueError(
                f"{source} does not cover the measurement: it needs {name} {q[:, k].min():.6g}..{q[:, k].max():.6g} "
                f"m, the data cover {name} {lo:.6g}..{hi:.6g} m (contact {c} at {name} = {q[c, k]:.6g} m is outside; "
                f"data cover {span} m)"
            )


def interp_weights(grid: np.ndarray, q, where: str, mode: str = "linear"):
    """Bracketing nodes and weights for positions ``q`` on ``grid``.

    A value at ``q`` is ``(1 - w) * v[i0] + w * v[i1]``.  Linear mode is exact
    at the nodes; ``nearest`` picks the nearest node (``w`` is 0).

    Parameters
    ----------
    grid : (m,) strictly increasing node positions (m).
    q : array_like
        Positions (m), any shape.
    where : str
        Coordinate name for error messages (e.g. ``"axis x of table.json"``).
    mode : {"linear", "nearest"}

    Returns
    -------
    i0, i1 : int arrays shaped like ``q``
    w : float array shaped like ``q``

    Raises
    ------
    ValueError
        If any position is outside ``[grid[0], grid[-1]]`` by more than
        :data:`GRID_TOLERANCE`, or ``mode`` is unknown.

    Examples
    --------
    >>> i0, i1, w = interp_weights(np.array([0.0, 1.0, 2.0]), [0.25, 2.0], "x")
    >>> i0.tolist(), i1.tolist(), w.tolist()
    ([0, 1], [1, 2], [0.25, 1.0])
    """
    q = np.asarray(q, dtype=float)
    lo, hi = grid[0], grid[-1]
    # One reduction pair checks both NaN (min/max propagate it, the comparisons fail) and the range;
    # the messages are built only on failure.
    if q.size and not (q.min() >= lo - GRID_TOLERANCE and q.max() <= hi + GRID_TOLERANCE):
        if not np.all(np.isfinite(q)):
            raise ValueError(f"{where}: position contains NaN or inf")
        outside = (q < lo - GRID_TOLERANCE) | (q > hi + GRID_TOLERANCE)
        bad = q[outside].flat[0]
        raise ValueError(
            f"{where} = {bad:.9g} m is outside the grid [{lo:.9g}, {hi:.9g}] m (the positions asked for "
            f"span {q.min():.9g}..{q.max():.9g} m, {np.count_nonzero(outside)} of {q.size} outside)"
        )
    # np.minimum/np.maximum give np.clip's values without its Python wrapper (small batches).
    qc = np.minimum(np.maximum(q, lo), hi)
    i0 = np.minimum(np.maximum(np.searchsorted(grid, qc, side="right") - 1, 0), grid.size - 2)
    i1 = i0 + 1
    w = (qc - grid[i0]) / (grid[i1] - grid[i0])
    if mode == "linear":
        return i0, i1, w
    if mode == "nearest":
        i0 = np.where(w > 0.5, i1, i0)
        return i0, i0, np.zeros_like(w)
    raise ValueError(f"interpolation mode={mode!r} is unknown; expected 'linear' or 'nearest'")


#: Largest variance (relative to 1) a truncated square root may leave out at a node.
SQRT_TOLERANCE = 1e-9


def se_sqrt(grid: np.ndarray, length: float) -> np.ndarray:
    """Low-rank square root of the squared-exponential correlation matrix on ``grid``.

    Parameters
    ----------
    grid : (m,) node positions (m).
    length : float
        Correlation length l (m), > 0.  ``np.inf`` gives full correlation.

    Returns
    -------
    (m, r) array ``L`` with ``L @ L.T ~= K`` and ``diag(L @ L.T) >= 1 - SQRT_TOLERANCE``.
    The eigenvectors of ``K`` with the largest eigenvalues are kept until every node
    has its unit variance to :data:`SQRT_TOLERANCE` (K is numerically singular when
    ``l`` is large compared with the pitch, so ``r`` is often well below ``m``; fewer
    normal deviates per trial is most of the cost of ``per_machine`` sampling).

    Examples
    --------
    >>> L = se_sqrt(np.linspace(0.0, 0.5, 21), 0.1)
    >>> L.shape, bool(np.all(np.abs(np.sum(L**2, axis=1) - 1) <= 1e-9))
    ((21, 14), True)
    """
    if not length > 0:
        raise ValueError(f"correlation_length={length!r} must be > 0 m")
    d = grid[:, None] - grid[None, :]
    K = np.ones_like(d) if np.isinf(length) else np.exp(-0.5 * (d / length) ** 2)
    lam, V = np.linalg.eigh(K)
    lam, V = np.clip(lam[::-1], 0.0, None), V[:, ::-1]
    explained = np.cumsum(V**2 * lam, axis=1)  # variance at each node from the first r modes
    r = int(np.argmax(np.all(explained >= 1.0 - SQRT_TOLERANCE, axis=0))) + 1
    return V[:, :r] * np.sqrt(lam[:r])


@dataclass(frozen=True)
class SeededRealization:
    """Opaque realization of a gridded contributor: a seed and the number of trials.

    The random numbers are regenerated from ``seed`` at evaluation, in blocks of
    trials with one spawned stream per block (:func:`blocks`), so memory stays
    bounded for 10^6 trials and evaluation is deterministic.
    """

    seed: tuple[int, ...]
    trials: int


def draw_realization(rng: np.random.Generator, trials) -> SeededRealization:
    """Draw the seed of ``trials`` realizations from ``rng``."""
    if int(trials) != trials or trials < 1:
        raise ValueError(f"trials={trials!r} must be a positive integer")
    seed = tuple(int(v) for v in rng.integers(0, 2**63, size=4))
    return SeededRealization(seed=seed, trials=int(trials))


def blocks(realization: SeededRealization, chunk: int):
    """Yield ``(start, stop, Generator)`` for consecutive blocks of ``chunk`` trials."""
    n_blocks = -(-realization.trials // chunk)
    entropy = list(realization.seed)
    for b in range(n_blocks):
        # SeedSequence(entropy).spawn(n)[b], built directly (the parent is never used)
        seq = np.random.SeedSequence(entropy, spawn_key=(b,))
        start = b * chunk
        yield start, min(start + chunk, realization.trials), np.random.default_rng(seq)


def point_normals(realization: SeededRealization, chunk: int, points: np.ndarray, k: int):
    """Yield ``(start, stop, z)``, ``z`` of shape (stop - start, n, k): normals per point.

    The deviates of a point come from a stream keyed by the realization's seed, the
    block of trials and the exact bits of the point's coordinates, so a contact
    gets the same draws whether it is evaluated alone or in a batch (repetition
    and reuse methods agree), and different contacts get independent draws.
    """
    pts = np.ascontiguousarray(points, dtype=float).reshape(-1, 3)
    keys = [tuple(int(v) for v in row.view(np.uint64)) for row in pts]
    n_blocks = -(-realization.trials // chunk)
    for b in range(n_blocks):
        start = b * chunk
        stop = min(start + chunk, realization.trials)
        z = np.empty((stop - start, len(keys), k))
        for i, key in enumerate(keys):
            seq = np.random.SeedSequence(list(realization.seed), spawn_key=(b,) + key)
            z[:, i, :] = np.random.default_rng(seq).standard_normal((stop - start, k))
        yield start, stop, z
