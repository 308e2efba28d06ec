"""Probe qualification: patterns, the batched fit, and what it leaves in a measurement.

References are hand calculations: a synthetic lobing map of known harmonic shape
E(theta, phi) = c0 + c2 sin^2(theta) + a cos(4 phi) cos^2(theta) (probing-direction
angles, metres along the probing direction) seen by a 4-point bore and by the
qualification's touches, and the first-order propagation of the sphere's
calibration uncertainty.
"""

import numpy as np
import pytest

from avcmm_drake.estimate import CircleMeasurand, SphereMeasurand, estimate_uncertainty
from avcmm_drake.metrology.errors.base import ContactBatch, ErrorModel
from avcmm_drake.metrology.errors.probe import ProbeErrorMap, ProbeErrors, ProbeMapSet
from avcmm_drake.metrology.qualification import (
    SphereQualification,
    concatenate_batches,
    fit_qualification,
    qualification_pattern,
    touch_normals,
)

R_SPHERE = 0.0127
R_TIP = 0.001
L = 0.03
C_SPHERE = np.array([0.40, 0.25, 0.093])
C_BORE = np.array([0.25, 0.15, 0.0145])
R_BORE = 0.019
C0, C2, A4 = 2.0e-6, -1.5e-6, 0.5e-6
# Second-order terms of the sphere fit are E^2 / R <= (3.5 um)^2 / 13.7 mm = 0.9 nm at most
# and far smaller here (the fitted centre moves by ~1.5 um: 1.5^2 / (2 13.7 mm) ~ 0.1 nm).
TOL = 3e-10


def _lobing_map() -> ProbeMapSet:
    """The synthetic map on a grid holding every direction the tests touch as a node."""
    lat = np.deg2rad([-90.0, -60.0, -30.0, 0.0])
    lon_ring = np.deg2rad(np.arange(-172.5, 180.01, 7.5))  # holds 0, 22.5, 30, 45 and their turns
    lons, means = [], []
    for th in lat:
        lo = np.zeros(1) if th == lat[0] else lon_ring
        lons.append(lo)
        means.append(C0 + C2 * np.sin(th) ** 2 + A4 * np.cos(4 * lo) * np.cos(th) ** 2)
    return ProbeMapSet([ProbeErrorMap(L, 0.0, lat, lons, means, source="synthetic cos(4 phi) lobing")])


def _E(lat_dir, lon_dir):
    return C0 + C2 * np.sin(lat_dir) ** 2 + A4 * np.cos(4 * lon_dir) * np.cos(lat_dir) ** 2


def _batch(tip, direction, origin):
    n = len(tip)
    return ContactBatch(tip_center=tip, axes=tip - [0.0, 0.0, -L], direction=direction, a_deg=0.0, b_deg=0.0,
                        stylus_length=L, tip_diameter=2 * R_TIP, part_origin=np.tile(origin, (n, 1)))


def _qualification(pattern, u_diameter=0.0) -> SphereQualification:
    n = touch_normals(pattern, 0.0, 0.0)
    tips = C_SPHERE + (R_SPHERE + R_TIP) * n
    return SphereQualification(_batch(tips, -n, C_SPHERE - [0, 0, 0.093]), C_SPHERE, 2 * R_SPHERE, u_diameter,
                               pattern.name)


def _bore(phi_deg):
    t = np.deg2rad(phi_deg + np.arange(4) * 90.0)
    radial = np.stack([np.cos(t), np.sin(t), np.zeros(4)], axis=1)
    tips = C_BORE + (R_BORE - R_TIP) * radial
    return _batch(tips, radial, C_BORE - [0, 0, 0.0145])


def _bias(pattern, phi_deg) -> float:
    bore = _bore(phi_deg)
    measurand = CircleMeasurand(normal=np.array([0.0, 0, 1]), plane_point=C_BORE, tip_radius=R_TIP, inner=True)
    model = ErrorModel((ProbeErrors(_lobing_map()),))
    res = estimate_uncertainty(bore, error_model=model, measurand=measurand, trials=20, seed=1, chunk=20,
                               qualification=_qualification(pattern))
    np.testing.assert_allclose(res.nominal[0], 2 * R_BORE, rtol=0, atol=1e-12)
    assert res.u[0] < 1e-12  # the map has no std: every trial is the same
    return float(res.y[0] - res.nominal[0])


