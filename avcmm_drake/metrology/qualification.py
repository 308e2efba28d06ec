"""Probe qualification on a calibrated reference sphere (thesis 4.2, 6.3), numpy only.

A real CMM does not use the nominal tip of a stylus: before measuring, each stylus
and head angle is *qualified* on a reference sphere of calibrated diameter ``D``.
The measured tip centres of the qualification touches are fitted by a
least-squares sphere of radius ``R_q`` and centre ``c_q``; the software then uses

* the **effective tip radius** ``r_eff = R_q - D / 2`` for tip compensation (it
  absorbs the mean pre-travel of a touch-trigger probe and the stylus bending), and
* the **tip-centre offset** ``o = c_q - c_ref``: the measured tip centres of this
  stylus/angle are corrected by ``-o``, so every qualified tip reports the sphere's
  centre at ``c_ref``.

What the qualification leaves is the main task-specific systematic effect of a
touch-trigger probe: the lobing between the qualification's probing directions.
A measurement probing in the qualification's directions sees its pre-travel
compensated; one probing elsewhere carries the difference as a bias.

Reference centre.  CMM software locates the sphere with a master tip and refers
every later tip to it.  Here ``c_ref`` is the sphere centre of the simulation's
geometry, i.e. the master tip is taken as error free; the offset then carries
the machine's and probe's error at the sphere.  A feature's size never depends
on ``o``; its position does.

Sphere diameter.  ``D`` is the certificate's value.  In a Monte Carlo trial the
certificate's error is unknown: each trial draws the diameter the software uses,
``D + u(D) z`` (:func:`draw_sphere_diameter`), while the simulated touches lie on
the model's sphere, so ``u(D)`` propagates into ``r_eff``: to first order
``u(r_eff) = u(D) / 2`` and a tip-compensated diameter gets ``u = u(D)``.

Patterns (:func:`qualification_pattern`) give the touched points on the sphere
as latitude/longitude in the probe frame ``P`` of
:mod:`avcmm_drake.metrology.errors.probe` (latitude from the probe equator, +90°
at the pole on the stylus axis, facing the head; longitude from ``x'`` towards
``y'``).  The probing direction at a touched point is its inward normal.  The
thesis does not print the pattern it used for qualification (6.3); the common
CMM-software patterns are offered and the choice is an uncertain input:

========  =========================================================================
``"5"``   pole + 4 at latitude ``level`` (default 0: the equator) at ``start + 0, 90, 180, 270°``
          (the common default)
``"9"``   ``"5"`` + 4 at latitude 45° at ``start + 45, 135, 225, 315°``
``"25"``  pole + 8 on the equator at ``start + k 45°`` + 8 at latitude 30° at
          ``start + 22.5 + k 45°`` + 8 at latitude 60° at ``start + k 45°``
``"211"`` the probe-map pattern of thesis 5.5.4.2 (6 rings 0-75° with 60, 60, 30,
          30, 15, 15 points from longitude ``start``, and the pole)
``"user"`` the listed (latitude, longitude) pairs, degrees
========  =========================================================================

The 9- and 25-point layouts are this module's choice (the thesis and the
standards prescribe none); they are documented here so a user can compare.

What CMM software does (looked up for issue 11; the thesis names neither its
software nor its pattern).  The pattern is laid out in the *probe* frame, i.e. it
turns with the head: PC-DMIS's default qualification takes the side hits "around
the spherical tool at either 10 or 15 degrees from the equator, plus one
additional hit normal to the probe, 90 degrees from the equator", where "0° is
located at the equator of the probe" (PC-DMIS 2022.1 help, settings editor entry
``ProbeQualMode``); Beckhoff's CNC sphere-calibration cycle takes the Z hit and
four lateral hits 90° apart from "the (co-rotated) X axis", first at 0° by default,
repeated "at the calculated height of the equator" (TwinCAT 3 CNC measuring
cycles, sphere calibration, parameters ``@P14``/``@P15``/``@P88``).  So the start
longitude is a software setting counted from the probe frame's ``x'`` (default 0)
and the side hits lie on the probe equator or 10-15° above it (``level_deg``).
For the PH9 frame of eq 4.37 ``x'`` stays in the vertical plane of the stylus and
``y'`` horizontal, so for B = 0° or 180° a pattern counted from the machine's axes
instead touches the same directions (:func:`touch_normals`; tested).

Examples
--------
>>> p = qualification_pattern("5", start_longitude_deg=0.0)
>>> np.rad2deg(p.latitude).tolist(), np.rad2deg(p.longitude).tolist()
([90.0, 0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 90.0, 180.0, 270.0])
>>> n = touch_normals(p, a_deg=0.0, b_deg=0.0)
>>> np.round(n[:2], 12).tolist()  # pole on top, first equator point along +x
[[0.0, 0.0, 1.0], [1.0, 0.0, 0.0]]
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from avcmm_drake.metrology import fitting
from avcmm_drake.metrology.convergence import require_converged
from avcmm_drake.metrology.errors.base import ContactBatch
from avcmm_drake.metrology.errors.probe import probe_rotation

__all__ = ["PATTERNS", "QualificationPattern", "qualification_pattern", "touch_normals", "QualificationFit",
           "fit_qualification", "draw_sphere_diameter", "SphereQualification", "concatenate_batches",
           "distinct_alternatives"]

PATTERNS = ("5", "9", "25", "211", "user")


@dataclass(frozen=True)
class QualificationPattern:
    """Touched points of a qualification, in the probe frame (radians).

    Attributes
    ----------
    name : the pattern's name (one of :data:`PATTERNS`).
    latitude : (k,) latitude of each touched point from the probe equator, +pi/2 at the pole.
    longitude : (k,) longitude from ``x'`` towards ``y'``.
    start_longitude_deg : the pattern's first equator longitude, degrees.
    level_deg : latitude of the side touches of the ``"5"`` pattern, degrees.
    """

    name: str
    latitude: np.ndarray
    longitude: np.ndarray
    start_longitude_deg: float = 0.0
    level_deg: float = 0.0

    @property
    def size(self) -> int:
        """Number of touches."""
        return int(self.latitude.size)


def _ring(lat_deg: float, count: int, start_deg: float) -> list[tuple[float, float]]:
    return [(lat_deg, start_deg + k * 360.0 / count) for k in range(count)]


def qualification_pattern(name: str = "5", *, start_longitude_deg: float = 0.0,
                          points_deg=None, level_deg: float = 0.0) -> QualificationPattern:
    """The touched points of a named qualification pattern (module docstring table).

    Parameters
    ----------
    name : one of :data:`PATTERNS`.
    start_longitude_deg : longitude of the first equator point, degrees.
    points_deg : for ``"user"``: (k, 2) (latitude, longitude) pairs in degrees, latitude in
        [-90, 90]; at least 4 points not on one circle are needed for a sphere fit.
    level_deg : for ``"5"``: latitude of the four side touches, degrees in [0, 60] (0: the
        probe equator; PC-DMIS's default 10 or 15, towards the pole).

    Raises
    ------
    ValueError : an unknown name, a non-finite start longitude, a side latitude out of
        range, or bad user points.

    Examples
    --------
    >>> [qualification_pattern(n).size for n in ("5", "9", "25", "211")]
    [5, 9, 25, 211]
    >>> np.rad2deg(qualification_pattern("5", level_deg=15.0).latitude).round(9).tolist()
    [90.0, 15.0, 15.0, 15.0, 15.0]
    """
    if name not in PATTERNS:
        raise ValueError(f"qualification pattern={name!r} is not one of {PATTERNS}")
    s = float(start_longitude_deg)
    if not np.isfinite(s):
        raise ValueError(f"qualification start_longitude_deg={start_longitude_deg!r} must be a finite angle")
    level = (float(level_deg) if isinstance(level_deg, (int, float, np.floating, np.integer))
             and not isinstance(level_deg, bool) else float("nan"))
    if not 0.0 <= level <= 60.0:
        raise ValueError(f"qualification level_deg={level_deg!r} must be a latitude in [0, 60] degrees (0: the "
                         "probe equator)")
    if level != 0.0 and name != "5":
        raise ValueError(f"qualification level_deg={level_deg!r} is only read for pattern='5'; got pattern={name!r}")
    if name != "user" and points_deg is not None and len(points_deg):
        raise ValueError(f"qualification points are only read for pattern='user'; got pattern={name!r}")
    if name == "5":
        pts = [(90.0, 0.0)] + _ring(level, 4, s)
    elif name == "9":
        pts = [(90.0, 0.0)] + _ring(0.0, 4, s) + _ring(45.0, 4, s + 45.0)
    elif name == "25":
        pts = [(90.0, 0.0)] + _ring(0.0, 8, s) + _ring(30.0, 8, s + 22.5) + _ring(60.0, 8, s)
    elif name == "211":
        pts = []
        for lat, count in ((0.0, 60), (15.0, 60), (30.0, 30), (45.0, 30), (60.0, 15), (75.0, 15)):
            pts += _ring(lat, count, s)
        pts.append((90.0, 0.0))
    else:
        arr = np.asarray(points_deg if points_deg is not None else [], dtype=float)
        if arr.ndim != 2 or arr.shape[1] != 2 or arr.shape[0] < 4:
            raise ValueError(
                f"qualification points_deg must be a list of at least 4 (latitude, longitude) pairs in degrees; "
                f"got shape {arr.shape}"
            )
        if not np.all(np.isfinite(arr)) or np.any(np.abs(arr[:, 0]) > 90.0):
            raise ValueError("qualification points_deg: latitudes must be finite and in [-90, 90] degrees")
        pts = [tuple(p) for p in arr]
    arr = np.asarray(pts, dtype=float)
    return QualificationPattern(name=name, latitude=np.deg2rad(arr[:, 0]), longitude=np.deg2rad(arr[:, 1]),
                                start_longitude_deg=s, level_deg=level)


def touch_normals(pattern: QualificationPattern, a_deg: float, b_deg: float, R_MH=None) -> np.ndarray:
    """Outward sphere normals (k, 3) in M at the touched points for head angles A, B.

    ``n_M = R_MH T_p(A, B) n_P`` with ``n_P = (cos lat cos lon, cos lat sin lon, sin lat)`` and
    ``T_p`` of eq 4.37 (:func:`~avcmm_drake.metrology.errors.probe.probe_rotation`).  The probing
    direction of each touch is ``-n_M``.
    """
    lat, lon = pattern.latitude, pattern.longitude
    n_P = np.stack([np.cos(lat) * np.cos(lon), np.cos(lat) * np.sin(lon), np.sin(lat)], axis=1)
    T = probe_rotation(float(a_deg), float(b_deg))
    R = np.eye(3) if R_MH is None else np.asarray(R_MH, dtype=float)
    n = n_P @ (R @ T).T
    return n / np.linalg.norm(n, axis=1, keepdims=True)


@dataclass(frozen=True)
class QualificationFit:
    """Result of qualifying one stylus/angle, per trial (SI units).

    Attributes
    ----------
    tip_radius : (m,) effective tip radius ``R_q - D / 2`` [m].
    offset : (m, 3) fitted sphere centre minus the reference centre [m]; measured tip
        centres of this stylus/angle are corrected by ``-offset``.
    center : (m, 3) fitted centre of the measured tip centres [m].
    form : (m,) peak-to-valley radial residual of the fit [m].
    sphere_diameter : (m,) the sphere diameter the software used [m].
    """

    tip_radius: np.ndarray
    offset: np.ndarray
    center: np.ndarray
    form: np.ndarray
    sphere_diameter: np.ndarray

    def correct(self, points: np.ndarray) -> np.ndarray:
        """Measured tip centres (m, n, 3) corrected by the tip offset: ``points - offset``."""
        return np.asarray(points, dtype=float) - self.offset[:, None, :]


def fit_qualification(tip_centres, *, sphere_diameter, reference_centre) -> QualificationFit:
    """Qualify from measured tip centres on the reference sphere (batched over trials).

    Parameters
    ----------
    tip_centres : (k, 3) or (m, k, 3) measured tip centres of the touches [m].
    sphere_diameter : float or (m,) the sphere diameter the software uses [m] (the certificate,
        or a Monte Carlo trial's draw of it).
    reference_centre : (3,) the sphere centre the offsets refer to [m].

    Raises
    ------
    ValueError : fewer than 4 touches, touches in one plane, a non-positive diameter, or an
        effective tip radius <= 0 (the sphere diameter does not match the touches).
    NonConvergedFitError : the sphere fit of some trials did not converge.

    Examples
    --------
    >>> n = touch_normals(qualification_pattern("5"), 0.0, 0.0)
    >>> q = fit_qualification([0.1, 0.2, 0.3] + (0.0127 + 0.001) * n, sphere_diameter=0.0254,
    ...                       reference_centre=[0.1, 0.2, 0.3])
    >>> round(float(q.tip_radius[0]), 12), np.round(q.offset[0], 12).tolist()
    (0.001, [0.0, 0.0, 0.0])
    """
    X = np.asarray(tip_centres, dtype=float)
    if X.ndim == 2:
        X = X[None]
    if X.ndim != 3 or X.shape[2] != 3 or X.shape[1] < 4:
        raise ValueError(f"qualification tip_centres must have shape (k, 3) or (m, k, 3) with k >= 4; got "
                         f"{np.shape(tip_centres)}")
    m = X.shape[0]
    D = np.broadcast_to(np.asarray(sphere_diameter, dtype=float), (m,)).copy()
    if not np.all(np.isfinite(D)) or np.any(D <= 0):
        raise ValueError(f"sphere_diameter={np.asarray(sphere_diameter).tolist()!r} must be positive (metres)")
    c_ref = np.asarray(reference_centre, dtype=float)
    if c_ref.shape != (3,) or not np.all(np.isfinite(c_ref)):
        raise ValueError(f"reference_centre={np.asarray(reference_centre).tolist()!r} must be a finite 3-vector")
    fit = fitting.fit_sphere(X)
    require_converged(fit, "qualification sphere", "the touches are not close enough to a sphere")
    radius = np.asarray(fit.radius, dtype=float).reshape(m)
    r_eff = radius - D / 2
    if np.any(r_eff <= 0):
        bad = int(np.argmin(r_eff))
        raise ValueError(
            f"qualification: fitted tip-centre sphere radius {radius[bad] * 1e3:.6f} mm is not larger than the "
            f"sphere radius {D[bad] / 2 * 1e3:.6f} mm; the sphere diameter does not match the touches"
        )
    centre = np.asarray(fit.center, dtype=float).reshape(m, 3)
    form = np.asarray(fit.form_error, dtype=float).reshape(m)
    return QualificationFit(tip_radius=r_eff, offset=centre - c_ref, center=centre, form=form, sphere_diameter=D)


def draw_sphere_diameter(rng: np.random.Generator, trials: int, diameter: float, u_diameter: float) -> np.ndarray:
    """The sphere diameter the software uses in each of ``trials`` trials: ``D + u(D) z``, z ~ N(0, 1).

    With ``u_diameter = 0`` nothing is drawn and ``D`` is returned for every trial.
    """
    if u_diameter == 0:
        return np.full(int(trials), float(diameter))
    return float(diameter) + float(u_diameter) * rng.standard_normal(int(trials))


@dataclass(frozen=True)
class SphereQualification:
    """What a Monte Carlo trial needs to re-simulate a qualification (SI units).

    Attributes
    ----------
    contacts : the true contacts of the qualification touches (machine coordinates).
    reference_centre : (3,) sphere centre the offsets refer to [m].
    sphere_diameter : the sphere diameter of the simulated geometry, which is the
        certificate's value [m].
    u_sphere_diameter : standard uncertainty of the certificate's diameter [m].
    pattern : name of the touch pattern (for reports).
    """

    contacts: ContactBatch
    reference_centre: np.ndarray
    sphere_diameter: float
    u_sphere_diameter: float = 0.0
    pattern: str = ""

    def __post_init__(self):
        if not isinstance(self.contacts, ContactBatch):
            raise TypeError(f"SphereQualification.contacts is a {type(self.contacts).__name__}; expected a "
                            "ContactBatch")
        if self.contacts.n < 4:
            raise ValueError(f"SphereQualification.contacts has {self.contacts.n} touches; a sphere fit needs 4")
        c = np.asarray(self.reference_centre, dtype=float)
        if c.shape != (3,) or not np.all(np.isfinite(c)):
            raise ValueError("SphereQualification.reference_centre must be a finite 3-vector")
        object.__setattr__(self, "reference_centre", c)
        for name in ("sphere_diameter", "u_sphere_diameter"):
            v = float(getattr(self, name))
            if not np.isfinite(v) or v < 0 or (name == "sphere_diameter" and v == 0):
                raise ValueError(f"SphereQualification.{name}={getattr(self, name)!r} must be a "
                                 f"{'positive' if name == 'sphere_diameter' else 'non-negative'} length in metres")
            object.__setattr__(self, name, v)
        setups = {(float(L), float(d), float(a), float(b)) for L, d, a, b in zip(
            self.contacts.stylus_length, self.contacts.tip_diameter, self.contacts.a_deg, self.contacts.b_deg,
            strict=True)}
        if len(setups) != 1:
            raise ValueError(f"SphereQualification.contacts mix {len(setups)} stylus/angle setups; one qualification "
                             "is of one stylus at one head angle")

    @property
    def setup(self) -> tuple[float, float, float, float]:
        """(stylus length, tip diameter, A, B) of the qualified tip (m, m, deg, deg)."""
        c = self.contacts
        return (float(c.stylus_length[0]), float(c.tip_diameter[0]), float(c.a_deg[0]), float(c.b_deg[0]))

    def fit(self, measured: np.ndarray, sphere_diameter=None) -> QualificationFit:
        """Qualify from measured tip centres (m, k, 3), with the given per-trial sphere diameters."""
        D = self.sphere_diameter if sphere_diameter is None else sphere_diameter
        return fit_qualification(measured, sphere_diameter=D, reference_centre=self.reference_centre)


def concatenate_batches(first: ContactBatch, second: ContactBatch) -> ContactBatch:
    """One ContactBatch of the contacts of ``first`` followed by those of ``second`` (same ``R_MH``).

    A Monte Carlo trial evaluates its one error realization on both at once, so the
    qualification and the measurement see the same machine, probe-map and thermal state
    while per-contact (random) draws stay independent.
    """
    if not np.array_equal(first.R_MH, second.R_MH):
        raise ValueError("concatenate_batches: the two batches were recorded with different head mounts (R_MH)")
    cat = np.concatenate
    return ContactBatch(
        tip_center=cat([first.tip_center, second.tip_center]), axes=cat([first.axes, second.axes]),
        direction=cat([first.direction, second.direction]), a_deg=cat([first.a_deg, second.a_deg]),
        b_deg=cat([first.b_deg, second.b_deg]), stylus_length=cat([first.stylus_length, second.stylus_length]),
        tip_diameter=cat([first.tip_diameter, second.tip_diameter]), R_MH=first.R_MH,
        part_origin=cat([first.part_origin, second.part_origin]), R_MP=cat([first.R_MP, second.R_MP]),
    )


def _same_touches(a: SphereQualification, b: SphereQualification) -> bool:
    return a is b or (np.array_equal(a.contacts.tip_center, b.contacts.tip_center)
                      and np.array_equal(a.contacts.direction, b.contacts.direction)
                      and a.setup == b.setup and np.array_equal(a.reference_centre, b.reference_centre))


def distinct_alternatives(alternatives) -> tuple[list, np.ndarray]:
    """The distinct touch sets among qualification alternatives, and each alternative's index among them.

    An alternative listed twice (a weight: equally likely alternatives, one of them twice as
    likely) is touched once by the repeat method: two alternatives are the same when their
    true touches are (same tip centres, probing directions, stylus, angles and reference
    centre).  Order: first appearance.

    Parameters
    ----------
    alternatives : sequence of :class:`SphereQualification`.

    Returns
    -------
    (distinct, which) : the distinct alternatives (list) and ``which`` (len(alternatives),),
        the index of each alternative in ``distinct``.

    Examples
    --------
    >>> n = np.array([[0, 0, 1.0], [1, 0, 0], [0, 1, 0], [-1, 0, 0]])
    >>> batch = ContactBatch(tip_center=0.0137 * n, axes=np.zeros((4, 3)), direction=-n, a_deg=0.0, b_deg=0.0,
    ...                      stylus_length=0.03, tip_diameter=0.002)
    >>> q = SphereQualification(batch, np.zeros(3), 0.0254)
    >>> other = SphereQualification(batch, np.ones(3), 0.0254)
    >>> distinct, which = distinct_alternatives([q, q, other])
    >>> len(distinct), which.tolist()
    (2, [0, 0, 1])
    """
    distinct: list = []
    which = []
    for q in alternatives:
        for j, d in enumerate(distinct):
            if _same_touches(q, d):
                which.append(j)
                break
        else:
            which.append(len(distinct))
            distinct.append(q)
    return distinct, np.array(which, dtype=int)
