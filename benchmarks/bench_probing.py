"""Speed of the probing engine: one probing hit, and the 4-point ring program in repeat mode.

Printed side by side, measured in the same run (no visualisation):

- the median wall time of one ``VirtualCmm.probe`` hit (approach move, search at
  measuring speed with the exact contact, retract) on the ring-gauge bore
  (target <= 0.5 ms), in a long run (later hits reuse remembered clearance balls) and
  on a fresh machine for every hit (cold; with the tool-part and tip distance queries a cold
  hit makes, counted on the machine's query calls); and the same hit by the fixed-step engine a
  competent user would write (``FixedStepCmm``): the axes advance in fixed steps with a
  full collision query at each (``HasCollisions`` over the crash geometry and the tip's
  distance to the contact surfaces), 1 mm steps while the tip is more than 1 mm from
  every surface and 0.01 mm steps within that, and the contact is solved exactly
  (Newton on the tip's signed distance from the last free step, as the engine does), so
  both reach the same exactness; the ratio of the two;
- 4-point ring programs (thesis Fig 6.6, setup 1 of Table 6.3) replayed per second,
  and the same program driven by the fixed-step engine.

The figures are printed, nothing is asserted (speed targets are benchmarks, not tests).

Run: .venv/bin/python benchmarks/bench_probing.py
"""

from __future__ import annotations

import statistics
import time

import numpy as np

from avcmm_drake import VirtualCmm, build_station
from avcmm_drake.machine.contact import material_distance
from avcmm_drake.program import AnglesStep, HitStep, MoveStep
from avcmm_drake.studies.ring_gauge_setups import RING_BORE, ring_program, ring_scenario

SUB_STEP = 1e-5  # m, the fixed-step reference's step near a surface (0.01 mm)
COARSE_STEP = 1e-3  # m, its step in free space: the tip is farther than this from every surface
CONTACT_TOLERANCE = 1e-14  # m, |d - r_tip| at the solved contact (the engine's)
HITS = 400
REPLAYS = 300
COLD_HITS = 40
REFERENCE_HITS = 40
REFERENCE_REPLAYS = 5
ROUNDS = 4


class FixedStepCmm:
    """The fixed-step engine: coarse steps in free space, fine ones near surfaces, exact contact.

    Motion is the same straight line in axis space as VirtualCmm's.  At each step the
    scene graph is asked whether any crash-geometry pair collides and how far the tip is
    from the contact surfaces; the next step is COARSE_STEP if that distance exceeds it
    (the tip cannot reach a surface within the step) and SUB_STEP otherwise.  Moving, a tip
    contact is a crash; searching, the first touching step brackets the contact, which is
    then solved by Newton on the tip's signed distance from the last free step.  (Being
    boolean, the crash query cannot tell how near the shaft or the probe body is, so their
    steps stay coarse: a crash piece thinner than 1 mm could be stepped over.)
    """

    def __init__(self, station, a_deg, b_deg):
        self.st = station
        self.ctx = station.create_context()
        station.set_probe_angles(self.ctx, a_deg, b_deg)
        self.sg_ctx = station.scene_graph.GetMyContextFromRoot(self.ctx)
        self.X_WM = station.X_WM(self.ctx)
        self.offset = station.probe_offset(a_deg, b_deg)
        self.joints = station.handles()["axis_joints"]
        self.pc = station.plant_context(self.ctx)
        self.r_tip = station.tip_radius
        self.steps = 0
        self.gap = None  # tip gap at the current pose (None: not yet asked)

    def tip(self):
        return np.array([j.get_translation(self.pc) for j in self.joints]) + self.offset

    def _state(self, tip):
        for joint, v in zip(self.joints, tip - self.offset, strict=True):
            joint.set_translation(self.pc, float(v))
        query = self.st.scene_graph.get_query_output_port().Eval(self.sg_ctx)
        self.steps += 1
        crash = query.HasCollisions()
        hit = material_distance(self.st, query, self.X_WM, tip, self.r_tip + COARSE_STEP + SUB_STEP)
        return crash, hit

    def _line(self, target, search):
        start = self.tip()
        length = float(np.linalg.norm(target - start))
        u = (target - start) / length
        if self.gap is None:
            self.gap = self._state(start)[1].distance - self.r_tip
        s = 0.0
        while s < length:
            s_prev = s
            s = min(s + (COARSE_STEP if self.gap > COARSE_STEP else SUB_STEP), length)
            crash, hit = self._state(start + s * u)
            self.gap = hit.distance - self.r_tip
            if crash or (self.gap <= 0.0 and not search):
                raise RuntimeError(f"fixed-step reference: crash at {start + s * u}")
            if self.gap <= 0.0:
                return self._contact(start, u, s_prev)
        return None

    def _contact(self, start, u, s):
        """Newton on d(start + s u) - r_tip from the last free step (the engine's exactness)."""
        for _ in range(20):
            crash, hit = self._state(start + s * u)
            g = hit.distance - self.r_tip
            if abs(g) <= CONTACT_TOLERANCE:
                break
            s -= g / float(hit.normal_M @ u)
        self.gap = 0.0
        return start + s * u

    def move_to(self, p):
        self._line(np.asarray(p, float), search=False)

    def probe(self, point, normal, approach=0.002, search=0.002, retract=0.002):
        point, normal = np.asarray(point, float), np.asarray(normal, float)
        self.move_to(point + (approach + self.r_tip) * normal)
        found = self._line(point + (self.r_tip - search) * normal, search=True)
        if found is None:
            raise RuntimeError("fixed-step reference: miss")
        # retract along the normal, away from the surface just touched
        self.move_to(found + retract * normal)
        return found

    def replay(self, program):
        out = []
        for step in program.steps:
            if isinstance(step, MoveStep):
                self.move_to(step.target)
            elif isinstance(step, HitStep):
                out.append(self.probe(step.point, step.normal, step.approach, step.search,
                                      step.retract))
            elif isinstance(step, AnglesStep):
                pass  # the reference runs at the program's fixed angles
        return out