@pytest.mark.parametrize("phi_deg", [0.0, 90.0, 180.0])
def test_bore_directions_coinciding_with_the_5_point_qualification_have_no_lobing_bias(phi_deg):
    assert abs(_bias(qualification_pattern("5"), phi_deg)) < TOL


@pytest.mark.parametrize("phi_deg", [22.5, 30.0])
def test_bore_bias_between_the_qualification_directions_follows_the_harmonic(phi_deg):
    # D - D_nominal = 2 (E(0, phi) - E(0, 0)) = 2 a (cos 4 phi - 1)
    expected = 2 * A4 * (np.cos(4 * np.deg2rad(phi_deg)) - 1.0)
    np.testing.assert_allclose(_bias(qualification_pattern("5"), phi_deg), expected, rtol=0, atol=TOL)


def test_bore_45_degrees_from_the_5_point_qualification_has_the_analytic_bias():
    # qualification on the equator at 0/90/180/270: r_eff = r - (c0 + a); bore at 45 deg: E = c0 - a;
    # D - D_nominal = 2 (E_bore - (c0 + a)) = -4 a
    np.testing.assert_allclose(_bias(qualification_pattern("5"), 45.0), -4 * A4, rtol=0, atol=TOL)
    assert abs(_bias(qualification_pattern("5"), 0.0)) < TOL


def _hand_r0(pattern) -> float:
    """First-order sphere fit of the radial deviations -E by hand: delta = r0 + dz sin(lat).

    The lobing's x-y terms cancel over each equally spaced ring, so only r0 and the
    z-shift are left: two-parameter linear least squares on the touched latitudes.
    """
    lat, lon = pattern.latitude, pattern.longitude
    E = _E(-lat, lon + np.pi)  # probing direction = inward normal
    design = np.stack([np.ones_like(lat), np.sin(lat)], axis=1)
    (r0, _dz), *_ = np.linalg.lstsq(design, -E, rcond=None)
    return float(r0)


@pytest.mark.parametrize("phi_deg", [0.0, 45.0])
def test_bore_bias_after_the_25_point_qualification_equals_the_hand_value(phi_deg):
    pattern = qualification_pattern("25")
    r0 = _hand_r0(pattern)
    expected = 2 * (_E(0.0, np.deg2rad(phi_deg)) + r0)
    np.testing.assert_allclose(_bias(pattern, phi_deg), expected, rtol=0, atol=TOL)
    # by hand on the ring values: pole c0 + c2, 8 x c0, 8 x (c0 + c2/4) at 30, 8 x (c0 + 3 c2/4) at 60
    s = np.array([1.0] + [0.0] * 8 + [0.5] * 8 + [np.sqrt(3) / 2] * 8)
    e = np.array([C0 + C2] + [C0] * 8 + [C0 + C2 / 4] * 8 + [C0 + 3 * C2 / 4] * 8)
    n, sx, sxx, se, sxe = s.size, s.sum(), (s * s).sum(), e.sum(), (s * e).sum()
    r0_hand = -(se * sxx - sx * sxe) / (n * sxx - sx * sx)
    np.testing.assert_allclose(r0, r0_hand, rtol=1e-12, atol=0)


def _level_map() -> ProbeMapSet:
    """The synthetic map with a node ring at direction latitude -15 deg (the 15-deg side touches)."""
    lat = np.deg2rad([-90.0, -60.0, -30.0, -15.0, 0.0])
    lon_ring = np.deg2rad(np.arange(-172.5, 180.01, 7.5))
    lons = [np.zeros(1)] + [lon_ring] * 4
    means = [C0 + C2 * np.sin(th) ** 2 + A4 * np.cos(4 * lo) * np.cos(th) ** 2
             for th, lo in zip(lat, lons, strict=True)]
    return ProbeMapSet([ProbeErrorMap(L, 0.0, lat, lons, means, source="synthetic, ring at -15 deg")])


