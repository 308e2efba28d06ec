"""TipQuery (the tip's point queries on a scene graph of the contact primitives alone) against
the station's own scene graph (machine.contact.material_distance / tip_free_travel).

Both ask Drake for the same shapes' distances; only the poses are composed differently
(X_MG once in M here, X_WB X_BG in the station's world there), so the results agree to
rounding: TOL = 1e-14 m, a hundred times the ~1e-16 m rounding of coordinates of ~0.5 m.
Covered: cylinder (ring, sphere stem), sphere (reference ball), box (gauge block), a bore void
with its rim edge, an OBJ workpiece (a mesh), on a moving bridge and on a moving-table machine
(type column, where M moves in the world of the station's context).
"""

import math

import numpy as np
import pytest
from _meshes import box_obj
from conftest import example_station
from numpy.testing import assert_allclose

from avcmm_drake import VirtualCmm, build_station, load_scenario
from avcmm_drake.machine.contact import TipQuery, material_distance, tip_free_travel

TOL = 1e-14  # m, see the module docstring
REACH = 0.03  # m, how far the queries look


@pytest.fixture(scope="module")
def mixed_station(tmp_path_factory):
    """A moving-table machine (type column) with a ring, a reference sphere, a gauge block and an OBJ plate."""
    tmp = tmp_path_factory.mktemp("tipquery")
    plate = box_obj(tmp / "plate.obj", (-0.01, -0.02, 0.0), (0.01, 0.02, 0.03))
    return build_station(load_scenario(
        "cmm: {type: column}\n"
        "workpieces:\n"
        "- {model: ring_gauge, pose: {translation: [0.25, 0.15, 0.0]}}\n"
        "- {model: reference_sphere_25mm, pose: {translation: [0.10, 0.08, 0.0]}}\n"
        "- {model: gauge_block, pose: {translation: [0.12, 0.22, 0.0]}}\n"
        f"- {{model: {plate}, name: plate, pose: {{translation: [0.40, 0.08, 0.0]}}}}\n"
    ))


def _points(station, rng, n):
    """Points around each workpiece: within REACH of its contact primitives' poses, and a few rim points."""
    h = station.handles()
    centres = [h["X_MG"][gid].translation() for gid in h["contact_kind"]]
    out = [c + rng.uniform(-REACH, REACH, size=(n, 3)) for c in centres]
    return np.concatenate(out)


@pytest.mark.parametrize("example", ["fn503_ring_gauge.yaml", None])
def test_tip_query_equals_the_station_query(example, mixed_station):
    st = example_station(example) if example else mixed_station
    cmm = VirtualCmm(st)
    query = st.scene_graph.get_query_output_port().Eval(cmm._tip_ctx)
    X_WM = cmm._X_WM
    tq = TipQuery(st)
    rng = np.random.default_rng(11)
    points = _points(st, rng, 40)
    # above the bore's rim: the edge branch
    r_in = 0.038_137_35 / 2
    points = np.vstack([points, [[0.25 + r_in + 1e-4, 0.15, 0.029 + 3e-4], [0.25, 0.15 - r_in - 2e-4, 0.0295]]])
    names, finite = set(), 0
    for p in points:
        a = tq.distance(p, REACH)
        b = material_distance(st, query, X_WM, p, REACH)
        assert (a.workpiece, a.geometry) == (b.workpiece, b.geometry)
        names.add(a.geometry)
        if math.isinf(b.distance):
            assert math.isinf(a.distance)
            continue
        finite += 1
        assert_allclose(a.distance, b.distance, rtol=0, atol=TOL)
        assert_allclose(a.point_M, b.point_M, rtol=0, atol=TOL)
        assert_allclose(a.normal_M, b.normal_M, rtol=0, atol=TOL)
        u = rng.normal(size=3)
        u /= np.linalg.norm(u)
        r = 0.001
        fa = tq.free_travel(p, u, r, REACH)
        fb = tip_free_travel(st, query, X_WM, p, u, r, REACH)
        # (d - r) / closing: the closing rate's rounding (~1e-16) scales with the free travel
        assert_allclose(fa, fb, rtol=1e-12, atol=TOL)
    assert finite > 0.8 * len(points)
    # every primitive kind of the case was the nearest somewhere
    expected = {"contact_void_bore", "contact_solid_outer", "contact_solid_outer/contact_void_bore",
                "contact_solid_ball"}
    if example is None:
        expected |= {"contact_solid_block"}  # the gauge block
    assert expected <= names, names
    if example is None:  # the OBJ plate's mesh
        assert any(n not in expected | {"contact_solid_base", "contact_solid_stem"} for n in names), names


def test_tip_query_without_material_nearby_is_far():
    st = example_station("fn503_ring_gauge.yaml")
    hit = TipQuery(st).distance([0.25, 0.15, 0.25], 0.01)  # 0.22 m above the ring
    assert math.isinf(hit.distance) and hit.workpiece == ""
    assert TipQuery(st).free_travel([0.25, 0.15, 0.25], [0.0, 0.0, -1.0], 0.001, 0.01) == pytest.approx(0.009)