def cold_queries(station, program, hits, centre) -> tuple[float, float]:
    """Median tool-part and tip distance queries per cold hit (counted on the machine's query calls)."""
    pairs, tips = [], []
    for i in range(8):
        fresh = VirtualCmm(station)
        fresh.move_to(program.steps[1].target)
        fresh.move_to(centre)
        count = {"pair": 0, "tip": 0}

        def counted(f, key, count=count):
            def g(*args):
                count[key] += 1
                return f(*args)
            return g

        fresh._query = counted(fresh._query, "pair")
        tq = fresh._tip_query
        tq.distance, tq.free_travel = counted(tq.distance, "tip"), counted(tq.free_travel, "tip")
        h = hits[i % 4]
        fresh.probe(h.point, h.normal, h.approach, h.search, h.retract)
        pairs.append(count["pair"])
        tips.append(count["tip"])
    return statistics.median(pairs), statistics.median(tips)


def main() -> None:
    scenario = ring_scenario(1)
    station = build_station(scenario)
    program = ring_program(scenario)
    hits = [s for s in program.steps if isinstance(s, HitStep)]
    centre = np.array(program.steps[2].target)

    # -- one probing hit ------------------------------------------------------------------
    # The three are measured in alternating rounds, so a change in the machine's load (other
    # processes) falls on all of them alike.
    cmm = VirtualCmm(station)
    cmm.move_to(program.steps[1].target)
    cmm.move_to(centre)
    ref = FixedStepCmm(station, 0.0, 0.0)
    ref.move_to(program.steps[1].target)
    ref.move_to(centre)
    times, cold, ref_times, ref_steps = [], [], [], []
    for r in range(ROUNDS):
        for i in range(r * HITS // ROUNDS, (r + 1) * HITS // ROUNDS):
            h = hits[i % 4]
            t0 = time.perf_counter()
            c = cmm.probe(h.point, h.normal, h.approach, h.search, h.retract)
            times.append(time.perf_counter() - t0)
        # cold: a fresh machine for every hit, so no clearance ball is remembered from before
        for i in range(r * COLD_HITS // ROUNDS, (r + 1) * COLD_HITS // ROUNDS):
            fresh = VirtualCmm(station)
            fresh.move_to(program.steps[1].target)
            fresh.move_to(centre)
            h = hits[i % 4]
            t0 = time.perf_counter()
            fresh.probe(h.point, h.normal, h.approach, h.search, h.retract)
            cold.append(time.perf_counter() - t0)
        for i in range(r * REFERENCE_HITS // ROUNDS, (r + 1) * REFERENCE_HITS // ROUNDS):
            h = hits[i % 4]
            ref.steps = 0
            t0 = time.perf_counter()
            found = ref.probe(h.point, h.normal, h.approach, h.search, h.retract)
            ref_times.append(time.perf_counter() - t0)
            ref_steps.append(ref.steps)
    h = hits[(HITS - 1) % 4]
    err = float(np.linalg.norm(c.surface_point - np.array(h.point)))
    pair_q, tip_q = cold_queries(station, program, hits, centre)
    h = hits[(REFERENCE_HITS - 1) % 4]
    exact_tip = np.array(h.point) + station.tip_radius * np.array(h.normal)
    ref_err = float(np.linalg.norm(found - exact_tip))

    med, ref_med = statistics.median(times), statistics.median(ref_times)
    print(f"one probing hit (ring bore, approach/search/retract 2 mm, {HITS} hits):")
    print(f"  VirtualCmm.probe         median {med * 1e3:8.3f} ms   (target <= 0.5 ms)   "
          f"contact error {err:.1e} m")
    print(f"  the same, cold machine   median {statistics.median(cold) * 1e3:8.3f} ms   "
          f"(no remembered clearance balls; {COLD_HITS} hits; {pair_q:.0f} tool-part + {tip_q:.0f} tip "
          "queries/hit)")
    print(f"  fixed steps 1/0.01 mm    median {ref_med * 1e3:8.3f} ms   "
          f"({statistics.median(ref_steps):.0f} queries/hit)   contact error {ref_err:.1e} m")
    print(f"  ratio {ref_med / med:8.1f}x")

    # -- 4-point ring program, repeat mode ------------------------------------------------
    cmm = VirtualCmm(station)
    cmm.replay(program)  # warm up
    t0 = time.perf_counter()
    for _ in range(REPLAYS):
        result = cmm.replay(program)
    rate = REPLAYS / (time.perf_counter() - t0)
    d = [float(np.linalg.norm(c.surface_point - np.array(h.point)))
         for c, h in zip(result, hits, strict=True)]

    ref_rates = []
    for _ in range(REFERENCE_REPLAYS):
        ref = FixedStepCmm(station, 0.0, 0.0)
        ref.steps = 0
        t0 = time.perf_counter()
        ref.replay(program)
        ref_rates.append(1.0 / (time.perf_counter() - t0))
    ref_rate = statistics.median(ref_rates)
    print(f"4-point ring program (setup 1, bore {RING_BORE * 1e3:.5f} mm), no visualisation:")
    print(f"  VirtualCmm.replay        {rate:8.1f} programs/s   "
          f"max contact error {max(d):.1e} m")
    print(f"  fixed steps 1/0.01 mm    {ref_rate:8.2f} programs/s   ({ref.steps} queries/program)")
    print(f"  ratio {rate / ref_rate:8.1f}x")


if __name__ == "__main__":
    main()