def test_side_touches_above_the_equator_leave_the_pole_in_the_effective_radius():
    # pole + 4 at latitude t (PC-DMIS's default t = 10-15 deg): the five touches fix r0 and the z shift
    # exactly: -E_s = r0 + dz sin t, -E_p = r0 + dz, so r0 = -(E_s - E_p sin t) / (1 - sin t); the bore at
    # the side touches' longitudes sees E(0, 0) and D - D_nominal = 2 (E(0, 0) + r0)
    t = np.deg2rad(15.0)
    pattern = qualification_pattern("5", level_deg=15.0)
    bore = _bore(0.0)
    measurand = CircleMeasurand(normal=np.array([0.0, 0, 1]), plane_point=C_BORE, tip_radius=R_TIP, inner=True)
    res = estimate_uncertainty(bore, error_model=ErrorModel((ProbeErrors(_level_map()),)), measurand=measurand,
                               trials=20, seed=1, chunk=20, qualification=_qualification(pattern))
    E_s = C0 + C2 * np.sin(t) ** 2 + A4 * np.cos(t) ** 2
    E_p = C0 + C2
    r0 = -(E_s - E_p * np.sin(t)) / (1 - np.sin(t))
    expected = 2 * (C0 + A4 + r0)
    # first order: the fit's centre moves by dz = (E_s - E_p) / (1 - sin t) = 2.5 um here, so the
    # neglected second-order terms are ~ dz^2 / (R + r) / (1 - sin t) = 0.6 nm
    dz = (E_s - E_p) / (1 - np.sin(t))
    second_order = dz**2 / (R_SPHERE + R_TIP) / (1 - np.sin(t))
    np.testing.assert_allclose(res.y[0] - 2 * R_BORE, expected, rtol=0, atol=2 * second_order)
    np.testing.assert_allclose(r0, _hand_r0(pattern), rtol=1e-12, atol=0)
    assert abs(expected) > 1e-6  # c2 = -1.5 um, a = 0.5 um: -2.3 um, not a rounding effect


@pytest.mark.parametrize("a_deg", [0.0, 45.0, 90.0])
def test_the_probe_frame_pattern_touches_the_machine_axis_directions_for_b_on_the_90_degree_grid(a_deg):
    # A 5-point pattern counted from the projection of the machine's +x on the probe equator (a machine-
    # frame convention) touches the same four side directions as the probe-frame one for B = 0, 90, 180, -90
    # (every ring-gauge setup has B = 0 or 180), and other ones in between (B = 30: the frame matters).
    def machine_frame_sides(a, b):
        z = touch_normals(qualification_pattern("5"), a, b)[0]  # the pole touch: along the stylus axis
        x = np.array([1.0, 0.0, 0.0]) - z[0] * z
        if np.linalg.norm(x) < 1e-9:  # stylus along x: count from y
            x = np.array([0.0, 1.0, 0.0]) - z[1] * z
        x /= np.linalg.norm(x)
        y = np.cross(z, x)
        return np.array([x, y, -x, -y])

    def same_set(u, v):
        return all(np.min(np.linalg.norm(v - w, axis=1)) < 1e-12 for w in u)

    for b_deg in (0.0, 90.0, 180.0, -90.0):
        sides = touch_normals(qualification_pattern("5"), a_deg, b_deg)[1:]
        assert same_set(sides, machine_frame_sides(a_deg, b_deg)), (a_deg, b_deg)
    if a_deg == 45.0:
        assert not same_set(touch_normals(qualification_pattern("5"), a_deg, 30.0)[1:],
                            machine_frame_sides(a_deg, 30.0))


