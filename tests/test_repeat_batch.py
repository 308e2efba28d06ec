"""The batched repeat method against the per-trial engine (issue 16, deliverable 1).

Reference: the per-trial repeat method (``RepeatRun.trial``) re-runs the program through the Drake
station with the trial's errors in the kinematic chain (parametric error frames, map as a tip
displacement), contact search by Drake signed distances and Newton.  The batched solver
(``avcmm_drake.metrology.repeat_batch``) re-solves the same trials' contacts in numpy on the exact
primitives.  Both must report the same points to 1e-12 m per trial and point (the engine's own
contact tolerance is 1e-14 m; both follow the same fixed point on the machine error).
"""

from __future__ import annotations

import copy
import dataclasses
from types import SimpleNamespace

import numpy as np
import pytest
from numpy.testing import assert_allclose

from avcmm_drake import VirtualCmm, load_scenario
from avcmm_drake.estimate import CircleMeasurand, estimate_uncertainty, repeat_runner, uncertainty_budget
from avcmm_drake.metrology.errors.base import ErrorModel
from avcmm_drake.metrology.errors.model import build_error_model
from avcmm_drake.metrology.repeat_batch import BatchedRepeat, Primitive
from avcmm_drake.program import BeginFeature, EndFeature, HitStep, InspectionProgram, MoveStep
from avcmm_drake.systems.contacts import contact_batch

ATOL = 1e-12  # m, per trial and point
FULL = "examples/scenarios/fn503_ring_gauge_errors.yaml"


def _scenario(path):
    with open(path, encoding="utf-8") as fh:
        return load_scenario(fh.read())


def _compare(run, model, trials, seed):
    """Batched vs engine for the same draws (one realization of ``trials`` trials); the batched result."""
    realizations = model.sample(np.random.default_rng(seed), trials)
    got = run.batched().measure(model, realizations, trials)
    assert got.certified.all()
    for i in range(trials):
        assert_allclose(got.points[i], run.trial(realizations, i), rtol=0, atol=ATOL)
    return got


@pytest.fixture(scope="module")
def ring():
    """The FN503 ring gauge with the full FN503/TP2 error model, qualified on the 25.4 mm sphere."""
    from avcmm_drake.studies.ring_gauge_setups import ring_program

    scenario = _scenario(FULL)
    cmm = VirtualCmm(scenario)
    q = cmm.qualify()
    program = ring_program(scenario)
    model = build_error_model(scenario.errors, scenario.cmm.type)
    batch = contact_batch(cmm.replay(program).features["bore"], cmm.station)
    return SimpleNamespace(cmm=cmm, q=q, program=program, model=model, batch=batch,
                           run=repeat_runner(cmm, program, model, "bore", q))


def test_ring_and_its_qualification_sphere_batched_equals_the_engine(ring):
    """4 bore points (a void cylinder) after 5 touches of the reference sphere (a sphere), full model."""
    got = _compare(ring.run, ring.model, trials=4, seed=11)
    assert got.points.shape == (4, 5 + 4, 3)
    # the contacts do move with the machine's error (micrometres along the search line)
    assert 1e-8 < np.abs(got.shift).max() < 1e-4


def test_the_estimates_agree_with_the_per_trial_engine(ring):
    """The same seed and chunk: the batched and the per-trial repeat method give the same samples."""
    meas = CircleMeasurand(normal=np.array([0, 0, 1.0]), plane_point=ring.batch.tip_center[0], tip_radius=0.001)
    kw = dict(error_model=ring.model, measurand=meas, trials=6, seed=3, chunk=3, keep_samples=True, p=0.5,
              repeat=ring.run, qualification=ring.q.monte_carlo)
    fast = estimate_uncertainty(ring.batch, method="repeat", **kw)
    slow = estimate_uncertainty(ring.batch, method="repeat-engine", **kw)
    assert fast.settings["engine"] == "batched" and fast.settings["engine_trials"] == 0
    assert slow.settings["engine"] == "per-trial"
    # diameters from points equal to 1e-12 m: a least-squares circle moves by at most ~ the points
    assert_allclose(fast.monte_carlo.samples, slow.monte_carlo.samples, rtol=0, atol=4 * ATOL)


