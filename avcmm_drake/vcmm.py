"""VirtualCmm: move, probe and crash like the real machine (thesis 4.3, 5.5.2, 5.5.3).

Motion is a straight line in axis space.  Every motion is checked by
conservative advancement: at each step the smallest distance between the
moving crash geometry (ram or arm, head, probe body, stylus shaft and tip) and
the stationary one (table, fixtures, workpiece crash pieces) is asked of the
scene graph, and the tip's distance to the exact workpiece surfaces; no point of
the moving assembly travels further than that distance in one step (the axes
translate it rigidly), so nothing can tunnel through a thin plate whatever the
speed.  A crash stops the motion at the last safe pose and raises CrashError.

Probing follows DMIS PTMEAS: ``probe(point, normal, approach, search, retract)``
with the nominal surface point, the outward normal and distances measured at the
surface.  The tip's contact is found by root finding on the tip-centre signed
distance to the material (conservative steps, then Newton on the exact
distance), so contacts on primitive surfaces are exact to ~1e-15 m.

What the machine reports: each :class:`Contact` keeps the true contact and, beside it, the
tip centre and point the session machine measures (the scenario's ``errors:`` applied when
the contact is made, :class:`avcmm_drake.qualify.SessionErrors`); fits, DMIS and I++ use the
measured values, the Monte Carlo methods the true ones.  Without errors both are equal.

Example
-------
>>> from avcmm_drake import VirtualCmm, load_scenario
>>> cmm = VirtualCmm(load_scenario("examples/scenarios/fn503_ring_gauge.yaml"))
>>> c = cmm.probe([0.25 + 0.0190687, 0.15, 0.0145], [-1, 0, 0])
>>> round(float(c.surface_point[0] - 0.25), 9), [round(float(v), 12) for v in c.direction]
(0.019068675, [1.0, 0.0, 0.0])
>>> bool((c.measured_tip_center == c.tip_center).all())  # no errors: what it measures is the truth
True
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field

import numpy as np

from avcmm_drake.exceptions import CrashError, ProbeMissError, TravelLimitError
from avcmm_drake.machine.contact import FAR, TipQuery, clearance, material_distance
from avcmm_drake.program import AnglesStep, BeginFeature, EndFeature, HitStep, InspectionProgram, MoveStep
from avcmm_drake.scenario import MAX_MEASURE_SPEED, MAX_MOVE_SPEED, Scenario, StylusConfig, check_probe_angles
from avcmm_drake.station import CmmStation, build_station

__all__ = ["VirtualCmm", "Contact", "ProgramResult", "SPEEDS", "PH9_INDEX_TIME"]

# Thesis 5.5.2 and 6.3: manual mode at most 70 mm/s moving and 8 mm/s measuring;
# automatic (CNC) mode 60 and 3 mm/s by default.
SPEEDS = {"automatic": (0.060, 0.003), "manual": (0.070, 0.008)}
# Time of one PH9 index move [s]: an assumption (a motorised head indexes in a few seconds);
# it only enters the simulated time.
PH9_INDEX_TIME = 2.5
# Two crash geometries closer than this are touching [m].
CRASH_TOLERANCE = 1e-7
# Contact refinement stops when |d - r_tip| is below this [m].
CONTACT_TOLERANCE = 1e-14
# First step away from a surface just touched [m]: another surface closer than this to
# the contact point (a sharp inner corner) would not be seen on the way out.
LEAVE_STEP = 1e-5
# A remembered clearance ball is used instead of a new query only if it certifies at least
# this much of the path (or all that is left of it) [m].
REMEMBERED_MIN = 0.5e-3
# Bound on how fast a machine's tip error changes with position [m/m] (the FN503 data of
# errormaps/ change by ~2e-5 m/m: µm over tens of mm); used to stop the contact fixed point.
MACHINE_ERROR_GRADIENT = 1e-4
# Largest single check-free step when nothing is near [m].
MAX_STEP = 0.05
# How far a tool-part pair query looks: it costs more the more geometry lies within its
# reach (on the ring gauge ~60 us within 3 mm, ~400 us within 23 mm, where 20 crash boxes
# are), so it looks QUERY_REACH_FACTOR times the last clearance found, at least
# QUERY_REACH_MIN [m], doubling after one that found nothing (up to MAX_STEP).  Speed only:
# a query certifies min(clearance, reach) whatever the reach.  (The tip's point queries keep
# the full reach: the grazing certificate of a step is bounded by it.)
QUERY_REACH_MIN = 2e-3
QUERY_REACH_FACTOR = 2.0
# ... and at most this many times the part of the path left uncertified (the query at a
# move's end is then as cheap as the nearest one: 16 mm into the ring gauge's bore, 130 us
# looking 16 mm, 54 us looking 2.6 mm, the rest being certified by remembered balls).
NEED_FACTOR = 2.0
# A tip step certified by less than this fraction of the reach is also tried with the
# supporting planes of the convex solids near the tip (a grazing move; machine.contact).
GRAZING_FRACTION = 0.25
# A tip-plane certificate (see _pair_clearance) is moved this far [m] towards the tip: far
# above the rounding of the plane's value (~1e-16 m), far below anything measurable.
PLANE_MARGIN = 1e-12
# On a crash the machine stops this far [m] short of the touching pose, inside the last
# clearance ball, so the stopped pose is free by at least this much.  (Stopping at the last
# query point instead could leave it up to a whole step, tens of mm, before the obstacle.)
STOP_BACKOFF = 1e-6


@dataclass(frozen=True)
class Contact:
    """One recorded probing contact (SI, machine coordinates M): the truth and what the CMM reports.

    The true values (``tip_center``, ``surface_point``, ``normal``) are where the tip really
    touched; the Monte Carlo methods start from them.  The measured values
    (``measured_tip_center``, ``measured_point``) are what the machine reports: the true
    contact with the session machine's errors (:class:`~avcmm_drake.qualify.SessionErrors`),
    the values every fit, DMIS report and I++ point uses.  Without an ``errors:`` section the
    measured tip centre equals the true one bit for bit.

    Attributes
    ----------
    tip_center : TRUE tip-ball centre at contact (also :attr:`true_tip_center`).
    surface_point : TRUE surface point touched (also :attr:`true_point`).
    normal : true outward surface normal at that point.
    direction : unit probing direction, from the last position before contact to the
        contact position (eq 4.38-4.39).
    axes : axis readouts (x, y, z) at contact.
    a_deg, b_deg : probe angles.
    stylus_length, tip_diameter : the stylus.
    workpiece : name of the touched workpiece; geometry : the surface primitive.
    nominal_point, nominal_normal : what the program asked for.
    time : simulated machine time at contact [s].
    measured_tip_center : the tip centre the machine reports (readouts plus nominal probe
        offset of a machine with the session's errors): ``tip_center`` plus the session
        machine's displacement at this contact, drawn when the contact was made.  None for a
        contact taken while a Monte Carlo trial drove the engine (its errors are the trial's,
        applied by the Monte Carlo method, not the session's).
    measured_point : the surface point the machine reports: ``measured_tip_center`` less the
        stored qualification's tip offset, moved by its effective tip radius along
        ``direction`` (the nominal radius and no offset while the stylus and angle are not
        qualified, or in ``ideal`` tip mode); None with ``measured_tip_center``.
    """

    tip_center: np.ndarray
    surface_point: np.ndarray
    normal: np.ndarray
    direction: np.ndarray
    axes: np.ndarray
    a_deg: float
    b_deg: float
    stylus_length: float
    tip_diameter: float
    workpiece: str = ""
    geometry: str = ""
    nominal_point: np.ndarray = field(default_factory=lambda: np.zeros(3))
    nominal_normal: np.ndarray = field(default_factory=lambda: np.zeros(3))
    time: float = 0.0
    measured_tip_center: np.ndarray | None = None
    measured_point: np.ndarray | None = None

    @property
    def true_tip_center(self) -> np.ndarray:
        """The true tip-ball centre at contact (:attr:`tip_center`)."""
        return self.tip_center

    @property
    def true_point(self) -> np.ndarray:
        """The true surface point touched (:attr:`surface_point`)."""
        return self.surface_point


@dataclass(frozen=True)
class ProgramResult:
    """Contacts of a replayed program, in order and grouped by feature name."""

    contacts: list
    features: dict
    feature_steps: dict
    time: float

    def __iter__(self):
        return iter(self.contacts)

    def __len__(self):
        return len(self.contacts)


class _Balls:
    """Balls known free of contact: centres and radii, the newest ``cap`` kept.

    A ball certifies every point strictly inside it.  ``cover`` intersects them all with
    a straight path at once (numpy) and returns the merged parts of the path they cover,
    so a motion asks for the remembered certificates once instead of at every step.  A ball
    may carry planes (``h + n . x > 0``, the tip's exact pairs of a tool-part query, see
    machine.contact.clearance): it then certifies the part of the ball on their free side.
    """

    # Chords are shortened at each end by this many units of rounding (machine epsilon times
    # |t| + r + r^2 / w for a chord of half-length w whose middle is t along the path): the
    # square root could otherwise place an end a little beyond the ball (~1e-17 m, more for a
    # nearly tangent chord).
    ROUNDING = 16 * float(np.finfo(float).eps)  # a Python float: numpy scalars would leak into the loop
    # up to this many balls across the path are cut and merged in plain Python
    FEW = 24
    # with up to this many balls stored, all of cover() runs in plain Python (a fresh machine's
    # first moves: a dozen numpy calls on tiny arrays cost more than the arithmetic)
    SMALL = 8

    def __init__(self, cap: int = 256):
        self.centres = np.empty((cap, 3))
        self.radii = np.empty(cap)
        self.rows: list = []  # (x, y, z, r) of the first SMALL slots, for the plain-Python cover
        self.cap, self.count, self.next = cap, 0, 0
        # slot of each stored centre: a replayed program queries the same points again, and
        # a repeated ball would push a distinct one out of the store
        self.slots: dict = {}
        # cover() results while no ball has changed (a replayed program asks for the same paths)
        self.memo: dict = {}
        # planes of a slot that has any: tuple of (nx, ny, nz, h), free where h + n . x > 0
        self.planes: dict = {}

    def add(self, centre, radius: float, planes: tuple = ()) -> None:
        if radius <= 0:
            return
        key = tuple(centre.tolist())
        slot = self.slots.get(key)
        if slot is not None:
            if radius > self.radii[slot]:  # the same point asked farther: its planes with it
                self.radii[slot] = radius
                if slot < len(self.rows):
                    self.rows[slot] = (*key, float(radius))
                self._set_planes(slot, planes)
                self.memo.clear()
            return
        self.memo.clear()
        slot = self.next
        if self.count == self.cap:
            old = self.centres[slot]
            self.slots.pop((float(old[0]), float(old[1]), float(old[2])), None)
        self.centres[slot] = key
        self.radii[slot] = radius
        self._set_planes(slot, planes)
        if slot < len(self.rows):
            self.rows[slot] = (*key, float(radius))
        elif slot == len(self.rows) and slot < self.SMALL:
            self.rows.append((*key, float(radius)))
        self.slots[key] = slot
        self.next = (slot + 1) % self.cap
        self.count = min(self.count + 1, self.cap)

    def _set_planes(self, slot: int, planes: tuple) -> None:
        if planes:
            self.planes[slot] = planes
        else:
            self.planes.pop(slot, None)

    def cover(self, origin, u, length: float) -> list:
        """Merged open intervals (lo, hi) of s in [0, length] with ``origin + s u`` inside a ball.

        Sorted by ``lo``; two intervals that only touch are not merged (the touching point
        itself is certified by neither).
        """
        key = (origin.tobytes(), u.tobytes(), length)
        known = self.memo.get(key)
        if known is None:
            if len(self.memo) >= self.cap:
                self.memo.clear()
            known = self.memo[key] = self._cover(origin, u, length)
        return known

    def _cover(self, origin, u, length: float) -> list:
        n = self.count
        if n == 0:
            return []
        if n <= self.SMALL:
            return self._cover_few(origin, u, length)
        d = self.centres[:n] - origin
        t = d @ u
        perp = d - np.outer(t, u)
        w2 = self.radii[:n] ** 2 - np.einsum("ij,ij->i", perp, perp)
        idx = np.flatnonzero(w2 > 0.0)
        if idx.size == 0:
            return []
        # the rest in plain Python when few (cheaper than more numpy calls) or any ball has planes
        if idx.size <= self.FEW or (self.planes and not self.planes.keys().isdisjoint(idx.tolist())):
            return self._merge(zip(t[idx].tolist(), w2[idx].tolist(), self.radii[idx].tolist(), idx.tolist(),
                                   strict=True), origin, u, length)
        w = np.sqrt(w2[idx])
        t = t[idx]
        r = self.radii[idx]
        w = w - self.ROUNDING * (np.abs(t) + r + r * r / w)
        lo = t - w
        hi = t + w
        keep = (w > 0.0) & (hi > 0.0) & (lo < length)
        if not keep.any():
            return []
        order = np.argsort(lo[keep], kind="stable")
        lo, hi = lo[keep][order], hi[keep][order]
        # a new component starts where an interval begins at or after the end of all before it
        reach = np.maximum.accumulate(hi)
        start = np.empty(lo.size, dtype=bool)
        start[0] = True
        start[1:] = lo[1:] >= reach[:-1]
        first = np.flatnonzero(start)
        last = np.append(first[1:] - 1, lo.size - 1)
        return list(zip(lo[first].tolist(), reach[last].tolist(), strict=True))


    def _cover_few(self, origin, u, length: float) -> list:
        """cover() of up to SMALL stored balls, in plain Python (the same arithmetic as numpy's)."""
        ox, oy, oz = origin.tolist()
        ux, uy, uz = u.tolist()
        cut = []
        for slot, (x, y, z, r) in enumerate(self.rows[:self.count]):
            dx, dy, dz = x - ox, y - oy, z - oz
            t = dx * ux + dy * uy + dz * uz
            px, py, pz = dx - t * ux, dy - t * uy, dz - t * uz
            w2 = r * r - (px * px + py * py + pz * pz)
            if w2 > 0.0:
                cut.append((t, w2, r, slot))
        return self._merge(cut, origin, u, length) if cut else []

    def _merge(self, cut, origin, u, length: float) -> list:
        """Merged chords of (t, w^2, r, slot) rows: middle t along the path, half-length squared,
        radius, slot (whose planes, if any, clip the chord)."""
        chords = []
        for tk, w2k, r, slot in cut:
            w = math.sqrt(w2k)
            w -= self.ROUNDING * (abs(tk) + r + r * r / w)
            lo, hi = tk - w, tk + w
            planes = self.planes.get(slot) if self.planes else None
            if planes is not None and w > 0.0:
                lo, hi = _clip(planes, origin, u, lo, hi)
            if lo < hi and hi > 0.0 and lo < length:
                chords.append((lo, hi))
        chords.sort()
        merged: list = []
        for lo, hi in chords:
            if merged and lo < merged[-1][1]:
                if hi > merged[-1][1]:
                    merged[-1] = (merged[-1][0], hi)
            else:
                merged.append((lo, hi))
        return merged

def _covered_to(intervals: list, s: float) -> float:
    """End of the interval of ``intervals`` (merged, sorted) that contains ``s`` strictly; ``s`` if none."""
    for a, b in intervals:
        if a >= s:
            break
        if s < b:
            return b
    return s


def _covered_from(intervals: list, s: float) -> float:
    """Start of the interval that contains ``s`` strictly; ``s`` if none."""
    for a, b in intervals:
        if a >= s:
            break
        if s < b:
            return a
    return s


def _clip(planes, origin, u, lo: float, hi: float) -> tuple[float, float]:
    """(lo, hi) cut down to the s of ``origin + s u`` on the free side of every plane (h + n . x > 0)."""
    ox, oy, oz = origin.tolist()
    ux, uy, uz = u.tolist()
    for nx, ny, nz, h in planes:
        a = h + nx * ox + ny * oy + nz * oz  # the plane's value at s = 0
        b = nx * ux + ny * uy + nz * uz  # ... and its rate along the path
        if b > 0.0:
            lo = max(lo, -a / b)
        elif b < 0.0:
            hi = min(hi, a / -b)
        elif a <= 0.0:
            return lo, lo
    return lo, hi


def _finite3(v) -> bool:
    return v.shape == (3,) and all(map(math.isfinite, v.tolist()))


def _norm(v) -> float:
    """Length of a 3-vector of positions (no overflow): numpy.linalg.norm's sqrt(v . v), cheaper."""
    return math.sqrt(float(v @ v))


def _unit(v, what: str) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    if v.shape == (3,) and 1e-100 < max(map(abs, v.tolist())) < 1e100:  # (NaN fails) no overflow
        n2 = float(v @ v)  # numpy.linalg.norm's own sum: the same unit vector to the bit
        if n2 >= 1e-24:  # not a zero vector
            return v / math.sqrt(n2)
    if not _finite3(v):
        raise ValueError(f"{what}={np.asarray(v).tolist()!r} must be a finite 3-vector")
    with np.errstate(over="ignore"):
        n = float(np.linalg.norm(v))
    if not math.isfinite(n):
        raise ValueError(f"{what}={v.tolist()!r} overflows when normalised (its length is inf); "
                         "expected a direction such as a unit vector")  # fmt: skip
    if n < 1e-12:
        raise ValueError(f"{what}={v.tolist()!r} is a zero vector; expected the outward surface normal")
    return v / n


def _point(v, what: str) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    if not _finite3(v):
        raise ValueError(f"{what}={np.asarray(v).tolist()!r} must be a finite point (x, y, z) in metres")
    return v


class VirtualCmm:
    """The scripting API of the virtual machine.

    Parameters
    ----------
    scenario_or_station : a Scenario (a station is built) or a CmmStation.
    meshcat : optional Meshcat for the view (ignored when a station is given).

    The machine state (axes, angles, simulated time, the learn-mode program, the message
    log and the session machine :attr:`session_errors`) lives in this object; the station
    it drives holds none.
    Normals passed to :meth:`probe` are normalised (a zero normal is refused).
    """

    def __init__(self, scenario_or_station: Scenario | CmmStation, meshcat=None):
        if isinstance(scenario_or_station, CmmStation):
            self.station = scenario_or_station
        elif isinstance(scenario_or_station, Scenario):
            self.station = build_station(scenario_or_station, meshcat=meshcat)
        else:
            raise TypeError(
                f"VirtualCmm expects a Scenario or a CmmStation; got {type(scenario_or_station).__name__}"
            )
        self.meshcat = self.station.meshcat
        self.log: list[str] = []
        self.listeners: list = []  # callables(event: str, message: str)
        # Probe qualifications by (stylus length, tip diameter, A, B) (see qualify); they survive
        # reset() and stylus changes, as a CMM's stored tip data do.
        self.qualifications: dict = {}
        from avcmm_drake.qualify import SessionErrors

        # The session machine: one realization of the scenario's errors, applied to every contact
        # when it is made (avcmm_drake/qualify.py, SessionErrors).
        self.session_errors = SessionErrors(self.station)
        self._home()

    # -- state ------------------------------------------------------------------------
    def reset(self) -> None:
        """Home the machine and start a new session on the next machine of the sequence.

        Clears the simulated time, the learn-mode program and the pose trace, and draws the
        next machine realization (:meth:`new_machine`).  The message log is kept (a reset is
        one of its events).  Stored qualifications are kept on a machine without errors; with
        an ``errors:`` section they were measured on the previous machine and are dropped.
        """
        self.new_machine()
        self._home()

    def new_machine(self, seed: int | None = None) -> None:
        """Draw a new session machine: a new realization of the scenario's errors.

        Parameters
        ----------
        seed : the seed of Drake's ``RandomGenerator`` that draws the machine (an integer in
            [0, 2**32)); None for the next machine of the session's sequence.  Machine ``m``
            of the sequence (0 at construction, then +1 for every :meth:`reset` or
            ``new_machine()``) has the seed of :meth:`SessionErrors.sequence_seed`
            ``(random_seed, m)``; a given seed draws that machine and leaves the sequence's
            counter as it is.  :attr:`machine_seed` is the current one.

        Contacts made from now on carry this machine's errors; with an ``errors:`` section
        the stored qualifications (of the previous machine) are dropped.  The axes, angles
        and time are not changed.

        Raises
        ------
        ValueError : a seed that is not an integer in [0, 2**32).
        """
        self.session_errors.new_machine(seed)
        if self.session_errors.model.contributors and self.qualifications:
            self.qualifications.clear()
            self._emit("machine", "new machine realization: the stored qualifications are dropped")

    @property
    def machine_seed(self) -> int:
        """Seed of the Drake ``RandomGenerator`` that drew the session machine.

        ``station.diagram.SetRandomContext(ctx, RandomGenerator(cmm.machine_seed))`` gives
        this machine's realization in any Context of the station.
        """
        return self.session_errors.machine_seed

    def _home(self) -> None:
        """Home the machine; clear the simulated time, the learn-mode program and the pose trace."""
        st = self.station
        self._ctx = st.create_context()
        self._query_ctx = st.scene_graph.GetMyContextFromRoot(self._ctx)
        self._query_port = st.scene_graph.get_query_output_port()
        self._pc = st.plant_context(self._ctx)
        self._axis_joints = st.handles()["axis_joints"]
        self._axis_index = [j.position_start() for j in self._axis_joints]
        self._positions = None  # the plant's positions as last written by _write_axes
        # the axis readouts; _set_axes changes them and _write_axes copies them into the
        # context when something reads it (a tool-part query, the view, an angle change)
        self._q = st.axes(self._ctx)
        self._q_pending = False  # the context's axes differ from _q
        self._pair_guess = MAX_STEP  # reach of the next pair query [m] (_pair_reach)
        # The workpieces are fixed in M, so the tip's distance queries go to a scene graph
        # of their contact primitives alone, anchored in M (machine.contact.TipQuery): no pose
        # update per query, and no crash piece among the results
        self._tip_query = TipQuery(st) if st.parts else None
        self._tip_diagram_context = None  # _tip_ctx, made when first asked for
        self._a, self._b = st.probe_angles(self._ctx)
        self._offset = st.probe_offset(self._a, self._b)
        self.time = 0.0
        self.mode = st.scenario.motion.mode
        self.program = InspectionProgram(stylus=copy.deepcopy(st.scenario.stylus))
        self._feature_stack: list[str] = []
        self.last_event = ""
        # Machine error hook: tip_error(axes) -> actual minus nominal tip position in M
        # [m] for the current head angles and stylus (None = the nominal machine).  The
        # Monte Carlo repeat method sets it to one trial's geometric error realization;
        # contacts are then found where the actual tip touches, while the machine reports
        # the nominal tip of its readouts (Contact.axes + probe offset).  Crash checks use
        # the nominal geometry (the errors are micrometres).
        self.tip_error = None
        # Poses (time, x, y, z, A, B) at the ends of every motion, for playback (animation.py)
        self.trace: list[tuple] = []
        # Remembered distance queries ("balls"): the static scene has no tool-part contact
        # within radius of the axes centre (per head orientation), and no material within
        # radius of the tip centre.  They are facts about the fixed nominal geometry, so
        # they stay valid across moves and program replays of this station.
        self._pair_balls: dict = {}
        self._tip_balls = _Balls()
        self._emit("reset", "machine homed")
        self._log_pose()
        self._publish()

    @property
    def _tip_ctx(self):
        """A scene-graph context of the station whose M never moves (its pose: :attr:`_X_WM`)."""
        if self._tip_diagram_context is None:
            self._tip_diagram_context = self.station.diagram.CreateDefaultContext()
        return self.station.scene_graph.GetMyContextFromRoot(self._tip_diagram_context)

    @property
    def _X_WM(self):
        """Pose of M in the world of :attr:`_tip_ctx`."""
        self._tip_ctx  # noqa: B018 (made if not yet)
        return self.station.X_WM(self._tip_diagram_context)

    @property
    def context(self):
        """The diagram context holding the machine state (read it, do not keep it)."""
        self._write_axes()
        return self._ctx

    def _publish(self) -> None:
        """Send the pose to the view, if there is one."""
        if self.station.meshcat is not None:
            self._write_axes()
            self.station.publish(self._ctx)

    @property
    def axes(self) -> np.ndarray:
        return self._q.copy()

    @property
    def tip_center(self) -> np.ndarray:
        return self.axes + self._offset

    @property
    def probe_angles(self) -> tuple[float, float]:
        return self._a, self._b

    @property
    def stylus(self) -> StylusConfig:
        return self.station.scenario.stylus

    @property
    def move_speed(self) -> float:
        s = self.station.scenario.motion.move_speed or SPEEDS[self.mode][0]
        return min(s, MAX_MOVE_SPEED)

    @property
    def measure_speed(self) -> float:
        s = self.station.scenario.motion.measure_speed or SPEEDS[self.mode][1]
        return min(s, MAX_MEASURE_SPEED)

    def set_mode(self, mode: str) -> None:
        """'automatic' (60/3 mm/s) or 'manual' (70/8 mm/s maxima)."""
        if mode not in SPEEDS:
            raise ValueError(f"mode={mode!r} must be one of {tuple(SPEEDS)}")
        self.mode = mode
        self._emit("mode", f"{mode} mode: move {self.move_speed * 1000:.0f} mm/s, "
                           f"measure {self.measure_speed * 1000:.0f} mm/s")

    def _emit(self, event: str, message: str) -> None:
        line = f"[{self.time:9.3f} s] {event}: {message}"
        self.log.append(line)
        self.last_event = event
        for listener in self.listeners:
            listener(event, message)

    # -- kinematics ---------------------------------------------------------------------
    def _axes_for(self, p_MT, what: str) -> np.ndarray:
        q = np.asarray(p_MT, dtype=float) - self._offset
        lo, hi = self.station.info.lower, self.station.info.upper
        x, y, z = q.tolist()
        if (lo[0] - 1e-12 <= x <= hi[0] + 1e-12 and lo[1] - 1e-12 <= y <= hi[1] + 1e-12
                and lo[2] - 1e-12 <= z <= hi[2] + 1e-12):
            return q  # within the travel (NaN fails every comparison)
        return self.station.check_axes(q, what=what)  # raises, naming the axis

    def _set_axes(self, q) -> None:
        # q is always checked against the travel before a motion starts.  Only the readouts
        # change here: a motion whose path is certified by remembered or point queries needs
        # no context write at all, so the context is written when it is read (_write_axes).
        self._q = np.array(q, dtype=float)
        self._q_pending = True

    def _write_axes(self) -> None:
        """Write the readouts into the context if they changed since it was last written."""
        if not self._q_pending:
            return
        # One SetPositions on a kept copy of the plant's positions instead of a context write
        # per joint; the copy is dropped whenever the head angles are written
        # (_set_angles_raw, the swing).
        pos = self._positions
        if pos is None:
            pos = self._positions = self.station.plant.GetPositions(self._pc).copy()
        pos[self._axis_index] = self._q
        self.station.plant.SetPositions(self._pc, pos)
        self._q_pending = False

    def _query(self):
        """The scene graph's query object at the current axes and angles."""
        self._write_axes()
        return self._query_port.Eval(self._query_ctx)

    def _tip_hit(self, p_M, reach: float):
        if self._tip_query is None:
            return FAR
        return self._tip_query.distance(p_M, self.station.tip_radius + reach + 1e-6)

    # -- motion -------------------------------------------------------------------------
    def _pair_reach(self, remaining: float, need: float = math.inf) -> float:
        """How far [m] the next pair query looks: the rest of the path, at most MAX_STEP and
        at most a few times the last clearance found (see QUERY_REACH_MIN), and at most
        NEED_FACTOR times ``need``, the part of the path no certificate covers yet (but at
        least QUERY_REACH_MIN: nearer than that a query costs the same whatever its reach)."""
        return min(remaining, self._pair_guess, max(QUERY_REACH_MIN, NEED_FACTOR * need))

    def _pair_clearance(self, q, u, reach: float):
        """Tool-to-part clearance with the axes at ``q``; remembered as a certificate.

        Returns (clearance, how far the axes are certified to move from ``q`` along the unit
        ``u``, how far along ``-u``): the ball of the pairs the query measured (at most its reach)
        cut by the planes of the tip's exact pairs (machine.contact.clearance), so a pair the
        path runs parallel to (the table under the tip) does not shorten the step.
        """
        self._set_axes(q)
        cl = clearance(self.station, self._query(), reach, tip_planes=True)
        if math.isfinite(cl.distance):
            self._pair_guess = min(max(QUERY_REACH_MIN, QUERY_REACH_FACTOR * cl.distance), MAX_STEP)
        else:  # nothing within reach: look twice as far next time
            self._pair_guess = min(max(self._pair_guess, 2.0 * reach), MAX_STEP)
        ball = min(cl.others, reach)
        ahead = behind = ball
        planes = []
        if cl.distance > CRASH_TOLERANCE:
            for n, d in cl.planes:
                free = d - PLANE_MARGIN
                rate = float(n @ u)  # the plane's value grows at this rate along u
                if rate < 0.0:
                    ahead = min(ahead, free / -rate)
                elif rate > 0.0:
                    behind = min(behind, free / rate)
                nx, ny, nz = n.tolist()
                planes.append((nx, ny, nz, free - float(n @ q)))
        else:  # touching: no planes, the distance is the certificate
            ahead = behind = ball = max(cl.distance, 0.0) if math.isfinite(cl.distance) else reach
        self._pair_store().add(q, ball, tuple(planes))
        return cl, ahead, behind

    def _tip_gap(self, p_M, reach: float):
        """(hit, gap = distance - r_tip) of the tip at ``p_M``; remembered as a certificate."""
        hit = self._tip_hit(p_M, reach)
        gap = hit.distance - self.station.tip_radius
        if math.isfinite(gap):
            self._tip_balls.add(p_M, gap)
        else:
            self._tip_balls.add(p_M, reach)
            gap = reach
        return hit, gap

    def _tip_free_travel(self, p_M, u, reach: float) -> float:
        """Certified free travel of the tip along ``u`` from ``p_M`` (machine.contact.tip_free_travel)."""
        if self._tip_query is None:
            return reach
        r = self.station.tip_radius
        return self._tip_query.free_travel(p_M, u, r, r + reach + 1e-6)

    def _pair_store(self) -> "_Balls":
        store = self._pair_balls.get((self._a, self._b))
        if store is None:
            store = self._pair_balls[(self._a, self._b)] = _Balls()
        return store

    def _travel(self, q1, speed: float, kind: str, leave_normal=None, start_hit=None):
        """Move the axes in a straight line to ``q1`` with crash checks.

        Conservative advancement on two certificates along the path: [0, front] and
        [back, L] are known free of tool-part contact (pairs) and of tip-material
        contact (tip), from distance queries at the path's points (a query at s with
        clearance c frees [s - c, s + c], since every moving point translates with
        the axes) and from the chords the balls remembered from earlier queries cut out
        of the path (one numpy pass per motion, ``_Balls.cover``).  A query at the end
        of the path (except when searching) covers most of a short move at once.

        kind: "move" (any tip contact is a crash), "search" (a tip contact ends the
        motion and is returned as (tip, hit, previous tip)), "leave" (the tip may start
        in contact with the surface whose outward normal is ``leave_normal``).
        start_hit: optional (p_M, SurfaceHit) of a tip query already made at (within
        1e-15 m of) the start, used instead of asking again (the contact a probe leaves).
        Returns None when the end is reached.
        """
        q0 = self.axes
        delta = q1 - q0
        length = _norm(delta)
        if length == 0.0:
            return None
        u = delta / length
        tip0 = q0 + self._offset
        tip1 = q1 + self._offset
        pairs = self._pair_store()
        pair_cover = pairs.cover(q0, u, length)
        # A search steps on its own tip queries only, from a query at its start: where it
        # first sees the surface, and so the contact its Newton converges to (to the last
        # bit), must not depend on what the machine did before (a Monte Carlo trial gives
        # the same numbers on a fresh engine, e.g. on another worker, as on a used one).
        tip_cover = [] if kind == "search" else self._tip_balls.cover(tip0, u, length)
        if tip_cover and _covered_to(tip_cover, 0.0) > length and _covered_to(pair_cover, 0.0) > length:
            # one remembered ball of each kind holds the whole path (a replayed program's moves)
            self._set_axes(q1)
            self.time += length / speed
            self._log_pose()
            return None
        # a remembered chord is used instead of a new query only if it frees enough of the
        # path: a small one would only make small steps, where a fresh query frees much more
        enough_end = min(length, REMEMBERED_MIN)
        pair_back = _covered_from(pair_cover, length)
        pair_back = pair_back if length - pair_back > enough_end else math.inf
        tip_back = _covered_from(tip_cover, length)
        tip_back = tip_back if length - tip_back > enough_end else math.inf
        if kind != "search":  # a search looks for the first contact up to and including its end
            if pair_back == math.inf:
                # it need look no further than the remembered chords leave uncertified (a little
                # more, so the two overlap): a pair query costs more the farther it looks
                need = length - _covered_to(pair_cover, 0.0)
                cl, _, c = self._pair_clearance(q1, u, self._pair_reach(length, need) + 1e-6)
                if cl.distance > CRASH_TOLERANCE:
                    pair_back = length - c
            if tip_back == math.inf:
                hit, gap = self._tip_gap(tip1, min(length, MAX_STEP))
                if gap > CRASH_TOLERANCE:
                    tip_back = length - gap
        else:
            tip_back = math.inf
        pair_front = tip_front = 0.0
        s, s_safe = 0.0, 0.0
        tip_prev = tip0
        while True:
            if s >= pair_back:
                pair_front = length  # the rest of the path is certified from the end
            if s >= tip_back:
                tip_front = length
            if s >= pair_front and s < pair_back:
                known = _covered_to(pair_cover, s)
                if known - s > min(length - s, REMEMBERED_MIN):
                    pair_front = known
            if s >= pair_front and s < pair_back:
                q = q0 + u * s
                cl, c, _ = self._pair_clearance(q, u, self._pair_reach(length - s, pair_back - s) + 1e-6)
                if cl.distance <= CRASH_TOLERANCE:
                    # Distances to convex meshes (FCL's GJK) can be ~20 um too large near
                    # contact, so the last step may have overshot: keep the backed-off stop only
                    # if it is free itself, else stop at the last certified point.  When the
                    # touching pair is one Drake measures exactly (the tip on a tip plane, which
                    # can take the step to the contact at once on a grazing approach, where the
                    # pose STOP_BACKOFF back along the path may still touch), back off twice as
                    # far each time instead.
                    exact = cl.others > cl.distance
                    back = STOP_BACKOFF
                    s_stop = max(s_safe, s - back)
                    while s_stop > s_safe:
                        self._set_axes(q0 + u * s_stop)
                        if clearance(self.station, self._query(), 1e-3).distance > CRASH_TOLERANCE:
                            break
                        back *= 2.0
                        s_stop = max(s_safe, s - back) if exact else s_safe
                    self._stop_at(q0 + u * s_stop, s_stop, speed)
                    raise self._crash(cl.tool_body, cl.part_body, cl.tool_geometry, cl.part_geometry)
                pair_front = s + c
            at_search_end = kind == "search" and s >= length  # a surface exactly at the end counts
            if s >= tip_front and s < tip_back and not at_search_end:
                known = _covered_to(tip_cover, s)
                if known - s > min(length - s, REMEMBERED_MIN):
                    tip_front = known
            if (s >= tip_front or at_search_end) and s < tip_back:
                tip = tip0 + u * s
                reach = min(length - s, MAX_STEP)
                off = math.dist(start_hit[0], tip) if s == 0.0 and start_hit is not None else math.inf
                if off <= 1e-15:  # the distance is 1-Lipschitz: the gap here is at least this
                    hit = start_hit[1]
                    gap = hit.distance - self.station.tip_radius - off
                else:
                    hit, gap = self._tip_gap(tip, reach)
                # With no surface within reach (hit.distance = inf) the gap is the reach,
                # which is tiny on the last few nm of a path: free space, not a contact.
                if math.isfinite(hit.distance) and gap <= CRASH_TOLERANCE:
                    if kind == "search":
                        tip, hit, actual = self._refine_contact(tip0, u, s, hit)
                        self._set_axes(tip - self._offset)
                        self.time += _norm(tip - tip0) / speed
                        self._log_pose()
                        return actual, hit, tip_prev
                    if kind == "leave" and leave_normal is not None and float(hit.normal_M @ u) > 0:
                        gap = LEAVE_STEP  # moving away from the surface just touched
                    else:
                        s_stop = max(s_safe, s - STOP_BACKOFF)
                        self._stop_at(q0 + u * s_stop, s_stop, speed)
                        raise self._crash("stylus", hit.workpiece, "stylus_tip", hit.geometry)
                if gap < GRAZING_FRACTION * reach and kind != "search" and (
                        _covered_to(tip_cover, s + gap) - (s + gap) <= min(length - s - gap, REMEMBERED_MIN)):
                    # near a surface but maybe moving along it (and no remembered chord goes on
                    # from the gap's end): the supporting planes of the convex solids certify
                    # more than the ball of the gap (machine.contact)
                    gap = max(gap, self._tip_free_travel(tip, u, reach))
                tip_front = s + gap
            pairs_done = pair_front >= pair_back or pair_front >= length
            tips_done = tip_front >= tip_back or (
                tip_front > length + CRASH_TOLERANCE if kind == "search" else tip_front >= length)
            if s >= length or (pairs_done and tips_done):
                break
            s_safe = s
            tip_prev = tip0 + u * s
            nxt = []
            if not pairs_done:
                nxt.append(pair_front)
            if not tips_done:
                nxt.append(tip_front)
            s = min(max(min(nxt), s + 1e-12), length)
        self._set_axes(q1)
        self.time += length / speed
        self._log_pose()
        return None

    def _log_pose(self) -> None:
        """Append the current pose to :attr:`trace` (time, x, y, z, A, B)."""
        self.trace.append((self.time, *self._q, self._a, self._b))

    def _stop_at(self, q, travelled: float, speed: float) -> None:
        self._set_axes(q)
        self.time += travelled / speed
        self._log_pose()
        self._publish()

    def _crash(self, body_a, body_b, geom_a, geom_b) -> CrashError:
        err = CrashError(body_a, body_b, self.axes, geometry_a=geom_a, geometry_b=geom_b)
        self._emit("crash", str(err).removeprefix("crash: "))
        return err

    def _refine_contact(self, tip0, u, s, hit):
        """Newton on g(s) = d(tip0 + s u + e) - r_tip from a point at or just before contact.

        ``e`` is the machine's tip error at the contact axes (zero for the nominal
        machine; see :attr:`tip_error`), found by a fixed-point iteration around the
        Newton solve.  Returns (nominal tip, hit, actual tip).
        """
        r_tip = self.station.tip_radius
        e = np.zeros(3)
        s_e = None  # where e was evaluated
        for _outer in range(6):
            for _ in range(8):
                g = hit.distance - r_tip
                slope = float(hit.normal_M @ u)
                if abs(g) <= CONTACT_TOLERANCE or slope >= -1e-12:
                    break
                s = s - g / slope
                hit = self._tip_hit(tip0 + u * s + e, 1e-4)
            if self.tip_error is None:
                break
            # e at the new contact differs from e at s_e by at most G |s - s_e|, and the
            # contact moves by about as much: accept once that bound is below 1 nm
            if s_e is not None and MACHINE_ERROR_GRADIENT * abs(s - s_e) <= 1e-9:
                break
            e = np.asarray(self.tip_error(tip0 + u * s - self._offset), dtype=float)
            s_e = s
            hit = self._tip_hit(tip0 + u * s + e, 1e-4)
        return tip0 + u * s, hit, tip0 + u * s + e

    def move_to(self, p_M, speed: float | None = None) -> None:
        """Move the tip centre to ``p_M`` (machine coordinates, m) in a straight line, like GOTO.

        Raises TravelLimitError for a target out of reach, CrashError when anything
        touches on the way (the machine stops at the last safe pose).
        """
        p_M = _point(p_M, "move_to target p_M")
        speed = self._speed(speed, self.move_speed, MAX_MOVE_SPEED, "speed")
        q1 = self._axes_for(p_M, f"move_to target {np.round(p_M * 1000, 3).tolist()} mm")
        self._travel(q1, speed, "move")
        self.program.steps.append(MoveStep(target=[float(v) for v in p_M]))
        self._emit("move", f"at tip {np.round(self.tip_center * 1000, 3).tolist()} mm")
        self._publish()

    @staticmethod
    def _speed(value, default, maximum, name):
        if value is None:
            return default
        if not (math.isfinite(value) and 0 < value <= maximum):
            raise ValueError(f"{name}={value!r} must be in (0, {maximum}] m/s")
        return float(value)

    def probe(self, point, normal, approach: float | None = None, search: float | None = None,
              retract: float | None = None) -> Contact:
        """One probing hit (DMIS PTMEAS): approach, search at measuring speed, retract.

        Parameters
        ----------
        point : nominal surface point (M, m).
        normal : outward surface normal (normalised here; zero is refused).
        approach, search, retract : distances at the surface [m] (defaults from the
            scenario's ``motion``): the tip stops ``approach`` off the surface, searches
            up to ``search`` beyond the nominal point, and backs off ``retract``.

        Returns
        -------
        Contact : the true contact and what the session machine measured there
            (``measured_tip_center``, ``measured_point``).

        Raises
        ------
        ProbeMissError : no surface within the search.
        CrashError : anything but the tip touched, or the approach path was blocked.
        TravelLimitError : a position out of reach at these probe angles.
        ValueError : bad arguments, or no workpiece loaded.
        """
        m = self.station.scenario.motion
        point = _point(point, "probe point")
        n = _unit(normal, "probe normal")
        distances = {}
        for name, value, default in (("approach", approach, m.approach), ("search", search, m.search),
                                     ("retract", retract, m.retract)):
            value = default if value is None else float(value)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name}={value!r} must be zero or a positive distance in metres")
            distances[name] = value
        if not any(p.kind == "workpiece" for p in self.station.parts):
            raise ValueError("probing needs a workpiece: the scenario has none loaded")
        r = self.station.tip_radius
        start = point + (distances["approach"] + r) * n
        end = point + (r - distances["search"]) * n
        q_start = self._axes_for(start, "probe approach point")
        q_end = self._axes_for(end, "probe search end")
        self._travel(q_start, self.move_speed, "move")
        found = self._travel(q_end, self.measure_speed, "search")
        if found is None:
            err = ProbeMissError(point, n, distances["search"])
            self._emit("miss", str(err))
            self._publish()
            raise err
        tip, hit, tip_prev = found  # tip: the actual tip centre at contact
        # eq 4.38-4.39: from the last position before contact to the contact; both lie on
        # the search line, so this is the line's direction exactly
        direction = (end - start) / _norm(end - start)
        contact = self._measure(dict(
            tip_center=tip.copy(), surface_point=hit.point_M.copy(), normal=hit.normal_M.copy(),
            direction=direction, axes=self.axes, a_deg=self._a, b_deg=self._b,
            stylus_length=self.stylus.length, tip_diameter=self.stylus.tip_diameter,
            workpiece=hit.workpiece, geometry=hit.geometry, nominal_point=point.copy(),
            nominal_normal=n.copy(), time=self.time,
        ))
        self._emit("contact", f"{hit.workpiece} at {np.round(hit.point_M * 1000, 4).tolist()} mm")
        q_back = self._axes_for(self.tip_center + distances["retract"] * n, "probe retract point")
        self._travel(q_back, self.move_speed, "leave", leave_normal=hit.normal_M, start_hit=(tip, hit))
        self.program.steps.append(HitStep(point=[float(v) for v in point], normal=[float(v) for v in n],
                                          **distances))
        self._publish()
        return contact

    def _measure(self, fields: dict) -> Contact:
        """The Contact of ``fields`` (the true contact) with what the machine reports: the session
        machine's measured tip centre (:meth:`SessionErrors.measure`) and the measured point."""
        contact = Contact(**fields)
        tip = self.session_errors.measure(contact)
        if tip is None:
            return contact
        offset, r_tip = None, contact.tip_diameter / 2
        if self.qualifications and self.station.scenario.qualification.tip != "ideal":
            from avcmm_drake.qualify import setup_key

            q = self.qualifications.get(setup_key(contact.stylus_length, contact.tip_diameter, contact.a_deg,
                                                  contact.b_deg))
            if q is not None:
                offset, r_tip = q.offset, q.tip_radius
        base = tip if offset is None else tip - offset
        # built again rather than dataclasses.replace: half the cost
        return Contact(**fields, measured_tip_center=tip, measured_point=base + r_tip * contact.direction)

    def set_probe_angles(self, a_deg: float, b_deg: float) -> None:
        """Index the head to (A, B) degrees, checking the swing of head, probe and stylus.

        The rotation is swept by conservative advancement (no point of the rotating
        assembly moves further than the clearance in one step); a collision stops it at
        the last safe angles and raises CrashError.
        """
        st = self.station
        check_probe_angles(float(a_deg), float(b_deg), st.scenario.probe.head)
        a0, b0 = self._a, self._b
        a1, b1 = float(a_deg), float(b_deg)
        total = math.radians(abs(a1 - a0) + abs(b1 - b0))
        rho = st.info.probe_face_offset + self.stylus.length + st.tip_radius
        t, t_safe = 0.0, 0.0
        q = self.axes
        while total > 0:
            a, b = a0 + t * (a1 - a0), b0 + t * (b1 - b0)
            # intermediate angles of the swing are off the PH9 grid: set the joints directly
            pc = st.plant_context(self._ctx)
            st.handles()["a_joint"].set_angle(pc, math.radians(a))
            st.handles()["b_joint"].set_angle(pc, math.radians(b))
            self._positions = None
            offset = st.probe_offset(a, b)
            cl = clearance(st, self._query(), MAX_STEP)
            hit = self._tip_hit(q + offset, MAX_STEP)
            # Both queries only see MAX_STEP far: nothing found (inf) certifies MAX_STEP, not
            # the whole swing (an uncapped inf jumped to the end, through anything in between).
            gap = min(cl.distance, hit.distance - st.tip_radius, MAX_STEP)
            if gap <= CRASH_TOLERANCE:
                # no point of the swinging assembly moves more than rho * total * dt
                t_stop = max(t_safe, t - STOP_BACKOFF / (rho * total))
                self._set_angles_raw(a0 + t_stop * (a1 - a0), b0 + t_stop * (b1 - b0))
                if t_stop > t_safe and clearance(st, self._query(), 1e-3).distance <= CRASH_TOLERANCE:
                    # overshot on a too-large convex-mesh distance (see _travel): last certified
                    self._set_angles_raw(a0 + t_safe * (a1 - a0), b0 + t_safe * (b1 - b0))
                if cl.distance <= hit.distance - st.tip_radius:
                    raise self._crash(cl.tool_body, cl.part_body, cl.tool_geometry, cl.part_geometry)
                raise self._crash("stylus", hit.workpiece, "stylus_tip", hit.geometry)
            if t >= 1.0:
                break
            t_safe = t
            t = min(1.0, t + gap / (rho * total))
        self._set_angles_raw(a1, b1)
        if total > 0:
            self.time += PH9_INDEX_TIME
            self._log_pose()
        self.program.steps.append(AnglesStep(a_deg=a1, b_deg=b1))
        self._emit("angles", f"A={a1:g} B={b1:g}")
        self._publish()

    def _set_angles_raw(self, a, b) -> None:
        st = self.station
        pc = st.plant_context(self._ctx)
        st.handles()["a_joint"].set_angle(pc, math.radians(a))
        st.handles()["b_joint"].set_angle(pc, math.radians(b))
        self._positions = None
        self._a, self._b = float(a), float(b)
        self._offset = st.probe_offset(a, b)

    def set_stylus(self, length: float, tip_diameter: float, shaft_diameter: float | None = None) -> None:
        """Change the stylus: the station is rebuilt with it, the machine keeps its axes and angles.

        Raises ValueError (and keeps the old stylus) when the new one would touch anything at
        the current pose, or when its sizes are invalid.
        """
        scenario = copy.deepcopy(self.station.scenario)
        scenario.stylus = StylusConfig(length=float(length), tip_diameter=float(tip_diameter),
                                       shaft_diameter=float(shaft_diameter if shaft_diameter is not None
                                                            else scenario.stylus.shaft_diameter))
        scenario.probe.a_deg, scenario.probe.b_deg = self._a, self._b
        axes, t, program, log, trace = self.axes, self.time, self.program, self.log, self.trace
        station = build_station(scenario, meshcat=self.meshcat)
        self._check_pose_free(station, axes)
        if self.meshcat is not None:
            self.meshcat.Delete()
        self.station = station
        self.session_errors.rebind(station)  # the same machine (a stylus change is no new machine)
        self._home()
        self._set_axes(axes)
        self.time, self.log, self.trace = t, log, trace
        self.program = program
        self._emit("stylus", f"L={length * 1000:g} mm, tip Ø{tip_diameter * 1000:g} mm")

    @staticmethod
    def _check_pose_free(station: CmmStation, axes) -> None:
        """Raise ValueError (changing nothing) if ``station`` touches anything at ``axes``."""
        ctx = station.create_context()
        station.set_axes(ctx, axes)
        query = station.scene_graph.get_query_output_port().Eval(station.scene_graph.GetMyContextFromRoot(ctx))
        cl = clearance(station, query, 1e-3)
        if cl.distance <= CRASH_TOLERANCE:
            raise ValueError(f"the new stylus would touch: {cl.tool_body} ({cl.tool_geometry}) meets {cl.part_body} "
                             f"({cl.part_geometry}) at the current axes; move away first")
        if station.parts:
            hit = material_distance(station, query, station.X_WM(ctx), station.tip_center(ctx),
                                    station.tip_radius + 1e-3)
            if hit.distance - station.tip_radius <= CRASH_TOLERANCE:
                raise ValueError(f"the new stylus's tip would touch {hit.workpiece} at the current axes; "
                                 "move away first")

    # -- qualification ----------------------------------------------------------------
    def qualify(self, pattern: str | None = None, *, start_longitude_deg: float | None = None,
                points_deg=None, level_deg: float | None = None):
        """Qualify the current stylus and head angles on the scenario's reference sphere.

        Touches the sphere in the pattern (default: the scenario's ``qualification``; see
        :func:`avcmm_drake.metrology.qualification.qualification_pattern`) with real moves and
        crash checks, fits the measured tip centres (the scenario's errors, through
        :attr:`session_errors`) and stores the effective tip radius and tip-centre offset for
        this stylus and angle, replacing an earlier one.  Returns the
        :class:`~avcmm_drake.qualify.Qualification`.

        Raises
        ------
        ValueError : no reference sphere in the scenario, a bad pattern, or a calibrated
            diameter that does not match the simulated sphere.
        CrashError, ProbeMissError, TravelLimitError : as for the moves and hits.
        """
        from avcmm_drake.qualify import qualify

        q = qualify(self, pattern=pattern, start_longitude_deg=start_longitude_deg, points_deg=points_deg,
                    level_deg=level_deg)
        self.qualifications[q.key] = q
        self._emit("qualify", f"L={q.stylus_length * 1000:g} mm Ø{q.tip_diameter * 1000:g} mm A={q.a_deg:g} "
                              f"B={q.b_deg:g}: effective tip Ø{2 * q.tip_radius * 1000:.6f} mm, offset "
                              f"{np.round(q.offset * 1e6, 3).tolist()} µm ({q.pattern}-point pattern)")
        return q

    def qualification_for(self, contacts):
        """The stored qualification of the contacts' stylus and angle (None in ``ideal`` tip mode).

        Raises ValueError when the contacts mix styli or angles, or when theirs is not qualified.
        """
        from avcmm_drake.qualify import setup_key

        keys = {setup_key(c.stylus_length, c.tip_diameter, c.a_deg, c.b_deg) for c in contacts}
        if len(keys) != 1:
            raise ValueError(f"the contacts were taken with {len(keys)} stylus/angle setups; a feature is "
                             "compensated with one qualification")
        if self.station.scenario.qualification.tip == "ideal":
            return None
        (key,) = keys
        if key not in self.qualifications:
            L, d, a, b = key
            raise ValueError(
                f"stylus L={L * 1000:g} mm Ø{d * 1000:g} mm at A={a:g} B={b:g} is not qualified: call qualify() "
                "with it on the reference sphere first, or set qualification.tip: ideal for the nominal tip"
            )
        return self.qualifications[key]

    def compensation(self, contacts) -> tuple[np.ndarray, float]:
        """Measured tip centres (n, 3) as the CMM software reports them, and the tip radius to use.

        The contacts' stored measured tip centres (``Contact.measured_tip_center``, made by the
        session machine when each contact was made; :meth:`SessionErrors.measured`) corrected by
        the qualification's tip offset, and its effective tip radius; in ``ideal`` tip mode the
        measured points and the nominal radius.  The one seam every feature fit (calc, DMIS) and
        I++ point goes through; reading it again gives the same points.
        """
        contacts = list(contacts)
        q = self.qualification_for(contacts)
        tips = self.session_errors.measured(contacts)
        if q is None:
            return tips, contacts[0].tip_diameter / 2
        return tips - q.offset, q.tip_radius

    # -- features and programs -------------------------------------------------------
    def calc(self, kind: str, contacts, *, side: str | None = None):
        """Fit a feature to recorded contacts and compensate the tip: the surface feature.

        Parameters
        ----------
        kind : "plane", "circle", "sphere", "cylinder" or "cone" (least squares, thesis 4.5).
        contacts : the feature's Contacts (e.g. ``replay(program).features[name]``).
        side : "inner" (bore, hole) or "outer" (boss, ball); default from the contacts: the
            surface normals point towards the feature's axis or centre for an inner one.

        The points are the measured ones with the stored qualification of the contacts' stylus
        and angle (:meth:`compensation`).  Returns the fit result of
        :mod:`avcmm_drake.metrology.fitting` describing the surface (a plane's normal points out
        of the material).

        Raises ValueError for an unknown kind, too few contacts, or an unqualified stylus/angle
        (unless the scenario's ``qualification.tip`` is ``ideal``).
        """
        from avcmm_drake.metrology import fitting

        kinds = {"plane": fitting.fit_plane, "circle": fitting.fit_circle, "sphere": fitting.fit_sphere,
                 "cylinder": fitting.fit_cylinder, "cone": fitting.fit_cone}
        if kind not in kinds:
            raise ValueError(f"calc: kind={kind!r} is not one of {tuple(kinds)}")
        contacts = list(contacts)
        if not contacts:
            raise ValueError("calc: no contacts to fit")
        tips, r_tip = self.compensation(contacts)
        normals = np.array([c.normal for c in contacts])
        if kind == "plane":
            return fitting.compensate_tip(fitting.fit_plane(tips, hint=normals.mean(axis=0)), r_tip)
        fit = kinds[kind](tips)
        if side is None:
            centre = getattr(fit, "center", None)
            if centre is None:  # cylinder, cone: the foot of each tip on the axis
                a = fit.axis
                rel = tips - fit.point
                centre = fit.point + np.outer(rel @ a, a)
            inward = np.einsum("ij,ij->i", normals, centre - tips)
            side = "inner" if float(np.mean(inward)) > 0 else "outer"
        return fitting.compensate_tip(fit, r_tip, side)

    def begin_feature(self, name: str, kind: str, *, inner: bool = False, nominal=()) -> None:
        """Start recording a feature (learn mode)."""
        step = BeginFeature(name=name, kind=kind, inner=bool(inner), nominal=[float(v) for v in nominal])
        InspectionProgram(steps=[step, EndFeature(name=name)]).validate()
        self.program.steps.append(step)
        self._feature_stack.append(name)

    def end_feature(self) -> None:
        if not self._feature_stack:
            raise ValueError("end_feature: no feature is open")
        self.program.steps.append(EndFeature(name=self._feature_stack.pop()))

    def replay(self, program: InspectionProgram) -> ProgramResult:
        """Run a program through this machine (repeat mode).

        The stylus must be the one the program was taught with.  A crash or miss stops
        the program; the error names the step index.  The learn-mode program is not
        extended by a replay.
        """
        program.validate()
        s, p = self.stylus, program.stylus
        if (abs(s.length - p.length) > 1e-9 or abs(s.tip_diameter - p.tip_diameter) > 1e-9):
            raise ValueError(
                f"program {program.name!r} was taught with stylus L={p.length * 1000:g} mm "
                f"Ø{p.tip_diameter * 1000:g} mm; the machine has L={s.length * 1000:g} mm "
                f"Ø{s.tip_diameter * 1000:g} mm"
            )
        saved = self.program
        self.program = InspectionProgram(stylus=copy.deepcopy(s))
        contacts, features, feature_steps, open_ = [], {}, {}, []
        t0 = self.time
        try:
            for i, step in enumerate(program.steps):
                try:
                    if isinstance(step, MoveStep):
                        self.move_to(step.target)
                    elif isinstance(step, HitStep):
                        c = self.probe(step.point, step.normal, step.approach, step.search, step.retract)
                        contacts.append(c)
                        for name in open_:
                            features[name].append(c)
                    elif isinstance(step, AnglesStep):
                        self.set_probe_angles(step.a_deg, step.b_deg)
                    elif isinstance(step, BeginFeature):
                        open_.append(step.name)
                        features[step.name] = []
                        feature_steps[step.name] = step
                    elif isinstance(step, EndFeature):
                        open_.remove(step.name)
                except (CrashError, ProbeMissError, TravelLimitError) as e:
                    raise e.at_step(i) from None
        finally:
            self.program = saved
        return ProgramResult(contacts=contacts, features=features, feature_steps=feature_steps,
                             time=self.time - t0)
