"""Tip planes (machine.contact.clearance(tip_planes=True), used by VirtualCmm's pair queries).

Drake measures the stylus tip ball against a box, sphere, cylinder, capsule or half space
exactly (the centre's distance to the shape less the radius); such a shape's distance function
is convex, so it lies above its tangent plane: d(q + delta) >= d(q) + n . delta.  Checked here on
Drake's own distances, and on the engine: moves that graze the table (the tip 0.2-3 mm above
it, level or slowly descending) either arrive, with no pose along the path touching (sampled
every 0.1 mm on a context of the test's own), or stop free within 5 um of the first touching pose (found
by bisection on that independent query; no farther than twice the back-off that frees it by
CRASH_TOLERANCE), naming the tip and the table.
"""

import math

import numpy as np
import pytest
from conftest import example_station
from numpy.testing import assert_allclose

from avcmm_drake import VirtualCmm
from avcmm_drake.exceptions import CrashError
from avcmm_drake.machine.contact import clearance
from avcmm_drake.vcmm import CRASH_TOLERANCE, STOP_BACKOFF

SAMPLE = 1e-4  # m
_CONTEXTS: dict = {}


def _query(st, axes):
    """The station's query object at ``axes`` on a context of this test's own (not the engine's)."""
    ctx = _CONTEXTS.get(id(st))
    if ctx is None:
        ctx = _CONTEXTS[id(st)] = st.create_context()
    st.set_axes(ctx, axes)
    return st.scene_graph.get_query_output_port().Eval(st.scene_graph.GetMyContextFromRoot(ctx))


def _gap(st, axes) -> float:
    """Independent gap: the smallest unfiltered pair distance on the test's context (inf: none within 5 mm)."""
    return clearance(st, _query(st, axes), 5e-3).distance


def _table_top_axes_z(st, x, y):
    """Axes z at which the tip ball touches the table (bisection on the independent gap)."""
    lo, hi = st.info.lower[2], st.info.upper[2]
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if _gap(st, [x, y, mid]) <= 0.0:
            lo = mid
        else:
            hi = mid
    return hi


def test_tip_planes_lie_below_drakes_distances():
    st = example_station("fn503_ring_gauge.yaml")
    rng = np.random.default_rng(5)
    lo, hi = st.info.lower, st.info.upper
    checked = 0
    for _ in range(40):
        q = lo + rng.random(3) * (hi - lo)
        q[2] = lo[2] + rng.random() * 0.03  # low: the tip near the table, the ring and the sphere
        reach = 0.05
        cl = clearance(st, _query(st, q), reach, tip_planes=True)
        if not cl.planes or cl.distance <= 0:
            continue
        assert cl.distance == pytest.approx(min(cl.others, *(d for _, d in cl.planes)), abs=0)
        for n, _ in cl.planes:
            assert_allclose(np.linalg.norm(n), 1.0, rtol=0, atol=1e-12)
        for _ in range(10):
            delta = rng.normal(size=3) * 0.01
            q2 = np.clip(q + delta, lo, hi)
            delta = q2 - q
            after = clearance(st, _query(st, q2), reach + 0.05, tip_planes=True)
            tip_min = min((d for _, d in after.planes), default=math.inf)
            bound = min(min(d + float(n @ delta) for n, d in cl.planes), reach - float(np.linalg.norm(delta)))
            assert tip_min >= bound - 1e-12
            checked += 1
    assert checked >= 100


@pytest.mark.parametrize("height", [2e-4, 1e-3, 3e-3])
@pytest.mark.parametrize("slope", [0.0, -0.02, -0.1])
def test_grazing_the_table_arrives_or_stops_just_short(height, slope):
    st = example_station("fn503_ring_gauge.yaml")
    x0, y0 = 0.36, 0.05  # a clear part of the table (the ring is at (0.25, 0.15), the sphere at (0.38, 0.27))
    z_touch = _table_top_axes_z(st, x0, y0)
    start = np.array([x0, y0, z_touch + height])
    length = 0.08
    end = start + length * np.array([1.0, 0.0, slope]) / math.hypot(1.0, slope)
    cmm = VirtualCmm(st)
    cmm.move_to(start + [0, 0, 0.05])
    cmm.move_to(start + cmm.tip_center - cmm.axes)
    u = (end - start) / np.linalg.norm(end - start)
    samples = [start + s * u for s in np.arange(0.0, length, SAMPLE)]
    touching = next((i for i, p in enumerate(samples) if _gap(st, p) <= 0.0), None)
    try:
        cmm.move_to(end + cmm.tip_center - cmm.axes)
    except CrashError as e:
        assert touching is not None, "a crash where the samples found the path free"
        assert (e.geometry_a, e.geometry_b) == ("stylus_tip", "crash_table")
        # the first touching pose, by bisection between the last free and the first touching sample
        a, b = (touching - 1) * SAMPLE, touching * SAMPLE
        for _ in range(50):
            mid = 0.5 * (a + b)
            a, b = (mid, b) if _gap(st, start + mid * u) > 0.0 else (a, mid)
        stop = float((cmm.axes - start) @ u)
        assert _gap(st, cmm.axes) > CRASH_TOLERANCE
        # the engine backs off STOP_BACKOFF, doubling until the pose is free by CRASH_TOLERANCE:
        # along a path descending at angle a that takes CRASH_TOLERANCE / sin(a)
        sin_a = -slope / math.hypot(1.0, slope)
        assert b - 2.0 * max(STOP_BACKOFF, CRASH_TOLERANCE / sin_a) - 1e-9 <= stop <= b
        return
    assert touching is None, f"the move went through the table at sample {touching}"
    assert_allclose(cmm.axes, end, rtol=0, atol=1e-12)