def test_a_trial_beyond_its_certificate_goes_through_the_engine(ring):
    """A zero path margin certifies no trial: every one is re-run through the engine, and counted."""
    meas = CircleMeasurand(normal=np.array([0, 0, 1.0]), plane_point=ring.batch.tip_center[0], tip_radius=0.001)
    kw = dict(error_model=ring.model, measurand=meas, trials=2, seed=5, chunk=2, keep_samples=True, p=0.5,
              qualification=ring.q.monte_carlo)
    run = repeat_runner(ring.cmm, ring.program, ring.model, "bore", ring.q)
    fast = estimate_uncertainty(ring.batch, method="repeat", repeat=run, **kw)
    run._batched = dataclasses.replace(run.batched(), path_margin=0.0)
    fallback = estimate_uncertainty(ring.batch, method="repeat", repeat=run, **kw)
    assert fallback.settings["engine_trials"] == 2
    assert_allclose(fallback.monte_carlo.samples, fast.monte_carlo.samples, rtol=0, atol=4 * ATOL)
    # the count comes back with each chunk's values, so an executor's chunks are counted too (3 chunks:
    # the first runs here, the other two through the executor; one thread: the engine is not thread-safe)
    from concurrent.futures import ThreadPoolExecutor

    kw["trials"] = 6
    serial = estimate_uncertainty(ring.batch, method="repeat", repeat=run, **kw)
    with ThreadPoolExecutor(max_workers=1) as pool:
        spread = estimate_uncertainty(ring.batch, method="repeat", repeat=run, executor=pool, **kw)
    assert serial.settings["engine_trials"] == spread.settings["engine_trials"] == 6
    assert spread.monte_carlo.counts == {"engine_trials": 6}
    np.testing.assert_array_equal(spread.monte_carlo.samples, serial.monte_carlo.samples)


@pytest.fixture(scope="module")
def alternatives(ring):
    """Two qualification alternatives of the ring's stylus, the first twice as likely (listed twice)."""
    saved = dict(ring.cmm.qualifications)
    other = ring.cmm.qualify("5", start_longitude_deg=0.0, level_deg=15.0)  # side touches 15° above the equator
    ring.cmm.qualifications.clear()
    ring.cmm.qualifications.update(saved)  # the module's other tests keep the scenario's qualification
    quals = (ring.q, ring.q, other)
    meas = CircleMeasurand(normal=np.array([0, 0, 1.0]), plane_point=ring.batch.tip_center[0], tip_radius=0.001)
    return SimpleNamespace(quals=quals, mc=tuple(q.monte_carlo for q in quals), meas=meas,
                           run=repeat_runner(ring.cmm, ring.program, ring.model, "bore", quals))


def test_two_qualification_alternatives_batched_equals_the_engine(ring, alternatives):
    """Each distinct alternative touched once with the trial's machine, then the bore: 5 + 5 + 4 points."""
    got = _compare(alternatives.run, ring.model, trials=3, seed=12)
    assert got.points.shape == (3, 5 + 5 + 4, 3)
    assert [q.pattern for q in alternatives.run.touched] == [ring.q.pattern, "5"]
    # the same points as the single-qualification run for the first touch set and the bore (same draws;
    # the random term's per-contact draws are indexed by position, so leave it out for this comparison)
    model = ErrorModel(tuple(c for c in ring.model.contributors if c.name != "random"))
    realizations = model.sample(np.random.default_rng(12), 3)
    mixed = alternatives.run.with_error_model(model).batched().measure(model, realizations, 3).points
    single = ring.run.batched().measure(model, realizations, 3).points
    assert_allclose(mixed[:, :5], single[:, :5], rtol=0, atol=ATOL)
    assert_allclose(mixed[:, 10:], single[:, 5:], rtol=0, atol=ATOL)
    # engine fallback of the shared solver: the budget's one-contributor runner re-runs its own model
    assert_allclose(mixed[1], alternatives.run.with_error_model(model).trial(realizations, 1), rtol=0, atol=ATOL)


def test_alternatives_estimates_by_batched_and_engine_agree(ring, alternatives):
    kw = dict(error_model=ring.model, measurand=alternatives.meas, trials=6, seed=4, chunk=3, keep_samples=True,
              p=0.5, repeat=alternatives.run, qualification=alternatives.mc)
    fast = estimate_uncertainty(ring.batch, method="repeat", **kw)
    slow = estimate_uncertainty(ring.batch, method="repeat-engine", **kw)
    assert fast.settings["qualification"]["alternatives"] == 3 and fast.settings["qualification"]["distinct"] == 2
    assert_allclose(fast.monte_carlo.samples, slow.monte_carlo.samples, rtol=0, atol=4 * ATOL)