def test_an_uncertain_start_longitude_averages_the_bias_and_adds_its_spread():
    # two equally likely qualifications, start 0 and 45 deg: bias 0 or 2 (E(0) - E(45)) = +4a; mean 2a, std 2a
    bore = _bore(0.0)
    measurand = CircleMeasurand(normal=np.array([0.0, 0, 1]), plane_point=C_BORE, tip_radius=R_TIP, inner=True)
    model = ErrorModel((ProbeErrors(_lobing_map()),))
    quals = (_qualification(qualification_pattern("5")),
             _qualification(qualification_pattern("5", start_longitude_deg=45.0)))
    trials = 40_000
    res = estimate_uncertainty(bore, error_model=model, measurand=measurand, trials=trials, seed=2, qualification=quals)
    # the mean of M Bernoulli(1/2) picks of 0 / 4a has std 2a / sqrt(M); 5 of them
    np.testing.assert_allclose(res.y[0] - 2 * R_BORE, 2 * A4, rtol=0, atol=5 * 2 * A4 / np.sqrt(trials) + TOL)
    np.testing.assert_allclose(res.u[0], 2 * A4, rtol=1e-3)
    # the repeat methods take the alternatives too: a repeat run must return both touch sets, then the bore
    with pytest.raises(ValueError, match=r"returned 4 points; .* after 10 qualification touches \(2 distinct"):
        estimate_uncertainty(bore, error_model=model, measurand=measurand, trials=20, seed=2, qualification=quals,
                             method="repeat-engine", repeat=lambda rng: bore.tip_center)


def test_5_point_qualification_absorbs_the_mean_pre_travel_at_its_directions():
    # the 5-point fit passes through all five touches: r_eff = r - E_equator, offset z = E_eq - E_pole
    q = _qualification(qualification_pattern("5"))
    model = ErrorModel((ProbeErrors(_lobing_map()),))
    measured = model.measure(np.random.default_rng(0), q.contacts, 1)
    fit = q.fit(measured)
    np.testing.assert_allclose(fit.tip_radius[0], R_TIP - (C0 + A4), rtol=0, atol=TOL)
    np.testing.assert_allclose(fit.offset[0], [0.0, 0.0, (C0 + A4) - (C0 + C2)], rtol=0, atol=TOL)


@pytest.mark.parametrize("inner", [True, False])
def test_sphere_calibration_uncertainty_alone_gives_the_first_order_diameter_uncertainty(inner):
    # r_eff = R_q - D_used / 2 with D_used = D + u z: u(r_eff) = u / 2, and a tip-compensated
    # diameter 2 (R_fit +- r_eff) has u = u(D) whatever the feature (first order, here exact: linear)
    u_D = 0.25e-6
    q = _qualification(qualification_pattern("5"), u_diameter=u_D)
    trials = 40_000
    if inner:
        contacts = _bore(0.0)
        measurand = CircleMeasurand(normal=np.array([0.0, 0, 1]), plane_point=C_BORE, tip_radius=R_TIP)
        nominal = 2 * R_BORE
    else:
        n = touch_normals(qualification_pattern("5"), 0.0, 0.0)
        centre = np.array([0.2, 0.1, 0.05])
        contacts = _batch(centre + (0.02 + R_TIP) * n, -n, centre - [0, 0, 0.05])
        measurand = SphereMeasurand(tip_radius=R_TIP)
        nominal = 0.04
    res = estimate_uncertainty(contacts, error_model=ErrorModel(()), measurand=measurand, trials=trials, seed=3,
                               qualification=q)
    # the sample std of 40 000 normal draws is within 5 / sqrt(2 M) = 1.8 % of sigma
    np.testing.assert_allclose(res.u[0], u_D, rtol=0.018)
    np.testing.assert_allclose(res.y[0], nominal, rtol=0, atol=5 * u_D / np.sqrt(trials))


