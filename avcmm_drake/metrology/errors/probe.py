"""Probe error: lobing maps indexed by the probing direction in the probe frame.

Thesis 4.4.2 (eq 4.37-4.43) and 5.5.4.2.  A touch-trigger probe records a
point a little after the tip has touched the surface (pre-travel); the
pre-travel varies with the probing direction ("lobing").  After probe
qualification on a reference sphere the mean pre-travel is absorbed into the
effective tip radius; what is left is a direction-dependent error ``E_p``
along the probing direction, tabulated on a latitude/longitude pattern (one
map per stylus length ``L`` and tilt ``A``) and resolved along the probing
direction (eq 4.43).

Frames and conventions
----------------------
* ``M``: machine coordinates (see :mod:`avcmm_drake.metrology.errors.base`).
* ``H``: the probe-head mount frame.  ``ContactBatch.R_MH`` rotates ``H`` into
  ``M`` (identity for a vertical ram).  ``z_H`` is vertical up for a vertical
  ram; the PH9 roll axis ``B`` is ``z_H``.
* ``P``: the probe frame ``(x', y', z')`` of thesis Fig 4.12, turned by the
  head's tilt ``A`` and roll ``B``.  The matrix of eq 4.37,

  ``T_p(A, B) = Rz(B) @ Ry(-A)``,

  has the probe axes ``x', y', z'`` expressed in ``H`` as its *columns*, i.e.
  ``T_p`` maps probe coordinates to head coordinates (``R_HP`` in monogram
  notation).  Its third column ``z' = (-sinA cosB, -sinA sinB, cosA)`` points
  from the tip towards the head: the stylus direction (head to tip) is
  ``-z' = (sinA cosB, sinA sinB, -cosA)``, which for ``A = 0`` is straight
  down and for ``A = 90 deg, B = 0`` is along ``+x_H``.
* Eq 4.40 prints ``v' = T_p v``.  That cannot be right: row 3 of ``T_p`` does
  not contain ``B``, so ``M_z'`` (hence the latitude) of the stylus direction
  would not depend on the roll ``B``, although the roll turns the tilted
  stylus about the vertical.  With ``T_p`` mapping probe to head coordinates
  the consistent transform is ``v' = T_p^T v``; then the stylus direction has
  ``v' = (0, 0, -1)`` for every ``A`` and ``B``.  This module uses
  ``v' = T_p^T R_MH^T v_M`` (the thesis's form is kept for comparison in the
  tests only).
* Latitude ``theta = arcsin(M_z')`` (eq 4.41), measured from the probe's
  equator (the plane normal to the stylus), in ``[-pi/2, pi/2]``; longitude
  ``phi = arctan2(M_y', M_x')`` (eq 4.42 with the quadrant resolved), in
  ``(-pi, pi]``, measured from ``x'`` towards ``y'``.  At the poles the
  longitude is meaningless and returned as ``0`` or ``pi``.
* Sign of the latitude: the probe touches a reference sphere from above and
  from the side, so the probing directions point down or sideways:
  ``M_z' <= 0`` and ``theta`` in ``[-pi/2, 0]``.  The thesis labels the rings
  0-75 deg and the pole 90 deg by the latitude of the *touched point* on the
  sphere; the probing direction at that point is the inward normal, with
  latitude ``-theta_point`` and longitude ``phi_point + pi``.  The maps here
  are stored in probing-direction angles (rings at 0, -15, ..., -75 deg and
  the pole at -90 deg).
* ``E_p`` (metres) is positive when the measured tip centre is displaced
  *along* the probing direction (into the material, as a pre-travel does).
  The thesis stores sphere-radius deviations, which are radial (outward)
  positive: for a sphere touched from outside, radial deviation ``= -E_p``.

Interpolation (:class:`ProbeErrorMap`): periodic linear in longitude within
each latitude ring, then linear in latitude between the two rings that
bracket the query; exact at the nodes.  A one-node ring (the pole) is
constant.  A direction whose latitude is outside the covered range (e.g. an
upward probing direction, ``theta > 0``, with the thesis pattern) is an
error, unless the contributor is built with ``outside="clamp"`` (nearest
ring).  Note that with a tilted probe (``A > 0``) horizontal probing away
from the tilt has ``theta = A > 0``.  :class:`ProbeMapSet` interpolates between maps in ``(L, A)``:
bilinear where the four corners of a cell of the ``(L, A)`` grid exist,
linear on a Delaunay triangulation of the map points elsewhere inside their
convex hull, and an error outside it.

Correlation modes (:class:`ProbeErrors`):

* ``"independent"`` (the thesis): every contact draws its own value from the
  normal distribution with the interpolated mean and standard deviation.
* ``"per_machine"``: one draw of every map node per trial (mean + std * z);
  the error at a contact is the interpolation of that trial's node values, so
  the same probing direction gives the same error within a trial.  Node draws
  are independent of each other (probe repeatability is not smooth in
  direction).

File format (``load_probe_map``): see ``errormaps/tp2/README.md``.  One CSV
per map: ``#`` comment lines (one of them, required, ``# nodes per ring: 1 15 15 30 30 60
60`` declares the node count of every ring in increasing latitude, so that a truncated file is
an error), a header ``latitude,longitude,mean,std``, a
units line (angles ``deg`` or ``rad``; errors ``m``, ``mm``, ``um``), then one
row per node, rings in strictly increasing latitude, longitudes strictly
increasing within a ring in ``(-180, 180]`` deg.  A map set is a JSON index
listing the files with their ``stylus_length_m`` and ``a_deg``.
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np

from .base import ContactBatch

__all__ = [
    "probe_rotation",
    "probing_angles",
    "thesis_node_pattern",
    "ProbeErrorMap",
    "ProbeMapSet",
    "ProbeErrors",
    "load_probe_map",
    "load_probe_map_set",
]

_TWO_PI = 2.0 * np.pi
#: Latitudes this far (rad) outside a map's covered range are clamped onto it
#: (round-off of a direction that lies on the boundary ring); beyond, an error.
LATITUDE_TOLERANCE = 1e-9
_L_TOL = 1e-12  # m: stylus lengths closer than this are the same map
_A_TOL = 1e-9  # deg
_CORRELATIONS = ("independent", "per_machine")
_OUTSIDE = ("error", "clamp")
#: Realizations of at most this many trials keep their node draws (``ProbeErrors._node_normals``),
#: up to NODE_CACHE_SIZE nodes (then the cache starts afresh).
NODE_CACHE_TRIALS = 64
NODE_CACHE_SIZE = 4096
#: Largest probe error a map may hold [m]: touch-trigger lobing is micrometres (TP2 datasheet
#: 0.8 um, the thesis's maps < 20 um); 1 mm means a unit mistake.
PLAUSIBLE_PROBE_ERROR = 1e-3
_ANGLE_UNITS = {"deg": np.pi / 180.0, "rad": 1.0}
_LENGTH_UNITS = {"m": 1.0, "mm": 1e-3, "um": 1e-6}
_COLUMNS = ("latitude", "longitude", "mean", "std")


def _angles_per_point(name: str, value, n: int) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.shape != (n,):
        raise ValueError(f"{name} must be a scalar or have shape ({n},); got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains NaN or inf; expected finite angles in degrees")
    return arr


def probe_rotation(a_deg, b_deg) -> np.ndarray:
    """The matrix ``T_p`` of eq 4.37: probe axes ``x', y', z'`` (columns) in the head frame.

    Parameters
    ----------
    a_deg, b_deg : float or (n,) array
        Tilt ``A`` and roll ``B`` of the probe head, degrees.

    Returns
    -------
    (n, 3, 3) array, ``T_p = Rz(B) @ Ry(-A)`` (``R_HP``); ``(3, 3)`` for scalar input.

    Examples
    --------
    >>> T = probe_rotation(90.0, 0.0)
    >>> np.round(-T[:, 2], 12) + 0.0  # stylus direction, head to tip
    array([1., 0., 0.])
    """
    a = np.deg2rad(np.asarray(a_deg, dtype=float))
    b = np.deg2rad(np.asarray(b_deg, dtype=float))
    if a.shape != b.shape:
        a, b = np.broadcast_arrays(a, b)
    ca, sa, cb, sb = np.cos(a), np.sin(a), np.cos(b), np.sin(b)
    T = np.empty(a.shape + (3, 3))  # entry by entry (nested np.stack is slow for small inputs)
    T[..., 0, 0], T[..., 0, 1], T[..., 0, 2] = ca * cb, -sb, -sa * cb
    T[..., 1, 0], T[..., 1, 1], T[..., 1, 2] = ca * sb, cb, -sa * sb
    T[..., 2, 0], T[..., 2, 1], T[..., 2, 2] = sa, 0.0, ca
    return T


def probing_angles(direction, a_deg, b_deg) -> tuple[np.ndarray, np.ndarray]:
    """Latitude and longitude of probing directions in the probe frame (eq 4.37, 4.40-4.42).

    ``v' = T_p(A, B)^T v`` (see the module docstring for why the transpose of
    the printed eq 4.40), ``theta = arcsin(M_z')``, ``phi = arctan2(M_y', M_x')``.

    Parameters
    ----------
    direction : (n, 3) or (3,) array
        Probing directions in the head-mount frame ``H`` (for a vertical ram
        ``H`` = ``M``); normalised here (eq 4.39), must be non-zero.
    a_deg, b_deg : float or (n,) array
        Probe tilt ``A`` and roll ``B``, degrees.

    Returns
    -------
    latitude : (n,) array, radians in ``[-pi/2, pi/2]`` (``()`` for a (3,) direction).
    longitude : (n,) array, radians in ``(-pi, pi]``.

    Raises
    ------
    ValueError
        For a wrong shape, a non-finite value or a zero direction.

    Examples
    --------
    >>> lat, lon = probing_angles([0.0, 0.0, -1.0], 0.0, 0.0)  # straight down, A = 0
    >>> float(np.rad2deg(lat))
    -90.0
    >>> lat, lon = probing_angles([0.0, 1.0, 0.0], 0.0, 90.0)  # +y_H is x' when B = 90
    >>> round(float(np.rad2deg(lat)), 9) + 0.0, round(float(np.rad2deg(lon)), 9) + 0.0
    (0.0, 0.0)
    """
    d = np.asarray(direction, dtype=float)
    single = d.ndim == 1
    d = np.atleast_2d(d)
    if d.ndim != 2 or d.shape[1] != 3:
        raise ValueError(
            f"direction must have shape (n, 3) or (3,); got shape {np.shape(direction)}"
        )
    norm = np.linalg.norm(d, axis=1)
    # the usual case in two reductions (NaN fails both comparisons, inf the second)
    if not (norm.size == 0 or (norm.min() > 0.0 and norm.max() < np.inf)):
        if not np.all(np.isfinite(d)):
            raise ValueError("direction contains NaN or inf; expected finite vectors")
        if np.any(norm == 0.0):
            bad = int(np.argmin(norm))
            raise ValueError(
                f"direction[{bad}] is the zero vector; expected a non-zero probing direction"
            )
    n = d.shape[0]
    T = probe_rotation(_angles_per_point("a_deg", a_deg, n), _angles_per_point("b_deg", b_deg, n))
    v = np.einsum("nji,nj->ni", T, d / norm[:, None])
    # arctan2 keeps full precision near the poles, where arcsin(M_z') does not.
    lat = np.arctan2(v[:, 2], np.hypot(v[:, 0], v[:, 1]))
    lon = np.arctan2(v[:, 1], v[:, 0])
    lon = np.where(lon <= -np.pi, np.pi, lon)
    if single:
        return lat[0], lon[0]
    return lat, lon


def thesis_node_pattern() -> tuple[np.ndarray, tuple[np.ndarray, ...]]:
    """The 211-node pattern of thesis 5.5.4.2 in probing-direction angles.

    The thesis touches a reference sphere on six rings at point latitudes
    0, 15, ..., 75 deg with 60, 60, 30, 30, 15, 15 equally spaced points
    (starting at point longitude 0) plus the pole at 90 deg.  The probing
    direction at a touched point is the inward normal: latitude
    ``-theta_point``, longitude ``phi_point + 180 deg`` (wrapped to
    ``(-180, 180]``).

    Returns
    -------
    latitude : (7,) array, radians, increasing: ``-pi/2`` (pole), -75 deg, ..., 0.
    longitude : tuple of 7 arrays, radians, each sorted in ``(-pi, pi]``.

    Examples
    --------
    >>> lat, lon = thesis_node_pattern()
    >>> [len(x) for x in lon], sum(len(x) for x in lon)
    ([1, 15, 15, 30, 30, 60, 60], 211)
    """
    rings = [(90, 1), (75, 15), (60, 15), (45, 30), (30, 30), (15, 60), (0, 60)]
    lat = np.deg2rad(np.array([-float(t) for t, _ in rings]))
    lons = []
    for theta, count in rings:
        if theta == 90:
            lons.append(np.zeros(1))
            continue
        deg = np.arange(count) * (360.0 / count) + 180.0
        deg = np.where(deg > 180.0, deg - 360.0, deg)
        lons.append(_wrap_node_longitude(np.sort(np.deg2rad(deg))))
    return lat, tuple(lons)


def _wrap_node_longitude(lon: np.ndarray) -> np.ndarray:
    # deg -> rad may put 180 deg one ulp above pi (or -180 below -pi).
    lon = np.clip(lon, -np.pi, np.pi)
    return np.where(lon <= -np.pi, np.pi, lon)


def _wrap_query_longitude(lon: np.ndarray) -> np.ndarray:
    inside = (lon > -np.pi) & (lon <= np.pi)
    wrapped = np.pi - np.mod(np.pi - lon, _TWO_PI)
    return np.where(inside, lon, wrapped)


@dataclass(frozen=True, eq=False)
class ProbeErrorMap:
    """One probe error map: ``E_p`` on latitude rings, for one stylus length and tilt.

    Parameters
    ----------
    stylus_length : float
        Stylus length ``L`` (probe face to tip centre), metres.
    a_deg : float
        Probe tilt ``A`` the map was measured at, degrees.
    latitude : (r,) array
        Ring latitudes of the probing direction, radians, strictly increasing,
        in ``[-pi/2, pi/2]``.  A ring at a pole has exactly one node.
    longitude : sequence of r arrays
        Node longitudes of each ring, radians, strictly increasing in
        ``(-pi, pi]``; at least 3 nodes on a ring that is not at a pole.
    mean : sequence of r arrays
        ``E_p`` at the nodes, metres along the probing direction (positive =
        measured point displaced along the probing direction).
    std : sequence of r arrays, optional
        Standard deviation of ``E_p`` at the nodes, metres, >= 0 (zeros if omitted).
    source : str
        Where the map came from (file name or description).

    Examples
    --------
    >>> lat, lon = thesis_node_pattern()
    >>> m = ProbeErrorMap(0.03, 0.0, lat, lon, [np.full(len(x), 1e-6) for x in lon])
    >>> float(m.mean_at(np.array([-0.3]), np.array([2.0]))[0])
    1e-06
    """

    stylus_length: float
    a_deg: float
    latitude: np.ndarray
    longitude: Sequence[np.ndarray]
    mean: Sequence[np.ndarray]
    std: Sequence[np.ndarray] | None = None
    source: str = "ProbeErrorMap"
    _offset: np.ndarray = field(init=False, repr=False)
    _mean_flat: np.ndarray = field(init=False, repr=False)
    _std_flat: np.ndarray = field(init=False, repr=False)
    _brackets: tuple = field(init=False, repr=False)

    def __post_init__(self):
        set_ = object.__setattr__
        where = self.source
        L = float(self.stylus_length)
        if not np.isfinite(L) or L <= 0.0:
            raise ValueError(
                f"{where}: stylus_length={self.stylus_length!r} must be a positive length in "
                "metres"
            )
        A = float(self.a_deg)
        if not np.isfinite(A):
            raise ValueError(f"{where}: a_deg={self.a_deg!r} must be a finite angle in degrees")
        set_(self, "stylus_length", L)
        set_(self, "a_deg", A)
        lat = np.asarray(self.latitude, dtype=float)
        if lat.ndim != 1 or lat.size < 2:
            raise ValueError(
                f"{where}: latitude must have shape (r,) with r >= 2 rings; got shape {lat.shape}"
            )
        if not np.all(np.isfinite(lat)):
            raise ValueError(f"{where}: latitude contains NaN or inf")
        if np.any(np.diff(lat) <= 0.0):
            raise ValueError(
                f"{where}: latitude must be strictly increasing; got {np.rad2deg(lat)} deg"
            )
        if lat[0] < -np.pi / 2 - 1e-12 or lat[-1] > np.pi / 2 + 1e-12:
            raise ValueError(
                f"{where}: latitude must lie in [-90, 90] deg; got {np.rad2deg(lat)} deg"
            )
        set_(self, "latitude", lat)
        r = lat.size
        std = self.std if self.std is not None else [np.zeros(np.shape(x)) for x in self.longitude]
        fields = {"longitude": self.longitude, "mean": self.mean, "std": std}
        for name, rings in fields.items():
            if len(rings) != r:
                raise ValueError(
                    f"{where}: {name} has {len(rings)} rings; expected {r} (one per latitude)"
                )
        lons, means, stds = [], [], []
        for i in range(r):
            lon = np.asarray(self.longitude[i], dtype=float)
            lat_deg = np.rad2deg(lat[i])
            if lon.ndim != 1 or lon.size == 0:
                raise ValueError(
                    f"{where}: longitude ring {i} must be a non-empty 1-D array; got shape "
                    f"{lon.shape}"
                )
            pole = abs(abs(lat[i]) - np.pi / 2) < 1e-12
            if pole and lon.size != 1:
                raise ValueError(
                    f"{where}: the pole ring at latitude {lat_deg:g} deg must have one node; got "
                    f"{lon.size}"
                )
            if not pole and lon.size < 3:
                raise ValueError(
                    f"{where}: ring at latitude {lat_deg:g} deg has {lon.size} nodes; expected >= "
                    "3"
                )
            if not np.all(np.isfinite(lon)):
                raise ValueError(
                    f"{where}: longitude of ring at latitude {lat_deg:g} deg contains NaN or inf"
                )
            if np.any(lon <= -np.pi) or np.any(lon > np.pi):
                raise ValueError(
                    f"{where}: longitude of ring at latitude {lat_deg:g} deg must lie in (-180, "
                    "180] deg"
                )
            if np.any(np.diff(lon) <= 0.0):
                raise ValueError(
                    f"{where}: longitude of ring at latitude {lat_deg:g} deg must be strictly "
                    "increasing"
                )
            for name, src, out in (("mean", self.mean, means), ("std", std, stds)):
                vals = np.asarray(src[i], dtype=float)
                if vals.shape != lon.shape:
                    raise ValueError(
                        f"{where}: {name} of ring at latitude {lat_deg:g} deg has shape "
                        f"{vals.shape}; "
                        f"expected {lon.shape} (one per node)"
                    )
                if not np.all(np.isfinite(vals)):
                    raise ValueError(
                        f"{where}: {name} of ring at latitude {lat_deg:g} deg contains NaN or inf"
                    )
                out.append(vals)
            if np.any(stds[-1] < 0.0):
                raise ValueError(
                    f"{where}: std of ring at latitude {lat_deg:g} deg has negative values"
                )
            lons.append(lon)
        set_(self, "longitude", tuple(lons))
        set_(self, "mean", tuple(means))
        set_(self, "std", tuple(stds))
        set_(self, "_offset", np.concatenate([[0], np.cumsum([x.size for x in lons])]))
        set_(self, "_mean_flat", np.concatenate(means))
        set_(self, "_std_flat", np.concatenate(stds))
        # per ring, the longitudes extended by one node across the seam on each side and the
        # (flat) node indices they stand for: bracketing a query is then two look-ups
        brackets = []
        for ring, lon in enumerate(lons):
            start, m = int(self._offset[ring]), lon.size
            ext_lon = np.concatenate([[lon[m - 1] - _TWO_PI], lon, [lon[0] + _TWO_PI]])
            ext_idx = start + np.concatenate([[m - 1], np.arange(m), [0]]).astype(np.intp)
            ext_lon.setflags(write=False)
            ext_idx.setflags(write=False)
            brackets.append((ext_lon, ext_idx))
        set_(self, "_brackets", tuple(brackets))

    @property
    def node_count(self) -> int:
        """Number of nodes of the map."""
        return int(self._offset[-1])

    @property
    def node_mean(self) -> np.ndarray:
        """(nodes,) ``E_p`` at all nodes, ring after ring, metres."""
        return self._mean_flat

    @property
    def node_std(self) -> np.ndarray:
        """(nodes,) standard deviation at all nodes, ring after ring, metres."""
        return self._std_flat

    def node_weights(
        self, latitude, longitude, clamp: bool = False
    ) -> tuple[np.ndarray, np.ndarray]:
        """Interpolation weights: ``value = sum(w * node_values[idx], axis=1)``.

        Parameters
        ----------
        latitude, longitude : (n,) arrays
            Probing-direction angles, radians (longitude of any real value; it
            is wrapped periodically).
        clamp : bool
            If true, a latitude outside the rings takes the nearest ring's
            values (the thesis's "closest interval" look-up) instead of raising.

        Returns
        -------
        idx : (n, 4) int array of node indices (two per bracketing ring).
        w : (n, 4) float array of weights summing to 1.

        Raises
        ------
        ValueError
            If a latitude lies outside the map's rings by more than
            ``LATITUDE_TOLERANCE`` radians (and ``clamp`` is false).
        """
        lat_q = np.asarray(latitude, dtype=float).reshape(-1)
        lon_q = np.asarray(longitude, dtype=float).reshape(-1)
        if lat_q.shape != lon_q.shape:
            raise ValueError(
                f"latitude and longitude must have the same shape; got {lat_q.shape} and "
                f"{lon_q.shape}"
            )
        lat = self.latitude
        lo, hi = lat[0], lat[-1]
        # The usual case in four reductions: latitudes on the map and longitudes already in
        # (-pi, pi] (as probing_angles returns them); NaN fails every comparison.
        usual = lat_q.size == 0 or (
            lat_q.min() >= lo - LATITUDE_TOLERANCE and lat_q.max() <= hi + LATITUDE_TOLERANCE
            and lon_q.min() > -np.pi and lon_q.max() <= np.pi
        )
        if not usual:
            lon_q = _wrap_query_longitude(lon_q)
            if not (np.all(np.isfinite(lat_q)) and np.all(np.isfinite(lon_q))):
                raise ValueError(f"{self.source}: probing angles contain NaN or inf")
            outside = (lat_q < lo - LATITUDE_TOLERANCE) | (lat_q > hi + LATITUDE_TOLERANCE)
            if np.any(outside) and not clamp:
                bad = float(np.rad2deg(lat_q[np.argmax(outside)]))
                raise ValueError(
                    f"probing direction latitude {bad:.6g} deg is outside the probe map "
                    f"{self.source} (covers {np.rad2deg(lo):g} to {np.rad2deg(hi):g} deg; a touch "
                    f"from below the probe equator has no map)"
                )
        # np.minimum/np.maximum: np.clip's values without its Python wrapper (small batches)
        lat_q = np.minimum(np.maximum(lat_q, lo), hi)
        r = lat.size
        i = np.minimum(np.maximum(np.searchsorted(lat, lat_q, side="right") - 1, 0), r - 2)
        t = (lat_q - lat[i]) / (lat[i + 1] - lat[i])
        n = lat_q.size
        idx = np.empty((n, 4), dtype=np.intp)
        w = np.empty((n, 4))
        if n == 0:
            return idx, w
        # columns 0-1: the ring below (weight 1 - t), 2-3: the ring above (weight t); each ring
        # brackets only the queries that use it, all of them at once when they share it (one
        # contact, or a circle probed at one height)
        for col, ring_of, wr in ((0, i, 1.0 - t), (2, i + 1, t)):
            first = ring_of[0]
            if np.all(ring_of == first):
                groups = ((int(first), slice(None)),)
            else:
                groups = ((int(ring), ring_of == ring) for ring in np.unique(ring_of))
            for ring, rows in groups:
                left, right, s = self._ring_bracket(ring, lon_q[rows])
                idx[rows, col] = left
                idx[rows, col + 1] = right
                w[rows, col] = wr[rows] * (1.0 - s)
                w[rows, col + 1] = wr[rows] * s
        return idx, w

    def _ring_bracket(self, ring: int, lon_q: np.ndarray):
        lon = self.longitude[ring]
        start = self._offset[ring]
        m = lon.size
        if m == 1:
            zero = np.zeros(lon_q.shape, dtype=np.intp)
            return zero + start, zero + start, np.zeros(lon_q.shape)
        # node j = searchsorted - 1 (-1 .. m-1) and j + 1, across the seam: position jj = j + 1
        # of the extended ring is node j (node m - 1 at jj = 0, shifted by -2 pi), jj + 1 is
        # node j + 1 (node 0 at jj = m, shifted by +2 pi)
        ext_lon, ext_idx = self._brackets[ring]
        jj = np.searchsorted(lon, lon_q, side="right")  # 0 .. m
        x0, x1 = ext_lon[jj], ext_lon[jj + 1]
        s = (lon_q - x0) / (x1 - x0)
        return ext_idx[jj], ext_idx[jj + 1], s

    def mean_at(self, latitude, longitude) -> np.ndarray:
        """Interpolated ``E_p`` (metres) at probing-direction angles (radians), shape (n,)."""
        idx, w = self.node_weights(latitude, longitude)
        return np.sum(w * self._mean_flat[idx], axis=1)

    def std_at(self, latitude, longitude) -> np.ndarray:
        """Interpolated standard deviation (metres) at probing-direction angles, shape (n,)."""
        idx, w = self.node_weights(latitude, longitude)
        return np.sum(w * self._std_flat[idx], axis=1)


@dataclass(frozen=True, eq=False)
class ProbeMapSet:
    """Probe error maps for several (stylus length, tilt) setups.

    Between the maps' ``(L, A)`` points the error is interpolated: bilinearly
    when the query lies in a cell of the ``(L, A)`` grid whose four corner
    maps all exist (or on a grid line between two existing maps), otherwise
    linearly (barycentric) on a Delaunay triangulation of the map points
    (``L`` and ``A`` scaled by their spans).  Outside the convex hull of the
    map points it raises.  With the TP2 set (``L`` = 30, 60, 80 mm at ``A`` =
    0 and 45 deg, and 80 mm at 90 deg) the rectangle ``L`` in [30, 80] mm,
    ``A`` in [0, 45] deg is bilinear and the triangle (30 mm, 45), (80 mm, 45),
    (80 mm, 90) is barycentric.

    Parameters
    ----------
    maps : sequence of ProbeErrorMap
        At least one map; no two with the same ``(L, A)``.
    source : str
        The index file the maps were listed in (or a description), named in messages.
    """

    maps: Sequence[ProbeErrorMap]
    source: str = "ProbeMapSet"
    _points: np.ndarray = field(init=False, repr=False)

    def __post_init__(self):
        maps = tuple(self.maps)
        if not maps:
            raise ValueError("ProbeMapSet.maps is empty; expected at least one ProbeErrorMap")
        for k, m in enumerate(maps):
            if not isinstance(m, ProbeErrorMap):
                raise TypeError(
                    f"ProbeMapSet.maps[{k}] is a {type(m).__name__}; expected ProbeErrorMap"
                )
        pts = np.array([[m.stylus_length, m.a_deg] for m in maps])
        for k in range(len(maps)):
            same_L = np.abs(pts[:, 0] - pts[k, 0]) <= _L_TOL
            same = same_L & (np.abs(pts[:, 1] - pts[k, 1]) <= _A_TOL)
            if np.count_nonzero(same) > 1:
                raise ValueError(
                    f"ProbeMapSet has two maps for stylus_length={pts[k, 0]:g} m, "
                    f"a_deg={pts[k, 1]:g}"
                )
        object.__setattr__(self, "maps", maps)
        object.__setattr__(self, "_points", pts)

    def _describe(self) -> str:
        return ", ".join(f"({1e3 * L:g} mm, {A:g} deg)" for L, A in self._points)

    def _find(self, L: float, A: float) -> int | None:
        pts = self._points
        hit = np.flatnonzero((np.abs(pts[:, 0] - L) <= _L_TOL) & (np.abs(pts[:, 1] - A) <= _A_TOL))
        return int(hit[0]) if hit.size else None

    def weights(self, stylus_length: float, a_deg: float) -> tuple[np.ndarray, np.ndarray]:
        """Map indices and weights for one stylus length (m) and tilt (deg).

        Returns
        -------
        index : (k,) int array into ``maps``; weight : (k,) float array summing to 1.

        Raises
        ------
        ValueError
            If ``(stylus_length, a_deg)`` is outside the convex hull of the maps.

        Examples
        --------
        >>> lat, lon = thesis_node_pattern()
        >>> zero = [np.zeros(len(x)) for x in lon]
        >>> grid = [(L, A) for L in (0.03, 0.06) for A in (0, 45)]
        >>> s = ProbeMapSet([ProbeErrorMap(L, A, lat, lon, zero) for L, A in grid])
        >>> idx, w = s.weights(0.045, 0.0)
        >>> idx.tolist(), w.tolist()
        ([0, 2], [0.5, 0.5])
        """
        L, A = float(stylus_length), float(a_deg)
        if not (np.isfinite(L) and np.isfinite(A)):
            raise ValueError(f"stylus_length={stylus_length!r}, a_deg={a_deg!r} must be finite")
        exact = self._find(L, A)
        if exact is not None:
            return np.array([exact]), np.array([1.0])
        pts = self._points
        axes = []
        for q, values, tol in ((L, pts[:, 0], _L_TOL), (A, pts[:, 1], _A_TOL)):
            grid = np.unique(values)
            near = np.flatnonzero(np.abs(grid - q) <= tol)
            if near.size:
                axes.append([(grid[near[0]], 1.0)])
                continue
            j = np.searchsorted(grid, q) - 1
            if j < 0 or j + 1 >= grid.size:
                axes = None
                break
            t = (q - grid[j]) / (grid[j + 1] - grid[j])
            axes.append([(grid[j], 1.0 - t), (grid[j + 1], t)])
        if axes is not None:
            corners = [(self._find(Lc, Ac), wl * wa) for Lc, wl in axes[0] for Ac, wa in axes[1]]
            if all(k is not None for k, _ in corners):
                return np.array([k for k, _ in corners]), np.array([w for _, w in corners])
        return self._barycentric(L, A)

    def _barycentric(self, L: float, A: float) -> tuple[np.ndarray, np.ndarray]:
        pts = self._points
        span = np.ptp(pts, axis=0)
        if len(pts) >= 3 and np.all(span > 0):
            from scipy.spatial import Delaunay, QhullError

            scaled = (pts - pts.min(axis=0)) / span
            q = (np.array([L, A]) - pts.min(axis=0)) / span
            try:
                tri = Delaunay(scaled)
            except QhullError:
                tri = None
            if tri is not None:
                s = int(tri.find_simplex(q[None, :], tol=1e-12)[0])
                if s >= 0:
                    T = tri.transform[s]
                    b = T[:2] @ (q - T[2])
                    w = np.array([b[0], b[1], 1.0 - b[0] - b[1]])
                    w = np.clip(w, 0.0, None)
                    return tri.simplices[s].astype(np.intp), w / w.sum()
        raise ValueError(
            f"no probe map covers stylus_length={1e3 * L:g} mm, a_deg={A:g}: outside the (L, A) "
            f"hull of the maps {self._describe()}"
        )


@dataclass(frozen=True)
class _ProbeDraw:
    seed: int
    trials: int


@dataclass(frozen=True)
class ProbeErrors:
    """Error contributor for the probe lobing map (eq 4.43).

    The probing direction of each contact is turned into the probe frame
    (``v' = T_p^T R_MH^T d``), its latitude and longitude index the map set
    at the contact's stylus length and tilt, and the scalar ``E_p`` is
    resolved along the probing direction in ``M``: displacement ``= E_p d``.

    Parameters
    ----------
    maps : ProbeMapSet
        The maps (see :func:`load_probe_map_set`).
    correlation : {"per_machine", "independent"}
        ``"independent"``: every contact draws ``N(mean, std^2)`` from the
        interpolated mean and std (the thesis).  ``"per_machine"``: every node
        draws once per trial and contacts interpolate the trial's node values
        (the same direction gives the same error within a trial).  With all
        std zero both give the map mean.
    outside : {"error", "clamp"}
        What to do with a probing direction outside a map's latitude range
        (with the TP2 maps: any direction with an upward component in the
        probe frame, e.g. horizontal probing away from the tilt when A > 0).
        ``"error"`` raises; ``"clamp"`` uses the nearest ring (the equator),
        an approximation in the spirit of the thesis's closest-interval look-up.
    use_std : bool
        Draw the maps' node standard deviations (default).  ``False``: the map mean
        only (the repeatability is then left to a random-error contributor, so it
        is not counted twice).
    name : str
        Contributor name.

    Notes
    -----
    The realization is a seed; draws are made at evaluation, so evaluation is
    deterministic.  ``per_machine`` draws only the nodes the contacts use, each
    from its own stream ``(seed, map, node)``, so memory grows with the nodes
    used, not with the map size.

    Examples
    --------
    >>> lat, lon = thesis_node_pattern()
    >>> m = ProbeErrorMap(0.03, 0.0, lat, lon, [np.full(len(x), 2e-6) for x in lon])
    >>> c = ProbeErrors(ProbeMapSet([m]))
    >>> from avcmm_drake.metrology.errors.base import ContactBatch
    >>> batch = ContactBatch(tip_center=[[0, 0, 0]], axes=[[0, 0, 0.03]], direction=[[1.0, 0, 0]],
    ...                      a_deg=0.0, b_deg=0.0, stylus_length=0.03, tip_diameter=0.004)
    >>> c.evaluate(c.sample(np.random.default_rng(1), 2), batch)[:, 0, 0].tolist()
    [2e-06, 2e-06]
    """

    maps: ProbeMapSet
    correlation: str = "per_machine"
    outside: str = "error"
    use_std: bool = True
    name: str = "probe"
    _node_cache: dict = field(init=False, repr=False, compare=False, default_factory=dict)
    _setup_cache: dict = field(init=False, repr=False, compare=False, default_factory=dict)

    def __post_init__(self):
        if not isinstance(self.maps, ProbeMapSet):
            raise TypeError(
                f"ProbeErrors.maps is a {type(self.maps).__name__}; expected ProbeMapSet"
            )
        if self.outside not in _OUTSIDE:
            raise ValueError(
                f"ProbeErrors.outside={self.outside!r} is not one of {', '.join(_OUTSIDE)}"
            )
        if self.correlation not in _CORRELATIONS:
            raise ValueError(
                f"ProbeErrors.correlation={self.correlation!r} is not one of "
                f"{', '.join(_CORRELATIONS)}"
            )

    def sample(self, rng: np.random.Generator, trials: int) -> _ProbeDraw:
        """Draw the seed of ``trials`` realizations."""
        if int(trials) != trials or trials < 1:
            raise ValueError(f"trials={trials!r} must be a positive integer")
        return _ProbeDraw(seed=int(rng.integers(0, 2**63 - 1)), trials=int(trials))

    @property
    def sources(self) -> tuple[str, ...]:
        """The index file of the maps and each map's file."""
        return (self.maps.source, *(m.source for m in self.maps.maps))

    def check_coverage(self, contacts: ContactBatch) -> None:
        """Raise before a run if a contact's stylus and tilt, or its probing direction, has no map data.

        Raises
        ------
        ValueError
            Naming the index or map file, the stylus length and tilt or the latitudes the
            contacts need and what the maps cover, and the first contact outside.  Latitudes
            are not checked with ``outside="clamp"`` (they are then taken from the nearest ring).
        """
        if contacts.n == 0:
            return
        lat, _ = probing_angles(contacts.direction @ contacts.R_MH, contacts.a_deg, contacts.b_deg)
        lat = np.atleast_1d(lat)
        setups, inverse = np.unique(
            np.stack([contacts.stylus_length, contacts.a_deg], axis=1), axis=0, return_inverse=True
        )
        inverse = inverse.reshape(-1)
        for g, (L, A) in enumerate(setups):
            sel = np.flatnonzero(inverse == g)
            try:
                map_idx, map_w = self.maps.weights(L, A)
            except ValueError as exc:
                raise ValueError(
                    f"{self.maps.source} does not cover the measurement: contact {int(sel[0])} needs stylus "
                    f"L = {1e3 * L:g} mm at A = {A:g} deg; {exc}"
                ) from None
            if self.outside == "clamp":
                continue
            for k in map_idx[map_w > 0]:
                m = self.maps.maps[k]
                lo, hi = m.latitude[0], m.latitude[-1]
                out = (lat[sel] < lo - LATITUDE_TOLERANCE) | (lat[sel] > hi + LATITUDE_TOLERANCE)
                if np.any(out):
                    c = int(sel[np.argmax(out)])
                    need = np.rad2deg(lat[sel])
                    raise ValueError(
                        f"{m.source} does not cover the measurement's probing directions: with stylus "
                        f"L = {1e3 * L:g} mm at A = {A:g} deg they need latitudes {need.min():.4g}..{need.max():.4g} "
                        f"deg in the probe frame, the map covers {np.rad2deg(lo) + 0.0:g}.."
                        f"{np.rad2deg(hi) + 0.0:g} deg "
                        f"(contact {c}, probing direction {np.round(contacts.direction[c], 6).tolist()}, at "
                        f"{np.rad2deg(lat[c]):.4g} deg is outside; errors.probe_outside: clamp takes the nearest ring)"
                    )

    def error_along_direction(self, realization: _ProbeDraw, contacts: ContactBatch) -> np.ndarray:
        """Scalar ``E_p`` per trial and contact, (trials, n), metres along the probing direction."""
        d_H = contacts.direction @ contacts.R_MH
        lat, lon = probing_angles(d_H, contacts.a_deg, contacts.b_deg)
        trials, n = realization.trials, contacts.n
        setups, inverse = _setups(contacts)
        if self.correlation == "independent":
            mean = np.zeros(n)
            std = np.zeros(n)
        else:
            out = np.zeros((trials, n))
        for g, (L, A) in enumerate(setups):
            sel = np.flatnonzero(inverse == g)
            # the maps of a setup are a pure function of (L, A): kept (a session has a few setups)
            key = (float(L), float(A))
            setup = self._setup_cache.get(key)
            if setup is None:
                if len(self._setup_cache) >= NODE_CACHE_SIZE:
                    self._setup_cache.clear()
                setup = self._setup_cache[key] = self.maps.weights(L, A)
            for k, wk in zip(*setup, strict=True):
                m = self.maps.maps[k]
                idx, w = m.node_weights(lat[sel], lon[sel], clamp=self.outside == "clamp")
                if self.correlation == "independent":
                    mean[sel] += wk * np.sum(w * m.node_mean[idx], axis=1)
                    std[sel] += wk * np.sum(w * m.node_std[idx], axis=1)
                    continue
                nodes = np.unique(idx)
                local = np.searchsorted(nodes, idx)  # np.unique's inverse: nodes is sorted
                # (nodes, n_sel) weights, so the trials reduce with one matrix product.
                W = np.zeros((nodes.size, sel.size))
                np.add.at(W, (local, np.arange(sel.size)[:, None]), w)
                values = np.empty((nodes.size, trials))
                for c, node in enumerate(nodes.tolist()):
                    if not self.use_std:
                        values[c] = m.node_mean[node]
                        continue
                    values[c] = self._node_normals(realization, int(k), node)
                    values[c] *= m.node_std[node]
                    values[c] += m.node_mean[node]
                out[:, sel] += wk * (W.T @ values).T
        if self.correlation == "independent":
            if not self.use_std:
                return np.broadcast_to(mean, (trials, n)).copy()
            # (n, trials) then transposed: contact k's draws do not depend on how many follow.
            z = np.random.default_rng(realization.seed).standard_normal((n, trials)).T
            return mean + std * z
        return out

    def _node_normals(self, realization: _ProbeDraw, k: int, node: int) -> np.ndarray:
        """The (trials,) standard normals of node ``node`` of map ``k``: the stream
        ``default_rng([seed, k, node])``.

        A realization of a few trials is evaluated at every contact of a session or a
        repeat-method trial, touching the same nodes again and again, so for realizations of
        at most :data:`NODE_CACHE_TRIALS` trials the draws are kept (up to
        :data:`NODE_CACHE_SIZE` nodes, then afresh); creating the stream is most of the cost of a contact.
        """
        key = (realization.seed, realization.trials, k, node)
        if realization.trials <= NODE_CACHE_TRIALS:
            z = self._node_cache.get(key)
            if z is not None:
                return z
        # np.random.default_rng([seed, k, node]) spelled out (the same stream, less argument handling)
        seq = np.random.SeedSequence([realization.seed, k, node])
        z = np.random.Generator(np.random.PCG64(seq)).standard_normal(realization.trials)
        if realization.trials <= NODE_CACHE_TRIALS:
            z.setflags(write=False)
            if len(self._node_cache) >= NODE_CACHE_SIZE:
                self._node_cache.clear()  # one C call: safe beside other threads
            self._node_cache[key] = z
        return z

    def evaluate(self, realization: _ProbeDraw, contacts: ContactBatch) -> np.ndarray:
        """Displacements ``E_p d`` of the tip centres, (trials, n, 3), metres, in ``M``."""
        e = self.error_along_direction(realization, contacts)
        return e[:, :, None] * contacts.direction[None, :, :]


def _setups(contacts: ContactBatch) -> tuple[np.ndarray, np.ndarray]:
    """The distinct (stylus length, tilt) rows of the contacts and each contact's row index.

    ``np.unique(..., axis=0, return_inverse=True)``, with the common case of a single setup
    (every hit of one stylus and angle) answered without sorting.
    """
    L, A = contacts.stylus_length, contacts.a_deg
    if L.size and np.all(L == L[0]) and np.all(A == A[0]):
        return np.array([[L[0], A[0]]]), np.zeros(L.size, dtype=np.intp)
    setups, inverse = np.unique(np.stack([L, A], axis=1), axis=0, return_inverse=True)
    return setups, inverse.reshape(-1)


def _declared_rings(text: str, where: str) -> tuple[tuple[int, ...], int]:
    """The ``# nodes per ring: n1 n2 ...`` line of a map file: the counts and its line number."""
    for no, line in enumerate(text.splitlines(), start=1):
        body = line.strip()
        if not body.startswith("#"):
            continue
        key, sep, value = body[1:].partition(":")
        if sep and key.strip().lower() == "nodes per ring":
            parts = value.replace(",", " ").split()
            if not parts or not all(t.isdigit() and int(t) > 0 for t in parts):
                raise ValueError(
                    f"{where} line {no}: nodes per ring={value.strip()!r}; expected positive integers, one "
                    "per ring in increasing latitude"
                )
            return tuple(int(t) for t in parts), no
    raise ValueError(
        f"{where}: no '# nodes per ring: n1 n2 ...' line; expected the node count of every ring in increasing "
        "latitude (it tells a complete map from one cut short at a ring boundary)"
    )


def _read_csv(path: Path):
    where = str(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ValueError(f"{where}: cannot read the probe map file ({exc.strerror})") from exc
    except UnicodeDecodeError as exc:
        raise ValueError(f"{where}: not a UTF-8 text file ({exc.reason} at byte {exc.start})") from None
    rows = [
        (no, row)
        for no, row in enumerate(csv.reader(text.splitlines()), start=1)
        if row and not row[0].lstrip().startswith("#")
    ]
    if len(rows) < 3:
        raise ValueError(
            f"{where}: expected a header line, a units line and node rows; got {len(rows)} lines"
        )
    (_, header), (units_no, units) = rows[0], rows[1]
    header = [h.strip() for h in header]
    if header != list(_COLUMNS):
        raise ValueError(f"{where}: header is {header}; expected {list(_COLUMNS)}")
    units = [u.strip() for u in units]
    if len(units) != len(_COLUMNS):
        raise ValueError(
            f"{where} line {units_no}: units line has {len(units)} fields; expected "
            f"{len(_COLUMNS)}"
        )
    scale = []
    for col, unit in zip(_COLUMNS, units, strict=True):
        table = _ANGLE_UNITS if col in ("latitude", "longitude") else _LENGTH_UNITS
        if unit not in table:
            raise ValueError(
                f"{where}: unknown unit {unit!r} for field {col!r}; expected one of "
                f"{', '.join(table)}"
            )
        scale.append(table[unit])
    data = np.empty((len(rows) - 2, 4))
    line_nos = []
    for r, (no, row) in enumerate(rows[2:]):
        if len(row) != 4:
            raise ValueError(
                f"{where} line {no}: {len(row)} fields; expected 4 ({','.join(_COLUMNS)})"
            )
        for c, (col, cell) in enumerate(zip(_COLUMNS, row, strict=True)):
            try:
                value = float(cell)
            except ValueError:
                raise ValueError(
                    f"{where} line {no}: field {col!r}={cell.strip()!r} is not a number"
                ) from None
            if not np.isfinite(value):
                raise ValueError(f"{where} line {no}: field {col!r}={cell.strip()!r} is not finite")
            data[r, c] = value
        line_nos.append(no)
    return data, np.array(scale), units, line_nos, _declared_rings(text, where)


def load_probe_map(path, stylus_length: float, a_deg: float) -> ProbeErrorMap:
    """Read one probe map CSV (format in the module docstring and ``errormaps/tp2/README.md``).

    Parameters
    ----------
    path : str or Path
        The CSV file.
    stylus_length : float
        Stylus length of the map, metres.
    a_deg : float
        Tilt of the map, degrees.

    Raises
    ------
    ValueError
        Naming the file, and the line or field, for a missing or wrong header,
        a missing ``# nodes per ring`` line or rings and nodes that differ from it
        (a truncated file), an unknown unit, a wrong field count, a non-number, NaN or inf, rings
        not grouped in strictly increasing latitude, longitudes not strictly
        increasing in (-180, 180] deg within a ring, or a negative std.
    """
    path = Path(path)
    where = str(path)
    data, scale, units, line_nos, (declared, declared_line) = _read_csv(path)
    lat_all = data[:, 0]
    lat_deg = lat_all * (scale[0] * 180.0 / np.pi)
    if np.any(np.abs(lat_deg) > 90.0 + 1e-9):
        bad = int(np.argmax(np.abs(lat_deg) > 90.0 + 1e-9))
        raise ValueError(
            f"{where} line {line_nos[bad]}: field 'latitude'={lat_deg[bad]:g} deg is outside [-90,"
            " 90]"
        )
    starts = np.flatnonzero(np.concatenate([[True], lat_all[1:] != lat_all[:-1]]))
    ring_lat = lat_all[starts]
    if np.any(np.diff(ring_lat) <= 0):
        bad = starts[1:][np.diff(ring_lat) <= 0][0]
        raise ValueError(
            f"{where} line {line_nos[bad]}: field 'latitude' is not monotone; rings must be "
            f"grouped in strictly increasing latitude"
        )
    ends = np.concatenate([starts[1:], [len(lat_all)]])
    cite = f"'nodes per ring: {' '.join(map(str, declared))}' (line {declared_line})"
    for r, (s, e) in enumerate(zip(starts, ends, strict=True)):
        if r < len(declared) and e - s != declared[r]:
            raise ValueError(
                f"{where} line {line_nos[e - 1]}: the ring at latitude {lat_deg[s]:g} deg (lines {line_nos[s]}-"
                f"{line_nos[e - 1]}) has {e - s} node{'s' * int(e - s != 1)}; {cite} declares {declared[r]} "
                f"for ring {r + 1}"
                + (": nodes are missing (a truncated file?)" if e - s < declared[r] else "")
            )
    if len(starts) != len(declared):
        last = f"the last row, line {line_nos[-1]}, is in the ring at latitude {lat_deg[starts[-1]]:g} deg"
        a, b = len(starts) + 1, len(declared)
        gone = f"ring {a} is" if a == b else f"rings {a}-{b} are"
        what = (f"{gone} missing (the file is cut short at a ring boundary?)"
                if len(starts) < len(declared) else f"{len(starts) - len(declared)} ring(s) too many")
        raise ValueError(f"{where}: the file has {len(starts)} latitude rings but {cite} declares "
                         f"{len(declared)}; {what}; {last}")
    lons, means, stds = [], [], []
    for s, e in zip(starts, ends, strict=True):
        lon_deg = data[s:e, 1] * (scale[1] * 180.0 / np.pi)
        bad = np.flatnonzero((lon_deg <= -180.0) | (lon_deg > 180.0))
        if bad.size:
            raise ValueError(
                f"{where} line {line_nos[s + bad[0]]}: field 'longitude'={lon_deg[bad[0]]:g} "
                f"deg is outside (-180, 180]"
            )
        bad = np.flatnonzero(np.diff(lon_deg) <= 0)
        if bad.size:
            raise ValueError(
                f"{where} line {line_nos[s + bad[0] + 1]}: field 'longitude' is not strictly "
                f"increasing within the ring at latitude {lat_deg[s]:g} deg"
            )
        if e - s == 1 and abs(abs(lat_deg[s]) - 90.0) > 1e-9:
            raise ValueError(
                f"{where} line {line_nos[s]}: the ring at latitude {lat_deg[s]:g} deg has one node; only "
                "a pole (+-90 deg) may - are nodes missing?"
            )
        lons.append(_wrap_node_longitude(data[s:e, 1] * scale[1]))
        means.append(data[s:e, 2] * scale[2])
        std = data[s:e, 3] * scale[3]
        bad = np.flatnonzero(std < 0)
        if bad.size:
            raise ValueError(f"{where} line {line_nos[s + bad[0]]}: field 'std' is negative")
        for name, values in (("mean", means[-1]), ("std", std)):
            bad = np.flatnonzero(np.abs(values) > PLAUSIBLE_PROBE_ERROR)
            if bad.size:
                raise ValueError(
                    f"{where} line {line_nos[s + bad[0]]}: field {name!r}={values[bad[0]]:g} m is implausible "
                    f"for a probe error (more than {PLAUSIBLE_PROBE_ERROR * 1000:g} mm); is the file in "
                    "micrometres with the unit m?"
                )
        stds.append(std)
    lat_rad = np.clip(ring_lat * scale[0], -np.pi / 2, np.pi / 2)
    return ProbeErrorMap(stylus_length, a_deg, lat_rad, lons, means, stds, source=where)


def load_probe_map_set(index_path) -> ProbeMapSet:
    """Read a JSON index of probe maps and the CSV files it lists.

    The index is ``{"format": "avcmm-probe-map-set/1", "maps": [{"file": ...,
    "stylus_length_m": ..., "a_deg": ...}, ...]}``; file names are relative to
    the index.  A folder stands for its ``maps.json``.

    Raises
    ------
    ValueError
        Naming the index file and field for a bad index, or the CSV for a bad map.
    """
    index_path = Path(index_path)
    if index_path.is_dir():
        index_path = index_path / "maps.json"
    where = str(index_path)
    try:
        doc = json.loads(index_path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ValueError(f"{where}: cannot read the probe map index ({exc.strerror})") from exc
    except json.JSONDecodeError as exc:
        raise ValueError(f"{where}: not valid JSON ({exc.msg} at line {exc.lineno})") from exc
    if not isinstance(doc, dict) or doc.get("format") != "avcmm-probe-map-set/1":
        found = doc.get("format") if isinstance(doc, dict) else type(doc).__name__
        raise ValueError(f"{where}: field 'format'={found!r}; expected 'avcmm-probe-map-set/1'")
    entries = doc.get("maps")
    if not isinstance(entries, list) or not entries:
        raise ValueError(f"{where}: field 'maps' must be a non-empty list of map entries")
    maps = []
    for k, entry in enumerate(entries):
        if not isinstance(entry, dict):
            raise ValueError(
                f"{where}: field 'maps[{k}]' must be an object with file, stylus_length_m, a_deg"
            )
        for key in ("file", "stylus_length_m", "a_deg"):
            if key not in entry:
                raise ValueError(f"{where}: field 'maps[{k}].{key}' is missing")
        for key in ("stylus_length_m", "a_deg"):
            value = entry[key]
            number = isinstance(value, (int, float)) and not isinstance(value, bool)
            if not number or not np.isfinite(value):
                raise ValueError(
                    f"{where}: field 'maps[{k}].{key}'={value!r} must be a finite number"
                )
        if entry["stylus_length_m"] <= 0:
            raise ValueError(
                f"{where}: field 'maps[{k}].stylus_length_m'={entry['stylus_length_m']!r} "
                f"must be positive (metres)"
            )
        csv_path = index_path.parent / str(entry["file"])
        maps.append(load_probe_map(csv_path, entry["stylus_length_m"], entry["a_deg"]))
    try:
        return ProbeMapSet(maps, source=where)
    except ValueError as exc:
        raise ValueError(f"{where}: {exc}") from None