def test_a_trial_that_picks_an_alternative_gets_that_alternatives_result(ring, alternatives):
    """Second method: the same seed with each alternative alone.  Without the random term (whose
    per-contact draws are indexed by position) a trial's draws do not depend on the touches before
    the bore, and the pick is the chunk's last draw, so every trial of the mixture equals the
    single-alternative run of the alternative it picked, and about 2/3 pick the first (weight 2 of 3)."""
    model = ErrorModel(tuple(c for c in ring.model.contributors if c.name != "random"))
    trials = 2000
    kw = dict(error_model=model, measurand=alternatives.meas, trials=trials, seed=9, chunk=1000,
              keep_samples=True, method="repeat")

    def samples(quals):
        run = alternatives.run.with_error_model(model) if len(quals) == 3 else \
            repeat_runner(ring.cmm, ring.program, model, "bore", quals[0])
        r = estimate_uncertainty(ring.batch, repeat=run, qualification=tuple(q.monte_carlo for q in quals), **kw)
        assert r.settings["engine_trials"] == 0
        return r.monte_carlo.samples.reshape(-1)

    mixed = samples(alternatives.quals)
    first, second = samples(alternatives.quals[:1]), samples(alternatives.quals[2:])
    assert np.abs(first - second).min() > 1e-8  # the alternatives differ in every trial (15°: a smaller bore)
    picks_first = np.abs(mixed - first) <= 4 * ATOL
    assert np.all(picks_first | (np.abs(mixed - second) <= 4 * ATOL))
    # binomial(2000, 2/3): std 0.0105 of the fraction; 5 of them
    assert abs(picks_first.mean() - 2 / 3) < 0.053


def test_a_repeat_run_with_other_alternatives_is_refused(ring, alternatives):
    with pytest.raises(ValueError, match="touches 1 distinct qualification alternative.*has 2 distinct"):
        estimate_uncertainty(ring.batch, error_model=ring.model, measurand=alternatives.meas, trials=20, seed=1,
                             method="repeat", repeat=ring.run, qualification=alternatives.mc)
    with pytest.raises(ValueError, match="qualification is an empty sequence"):
        repeat_runner(ring.cmm, ring.program, ring.model, "bore", [])
    with pytest.raises(TypeError, match="qualification holds a SphereQualification; expected the Qualification"):
        repeat_runner(ring.cmm, ring.program, ring.model, "bore", [ring.q.monte_carlo])
    with pytest.raises(TypeError, match="qualification is a SphereQualification; expected the Qualification"):
        repeat_runner(ring.cmm, ring.program, ring.model, "bore", ring.q.monte_carlo)
    with pytest.raises(ValueError, match="a budget by method='repeat' needs repeat=, the full model's repeat_runner"):
        uncertainty_budget(ring.batch, error_model=ring.model, measurand=alternatives.meas, trials=20, seed=1,
                           method="repeat", qualification=alternatives.mc)


def test_a_budget_by_the_repeat_method_shares_the_engine(ring, alternatives):
    # each entry re-runs the batched solver of the full model's run with one contributor (no new nominal
    # run), and the entries add up: their root sum of squares is the full u within the noise of 400 trials
    # (relative standard error of a std 1 / sqrt(800) = 3.5 %, of u_sum about the same: 5 % for the
    # difference, 5 of them)
    run = alternatives.run
    solver = run.batched()
    b = uncertainty_budget(ring.batch, error_model=ring.model, measurand=alternatives.meas, trials=400, seed=2,
                           qualification=alternatives.mc, method="repeat", repeat=run)
    assert run.batched() is solver and run.with_error_model(ring.model).batched() is solver
    assert b.method == "repeat" and b.to_dict()["method"] == "repeat"
    assert [e.label for e in b.entries] == ["machine geometry", "volumetric map", "probe lobing", "random", "thermal",
                                            "qualification sphere"]
    full = estimate_uncertainty(ring.batch, error_model=ring.model, measurand=alternatives.meas, trials=400, seed=3,
                                method="repeat", repeat=run, qualification=alternatives.mc)
    np.testing.assert_allclose(b.u_sum[0], full.u[0], rtol=0.25)