def test_patterns_have_the_documented_touches():
    p5 = qualification_pattern("5", start_longitude_deg=30.0)
    np.testing.assert_allclose(np.rad2deg(p5.longitude[1:]), [30, 120, 210, 300], rtol=0, atol=1e-12)
    p9 = qualification_pattern("9")
    np.testing.assert_allclose(np.rad2deg(p9.latitude), [90] + [0] * 4 + [45] * 4, rtol=0, atol=1e-12)
    p211 = qualification_pattern("211")
    lat_deg = np.round(np.rad2deg(p211.latitude), 9)
    assert [int(np.sum(lat_deg == t)) for t in (0, 15, 30, 45, 60, 75, 90)] == [60, 60, 30, 30, 15, 15, 1]
    user = qualification_pattern("user", points_deg=[[90, 0], [0, 0], [0, 120], [0, 240]])
    assert user.size == 4
    # A = 90, B = 0: the stylus points along +x, so the pole touch is on the -x side of the sphere
    n = touch_normals(p5, 90.0, 0.0)
    np.testing.assert_allclose(n[0], [-1.0, 0.0, 0.0], rtol=0, atol=1e-12)


@pytest.mark.parametrize("kwargs, match", [
    ({"name": "7"}, "pattern='7' is not one of"),
    ({"name": "user", "points_deg": [[0, 0], [0, 90]]}, "at least 4"),
    ({"name": "user", "points_deg": [[95, 0], [0, 0], [0, 90], [0, 180]]}, r"\[-90, 90\]"),
    ({"name": "5", "start_longitude_deg": float("nan")}, "start_longitude_deg"),
    ({"name": "5", "points_deg": [[0, 0]]}, "only read for pattern='user'"),
    ({"name": "5", "level_deg": 75.0}, r"level_deg=75.0 must be a latitude in \[0, 60\] degrees"),
    ({"name": "5", "level_deg": "10"}, r"level_deg='10' must be a latitude"),
    ({"name": "9", "level_deg": 10.0}, "level_deg=10.0 is only read for pattern='5'"),
])
def test_bad_patterns_are_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        qualification_pattern(**kwargs)


def test_fit_recovers_a_shifted_tip_and_a_larger_effective_radius_per_trial():
    n = touch_normals(qualification_pattern("9"), 45.0, 90.0)
    shift = np.array([[1e-6, -2e-6, 0.5e-6], [0.0, 0.0, 0.0]])
    grow = np.array([3e-6, -1e-6])
    pts = C_SPHERE + shift[:, None, :] + (R_SPHERE + R_TIP + grow)[:, None, None] * n
    q = fit_qualification(pts, sphere_diameter=2 * R_SPHERE, reference_centre=C_SPHERE)
    np.testing.assert_allclose(q.tip_radius, R_TIP + grow, rtol=0, atol=1e-13)
    np.testing.assert_allclose(q.offset, shift, rtol=0, atol=1e-13)
    np.testing.assert_allclose(q.correct(pts)[0], pts[0] - shift[0], rtol=0, atol=1e-13)
    with pytest.raises(ValueError, match="does not match the touches"):
        fit_qualification(pts, sphere_diameter=0.05, reference_centre=C_SPHERE)
    with pytest.raises(ValueError, match="k >= 4"):
        fit_qualification(pts[:, :3], sphere_diameter=0.0254, reference_centre=C_SPHERE)


def test_a_qualification_of_another_angle_is_refused_and_batches_concatenate():
    q = _qualification(qualification_pattern("5"))
    bore = _bore(0.0)
    other = ContactBatch(tip_center=bore.tip_center, axes=bore.axes, direction=bore.direction, a_deg=45.0,
                         b_deg=0.0, stylus_length=L, tip_diameter=2 * R_TIP)
    measurand = CircleMeasurand(normal=np.array([0.0, 0, 1]), plane_point=C_BORE, tip_radius=R_TIP)
    with pytest.raises(ValueError, match="a_deg=45.0; the qualification is of a_deg=0.0"):
        estimate_uncertainty(other, error_model=ErrorModel(()), measurand=measurand, trials=20, seed=0,
                             qualification=q)
    both = concatenate_batches(q.contacts, bore)
    assert both.n == 9
    np.testing.assert_array_equal(both.tip_center[5:], bore.tip_center)
    np.testing.assert_array_equal(both.part_origin[:5], q.contacts.part_origin)