def _prismatic_program(stylus):
    """Top face 0.3 mm from the block's edge, the bore (a void), the boss (a cylinder), a 40 mm sphere."""
    o = np.array([0.170, 0.150, 0.0])  # part_a in M
    up = 0.12
    steps = [MoveStep(target=(o + [0.0697, -0.035, up]).tolist()), BeginFeature(name="all", kind="point"),
             BeginFeature(name="top", kind="plane")]
    for x, y in ((0.0697, -0.035), (0.0697, 0.035), (0.062, 0.040)):
        steps += [MoveStep(target=(o + [x, y, up]).tolist()),
                  HitStep(point=(o + [x, y, 0.04]).tolist(), normal=[0.0, 0.0, 1.0]),
                  MoveStep(target=(o + [x, y, up]).tolist())]
    steps += [EndFeature(name="top"), BeginFeature(name="bore", kind="circle", inner=True)]
    bore = o + [-0.035, 0.0, 0.02]
    steps += [MoveStep(target=(bore + [0, 0, up - 0.02]).tolist()), MoveStep(target=bore.tolist())]
    for t in np.radians([10.0, 100.0, 190.0, 280.0]):
        radial = np.array([np.cos(t), np.sin(t), 0.0])
        steps.append(HitStep(point=(bore + 0.01 * radial).tolist(), normal=(-radial).tolist()))
    steps += [MoveStep(target=(bore + [0, 0, up - 0.02]).tolist()), EndFeature(name="bore"),
              BeginFeature(name="boss", kind="circle")]
    boss = o + [0.02, 0.0, 0.047]
    for t in np.radians([0.0, 90.0, 180.0, 270.0]):
        radial = np.array([np.cos(t), np.sin(t), 0.0])
        side = boss + 0.02 * radial
        steps += [MoveStep(target=[*side[:2], up]), MoveStep(target=side.tolist()),
                  HitStep(point=(boss + 0.012 * radial).tolist(), normal=radial.tolist()),
                  MoveStep(target=[*side[:2], up])]
    steps += [EndFeature(name="boss"), EndFeature(name="all")]
    return InspectionProgram(name="prismatic part", stylus=copy.deepcopy(stylus), steps=steps)


def _sphere_program(stylus, c, radius):
    """Five points on a sphere (pole and four at 45°), each reached from above, clear of the ball."""
    c = np.asarray(c, dtype=float)
    s = np.sqrt(0.5)
    steps = [BeginFeature(name="ball", kind="sphere")]
    for n in ([0, 0, 1.0], [s, 0, s], [-s, 0, s], [0, s, s], [0, -s, s]):
        n = np.array(n)
        away = c + (radius + 0.009) * n
        steps += [MoveStep(target=[*away[:2], c[2] + 0.06]), MoveStep(target=away.tolist()),
                  HitStep(point=(c + radius * n).tolist(), normal=n.tolist()),
                  MoveStep(target=[*away[:2], c[2] + 0.06])]
    steps.append(EndFeature(name="ball"))
    return InspectionProgram(name="sphere", stylus=copy.deepcopy(stylus), steps=steps)


def test_a_sphere_feature_batched_equals_the_engine(ring):
    """The 25.4 mm reference sphere measured as a feature (5 points), full model."""
    cfg = ring.cmm.station.scenario.reference_sphere
    centre = ring.q.monte_carlo.reference_centre
    program = _sphere_program(ring.cmm.station.scenario.stylus, centre, cfg.diameter / 2)
    run = repeat_runner(ring.cmm, program, ring.model, "ball")
    assert [p.kind for p in run.batched().primitives] == ["sphere"]
    _compare(run, ring.model, trials=3, seed=8)


@pytest.fixture(scope="module")
def prismatic():
    """The shipped prismatic-part scenario with the full FN503/TP2 error model."""
    scenario = _scenario("examples/scenarios/prismatic_part.yaml")
    cmm = VirtualCmm(scenario)
    errors = _scenario(FULL).errors
    model = build_error_model(errors, scenario.cmm.type)
    program = _prismatic_program(scenario.stylus)
    return SimpleNamespace(cmm=cmm, model=model, program=program, run=repeat_runner(cmm, program, model, "all"))


def test_prismatic_part_plane_near_an_edge_bore_and_boss(prismatic):
    """A box face 0.3 mm from its edge, a bore and a boss: batched = engine to 1e-12 m."""
    b = prismatic.run.batched()
    kinds = sorted({(p.kind, p.void) for p in b.primitives})
    assert kinds == [("box", False), ("cylinder", False), ("cylinder", True)]
    got = _compare(prismatic.run, prismatic.model, trials=3, seed=2)
    assert got.points.shape == (3, 11, 3)
    # the face contact 0.3 mm from the edge: the 1 mm tip overhangs it, the margin keeps the face active
    assert 0 < b.margin[0] <= 0.5e-3


def _cone_program(stylus):
    """Four points on the prismatic part's cone (a mesh of 3442 facets, half angle 30°) at mid-height."""
    apex_axis = np.array([0.170 + 0.052, 0.150, 0.04])  # the cone frame in M: base radius 12 mm at its z = 0
    z, s30, c30 = 0.006, 0.5, np.sqrt(3) / 2
    steps = [BeginFeature(name="cone", kind="cone")]
    for t in np.radians([0.0, 90.0, 180.0, 270.0]):
        radial = np.array([np.cos(t), np.sin(t), 0.0])
        n = c30 * radial + [0, 0, s30]
        point = apex_axis + (0.012 - z * np.tan(np.radians(30))) * radial + [0, 0, z]
        away = point + 0.004 * n
        steps += [MoveStep(target=[*away[:2], 0.12]), MoveStep(target=away.tolist()),
                  HitStep(point=point.tolist(), normal=n.tolist()), MoveStep(target=[*away[:2], 0.12])]
    steps.append(EndFeature(name="cone"))
    return InspectionProgram(name="cone", stylus=copy.deepcopy(stylus), steps=steps)


def test_a_cone_mesh_batched_equals_the_engine(prismatic):
    """Contacts on mesh facets (the cone, 22 µm wide facets): the facets near each contact, exact."""
    program = _cone_program(prismatic.cmm.station.scenario.stylus)
    run = repeat_runner(prismatic.cmm, program, prismatic.model, "cone")
    b = run.batched()
    assert [p.kind for p in b.primitives] == ["mesh"] * 4
    assert all(5 <= p.triangles.shape[0] <= 500 for p in b.primitives)
    _compare(run, prismatic.model, trials=2, seed=4)


def test_unknown_primitives_and_contributors_are_refused(prismatic):
    from avcmm_drake.batched_repeat import contact_primitives
    from avcmm_drake.metrology.errors.config import ErrorModelConfig

    st = prismatic.cmm.station
    rim = SimpleNamespace(workpiece="part_a", geometry="contact_solid_block/contact_void_bore",
                          tip_center=np.array([0.135, 0.16, 0.041]))
    with pytest.raises(ValueError, match="a hole's rim edge"):
        contact_primitives(st, [rim])
    b = prismatic.run.batched()
    independent = build_error_model(ErrorModelConfig(parametric="fn503", correlation="independent"), "moving_bridge")
    with pytest.raises(ValueError, match="needs per_machine errors on linear tables"):
        b.measure(independent, independent.sample(np.random.default_rng(0), 2), 2)
    thesis = build_error_model(ErrorModelConfig(parametric="fn503", geometric_sign="thesis"), "moving_bridge")
    with pytest.raises(ValueError, match="uses the thesis's sign"):
        b.measure(thesis, thesis.sample(np.random.default_rng(0), 2), 2)

    class Other:
        name = "mine"

        def sample(self, rng, trials):
            return trials

        def evaluate(self, realization, contacts):
            return np.zeros((realization, contacts.n, 3))

    with pytest.raises(ValueError, match=r"'mine' \(Other\) is not one the batched repeat method evaluates"):
        b.measure(ErrorModel((Other(),)), [2], 2)


def test_no_errors_give_the_nominal_contacts(prismatic):
    """With no contributor the batched solver reports the nominal tips (the recorded contacts) exactly."""
    b = prismatic.run.batched()
    got = b.measure(ErrorModel(()), [], 2)
    assert_allclose(got.points, np.broadcast_to(b.batch.tip_center, got.points.shape), rtol=0, atol=1e-15)


@pytest.mark.parametrize("kwargs, message", [
    (dict(kind="cone"), r"Primitive.kind='cone' is not one of \('box', 'sphere', 'cylinder', 'mesh'\)"),
    (dict(kind="mesh", size=[1e-4]), r"a mesh needs triangles of shape \(k >= 1, 3, 3\); got \(0, 3, 3\)"),
    (dict(size=[0.01]), r"size \(3,\) expected"),
    (dict(size=[0.01, -1.0, 0.01]), r"size=\[0.01, -1.0, 0.01\] must be positive lengths"),
])
def test_bad_primitives(kwargs, message):
    base = dict(kind="box", R_MG=np.eye(3), p_MG=np.zeros(3), size=[0.01, 0.01, 0.01])
    with pytest.raises(ValueError, match=message):
        Primitive(**{**base, **kwargs})


def test_bad_batched_setups():
    face = Primitive("box", np.eye(3), np.zeros(3), [0.01, 0.01, 0.01])
    good = dict(primitives=[face], primitive=[0], p0=[[0, 0, 0.011]], direction=[[0, 0, -1.0]],
                offset=np.zeros((1, 3)), tip_radius=0.001)
    with pytest.raises(ValueError, match="must be \\(1,\\) indices into the 1 primitives; got \\[1\\]"):
        BatchedRepeat(**{**good, "primitive": [1]})
    with pytest.raises(ValueError, match="direction must hold unit vectors"):
        BatchedRepeat(**{**good, "direction": [[0, 0, -2.0]]})
    with pytest.raises(ValueError, match="tip_radius=0.0 must be a positive length"):
        BatchedRepeat(**{**good, "tip_radius": 0.0})
    with pytest.raises(ValueError, match="measure needs the nominal contacts"):
        BatchedRepeat(**good).measure(ErrorModel(()), [], 1)


def test_primitive_distances_match_closed_forms():
    """Box, cylinder (wall, cap, rim) and sphere distances and gradients by hand."""
    box = Primitive("box", np.eye(3), np.array([1.0, 0, 0]), [0.1, 0.2, 0.3])
    d, g = box.distance(np.array([[1.0, 0.0, 0.35], [1.15, 0.25, 0.0], [1.0, 0.0, 0.25]]))
    assert_allclose(d, [0.05, np.hypot(0.05, 0.05), -0.05], rtol=0, atol=1e-15)
    assert_allclose(g, [[0, 0, 1], [np.sqrt(0.5), np.sqrt(0.5), 0], [0, 0, 1]], rtol=0, atol=1e-15)
    R = np.array([[0, 0, 1.0], [0, 1, 0], [-1, 0, 0]])  # cylinder axis along M's x
    cyl = Primitive("cylinder", R, np.zeros(3), [0.02, 0.05], void=True)
    d, g = cyl.distance(np.array([[0.0, 0.005, 0.0], [0.06, 0.0, 0.0], [0.06, 0.03, 0.0]]))
    # void: minus Drake's distance (inside the hole: the wall 15 mm away is material)
    assert_allclose(d, [0.015, -0.01, -np.hypot(0.01, 0.01)], rtol=0, atol=1e-15)
    assert_allclose(g[0], [0, -1, 0], rtol=0, atol=1e-15)  # towards the hole's axis: away from the wall
    tri = Primitive("mesh", np.eye(3), np.zeros(3), [1e-4], triangles=[[[0, 0, 0], [1.0, 0, 0], [0, 1.0, 0]]])
    d, g = tri.distance(np.array([[0.2, 0.2, 0.3], [0.2, 0.2, -0.3], [-0.3, -0.4, 0.0], [0.5, 0.5, 0.1]]))
    # above and below the face (signed by its counter-clockwise normal +z), beyond vertex 0, over the hypotenuse
    assert_allclose(d, [0.3, -0.3, 0.5, 0.1], rtol=0, atol=1e-15)
    assert_allclose(g[:3], [[0, 0, 1], [0, 0, 1], [-0.6, -0.8, 0]], rtol=0, atol=1e-15)
    ball = Primitive("sphere", np.eye(3), np.array([0, 0, 1.0]), [0.5])
    d, g = ball.distance(np.array([[0, 0.6, 1.8]]))
    assert_allclose(d, [0.5], rtol=0, atol=1e-15)
    assert_allclose(g, [[0, 0.6, 0.8]], rtol=0, atol=1e-15)
