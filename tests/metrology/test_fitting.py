"""Batched fits, covariance, orientation, tip compensation and bad input of the fitting module."""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pytest
from scipy.optimize import least_squares

from avcmm_drake.metrology import fitting as F

OFFSET = np.array([0.61, -0.42, 0.55])  # m, patterns sit about 1 m from the origin
S2 = np.sqrt(2.0)


def _ring(n, r, z=0.0, start_deg=0.0):
    t = np.radians(start_deg) + np.linspace(0, 2 * np.pi, n, endpoint=False)
    return np.c_[r * np.cos(t), r * np.sin(t), np.full(n, z)]


def _patterns():
    """Nominal point patterns for every element, and the fit to call."""
    t = np.radians([0, 40, 80, 130, 170, 220, 260, 300, 340, 20])
    cyl = np.c_[0.02 * np.cos(t), 0.02 * np.sin(t), np.linspace(0, 0.03, t.size)]
    h = np.linspace(0.01, 0.03, t.size)
    cone = np.c_[h * np.tan(0.5) * np.cos(t), h * np.tan(0.5) * np.sin(t), h]
    polar = np.radians([10, 50, 80, 110, 140, 60, 30])
    az = np.radians([0, 60, 130, 200, 270, 320, 20])
    sph = 0.0125 * np.c_[np.sin(polar) * np.cos(az), np.sin(polar) * np.sin(az), np.cos(polar)]
    return {
        "line": (F.fit_line, np.c_[np.zeros(6), np.zeros(6), np.linspace(0, 0.1, 6)], {}),
        "plane": (F.fit_plane, np.r_[_ring(5, 0.03), [[0.0, 0.0, 0.0]]], {}),
        "circle3d": (F.fit_circle, _ring(7, 0.019), {}),
        "circle2d": (
            F.fit_circle,
            _ring(4, 0.019),
            {"normal": [0, 0, 1], "plane_point": OFFSET + [0, 0, 0.001]},
        ),
        "sphere": (F.fit_sphere, sph, {}),
        "cylinder": (F.fit_cylinder, cyl, {}),
        "cone": (F.fit_cone, cone, {}),
    }


PATTERNS = _patterns()


def _perturbed(rng, nominal, M, sigma=2e-6):
    return OFFSET + nominal + rng.normal(scale=sigma, size=(M,) + nominal.shape)


def _array_fields(res):
    return {
        f.name: getattr(res, f.name)
        for f in dataclasses.fields(res)
        if f.name not in ("parameter_names", "parameter_units", "dof")
    }


@pytest.mark.parametrize("name", sorted(PATTERNS))
def test_batched_equals_single(name):
    fit, nominal, kw = PATTERNS[name]
    pts = _perturbed(np.random.default_rng(1), nominal, 5)
    batch = fit(pts, **kw)
    assert np.shape(batch.converged) == (5,)
    size = np.sqrt(np.mean(np.sum((nominal - nominal.mean(0)) ** 2, axis=1)))  # m
    for m in range(5):
        single = fit(pts[m], **kw)
        for key, value in _array_fields(single).items():
            got = np.asarray(getattr(batch, key))[m]
            assert got.shape == np.shape(value), key
            if key == "iterations":
                # A count, not a result: the stopping test compares a step with a tolerance, and a
                # step that lands within rounding of it may stop one iteration earlier or later
                # on another CPU (SIMD summation order); the fitted values below are what must agree.
                assert abs(int(got) - int(value)) <= 1, (key, int(got), int(value))
                continue
            # 1e-12 relative.  Residuals are differences of lengths of the element's
            # size, so "relative" is to that size; off-diagonal covariance and frame
            # entries near zero are relative to the largest entry of the field.
            ref = (
                size
                if key in ("residuals", "out_of_plane", "form_error")
                else np.max(np.abs(value))
            )
            np.testing.assert_allclose(got, value, rtol=1e-12, atol=1e-12 * ref, err_msg=key)


def test_batched_blocks_join_in_order(monkeypatch):
    """More sets than one block: the joined result equals the set-by-set fits."""
    monkeypatch.setattr(F, "CHUNK", 3)
    fit, nominal, kw = PATTERNS["circle2d"]
    pts = _perturbed(np.random.default_rng(2), nominal, 8)
    start = fit(OFFSET + nominal, **kw)
    for st in (None, start):
        batch = fit(pts, start=st, **kw)
        assert batch.radius.shape == (8,) and batch.residuals.shape == (8, 4)
        for m in (0, 4, 7):
            single = fit(pts[m], start=st, **kw)
            np.testing.assert_allclose(batch.center[m], single.center, rtol=1e-12, atol=0)
            np.testing.assert_allclose(batch.radius[m], single.radius, rtol=1e-12, atol=0)


def test_warm_start_from_nominal_gives_the_same_fit():
    fit, nominal, kw = PATTERNS["cylinder"]
    pts = _perturbed(np.random.default_rng(3), nominal, 4)
    cold = fit(pts, **kw)
    warm = fit(pts, start=fit(OFFSET + nominal), **kw)
    # Both converge to the same minimum; differences are the convergence tolerance
    # (1e-10 of the 20 mm scale).
    np.testing.assert_allclose(warm.radius, cold.radius, rtol=0, atol=1e-11)
    np.testing.assert_allclose(np.abs(warm.axis @ [0, 0, 1]), 1.0, rtol=0, atol=1e-6)


def test_circle_in_plane_four_points_hand_computed_covariance():
    """Four points at 0/90/180/270 deg with radial deviations eps*(1,-1,1,-1).

    These deviations are orthogonal to the Jacobian columns (-cos, -sin, -1), so
    the fit is the nominal circle, residuals are the deviations, s^2 = 4 eps^2 /
    (4 - 3) and J^T J = diag(2, 2, 4): covariance diag(2, 2, 1) eps^2.
    """
    eps, r = 1e-6, 0.019
    dev = eps * np.array([1, -1, 1, -1])
    t = np.radians([0, 90, 180, 270])
    pts = OFFSET + np.c_[(r + dev) * np.cos(t), (r + dev) * np.sin(t), [1e-6, 0, -2e-6, 0]]
    fit = F.fit_circle(pts, normal=[0, 0, 1], plane_point=OFFSET)
    np.testing.assert_allclose(fit.center, OFFSET, rtol=0, atol=1e-15)
    assert abs(fit.radius - r) <= 1e-15
    np.testing.assert_allclose(fit.residuals, dev, rtol=0, atol=1e-15)
    np.testing.assert_allclose(fit.form_error, 2 * eps, rtol=1e-9, atol=0)
    np.testing.assert_allclose(fit.out_of_plane, [1e-6, 0, -2e-6, 0], rtol=0, atol=1e-15)
    np.testing.assert_allclose(fit.covariance, np.diag([2, 2, 1]) * eps**2, rtol=1e-9, atol=1e-30)
    assert fit.dof == 1 and fit.parameter_names == ("x0", "y0", "radius")


def test_sphere_matches_scipy_least_squares_and_its_covariance():
    """Second method: scipy's trust-region least squares, with the sphere's Jacobian
    -(x - c)/|x - c|, -1 written here from the distance formula."""
    rng = np.random.default_rng(4)
    _, nominal, _ = PATTERNS["sphere"]
    pts = OFFSET + nominal + rng.normal(scale=5e-6, size=nominal.shape)
    fit = F.fit_sphere(pts)

    def resid(b):
        return np.linalg.norm(pts - b[:3], axis=1) - b[3]

    def jac(b):
        D = pts - b[:3]
        return np.c_[-D / np.linalg.norm(D, axis=1)[:, None], -np.ones(len(pts))]

    sol = least_squares(resid, np.r_[OFFSET, 0.012], jac=jac, xtol=1e-15, ftol=1e-15, gtol=1e-15)
    # Both solve to rounding of 1 m coordinates (~1e-16 m) times the conditioning.
    np.testing.assert_allclose(fit.center, sol.x[:3], rtol=0, atol=1e-14)
    np.testing.assert_allclose(fit.radius, sol.x[3], rtol=0, atol=1e-14)
    J = jac(sol.x)
    s2 = np.sum(sol.fun**2) / (len(pts) - 4)
    cov = s2 * np.linalg.inv(J.T @ J)
    np.testing.assert_allclose(fit.covariance, cov, rtol=1e-9, atol=0)


def test_circle_3d_residual_parts_and_three_point_circle():
    """Three points determine the circle exactly: zero residuals, dof 0, NaN covariance."""
    pts = OFFSET + np.array([[0.01, 0, 0], [0, 0.01, 0], [-0.01, 0, 0]])
    fit = F.fit_circle(pts, hint=[0, 0, 1])
    np.testing.assert_allclose(fit.center, OFFSET, rtol=0, atol=1e-15)
    np.testing.assert_allclose(fit.normal, [0, 0, 1], rtol=0, atol=1e-14)
    assert abs(fit.radius - 0.01) <= 1e-15
    assert fit.dof == 0 and np.isnan(fit.covariance).all()
    # A point raised by h above the plane adds h to out_of_plane, not to residuals.
    pts4 = np.r_[pts, [OFFSET + [0, -0.01, 0]]]
    pts4[:, 2] += np.array([1, -1, 1, -1]) * 3e-6
    fit4 = F.fit_circle(pts4, hint=[0, 0, 1])
    np.testing.assert_allclose(fit4.out_of_plane, np.array([1, -1, 1, -1]) * 3e-6, atol=1e-15)
    np.testing.assert_allclose(fit4.residuals, 0, atol=1e-15)


def test_orientation_hint_flips_normal_residuals_and_covariance_consistently():
    rng = np.random.default_rng(6)
    _, nominal, _ = PATTERNS["plane"]
    pts = OFFSET + nominal + rng.normal(scale=3e-6, size=nominal.shape)
    up = F.fit_plane(pts, hint=[0, 0, 1])
    down = F.fit_plane(pts, hint=[0, 0, -1])
    np.testing.assert_allclose(down.normal, -up.normal, rtol=0, atol=0)
    np.testing.assert_allclose(down.residuals, -up.residuals, rtol=0, atol=0)
    assert up.normal[2] > 0
    np.testing.assert_allclose(np.diag(down.covariance), np.diag(up.covariance), rtol=1e-12)
    np.testing.assert_allclose(down.frame[:, 2], down.normal, rtol=0, atol=0)
    assert np.linalg.det(down.frame) == pytest.approx(1.0, abs=1e-12)


def test_line_straightness_is_twice_the_largest_distance():
    # y deviations (2, -1, -2, -1, 2) um have zero mean and zero correlation with x,
    # so the least-squares line is y = 0 and the distances are |y|.
    y = np.array([2, -1, -2, -1, 2]) * 1e-6
    pts = np.c_[np.arange(5) * 0.01, y, np.zeros(5)] + OFFSET
    fit = F.fit_line(pts, hint=[1, 0, 0])
    np.testing.assert_allclose(fit.residuals, np.abs(y), rtol=0, atol=1e-15)
    np.testing.assert_allclose(fit.direction, [1, 0, 0], rtol=0, atol=1e-15)
    assert fit.form_error == pytest.approx(4e-6, abs=1e-15)


def test_cone_outputs_are_consistent():
    fit, nominal, _ = PATTERNS["cone"]
    res = fit(OFFSET + nominal)
    np.testing.assert_allclose(res.apex, OFFSET, rtol=0, atol=1e-12)
    np.testing.assert_allclose(res.half_angle, 0.5, rtol=0, atol=1e-12)
    np.testing.assert_allclose(res.axis, [0, 0, 1], rtol=0, atol=1e-12)
    # radius at point = distance from apex along the axis times tan(half angle)
    along = (res.point - res.apex) @ res.axis
    np.testing.assert_allclose(res.radius, along * np.tan(res.half_angle), rtol=1e-12)


def test_nonconvergence_is_reported_not_hidden():
    fit, nominal, _ = PATTERNS["cylinder"]
    pts = OFFSET + nominal
    tilted = F.fit_cylinder(pts)
    start = dataclasses.replace(tilted, axis=np.array([0.3, 0.0, 1.0]) / np.hypot(0.3, 1.0))
    with pytest.warns(RuntimeWarning, match="1 of 1 point sets did not converge within max_iter=1"):
        res = F.fit_cylinder(pts, start=start, max_iter=1)
    assert res.converged is False and res.iterations == 1


def test_nonconvergence_of_the_multistart_is_reported():
    """max_iter below what the data need: every start stops early and the fit says so."""
    fit, nominal, _ = PATTERNS["cone"]
    pts = _perturbed(np.random.default_rng(12), nominal, 2, sigma=20e-6)
    with pytest.warns(RuntimeWarning, match="2 of 2 point sets did not converge within max_iter=2"):
        res = F.fit_cone(pts, max_iter=2)
    assert not res.converged.any() and (res.iterations <= 2).all()


def test_converged_fit_emits_no_warning():
    fit, nominal, kw = PATTERNS["circle3d"]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert fit(OFFSET + nominal, **kw).converged is True


# ---------------------------------------------------------------- tip compensation


def _tips(surface, outward, r_tip):
    """Tip centres touching a surface at points with normals pointing out of the material."""
    return surface + r_tip * outward


R_TIP = 0.0015  # m


def test_compensate_bore_and_boss_round_trip():
    ring = OFFSET + _ring(8, 0.019)
    radial = (ring - OFFSET) / 0.019
    bore = F.fit_circle(_tips(ring, -radial, R_TIP), normal=[0, 0, 1], plane_point=OFFSET)
    boss = F.fit_circle(_tips(ring, radial, R_TIP), normal=[0, 0, 1], plane_point=OFFSET)
    assert abs(F.compensate_tip(bore, R_TIP, "inner").radius - 0.019) <= 1e-9
    assert abs(F.compensate_tip(boss, R_TIP, "outer").radius - 0.019) <= 1e-9
    np.testing.assert_allclose(F.compensate_tip(bore, R_TIP, "inner").center, OFFSET, atol=1e-9)


def test_compensate_sphere_cylinder_round_trip():
    _, sph, _ = PATTERNS["sphere"]
    u = sph / np.linalg.norm(sph, axis=1, keepdims=True)
    ball = F.fit_sphere(_tips(OFFSET + sph, u, R_TIP))
    assert abs(F.compensate_tip(ball, R_TIP, "outer").radius - 0.0125) <= 1e-9
    _, cyl, _ = PATTERNS["cylinder"]
    radial = cyl * [1, 1, 0] / 0.02
    hole = F.fit_cylinder(_tips(OFFSET + cyl, -radial, R_TIP))
    surf = F.compensate_tip(hole, R_TIP, "inner")
    assert abs(surf.radius - 0.02) <= 1e-9


@pytest.mark.parametrize("side", ["inner", "outer"])
def test_compensate_cone_round_trip(side):
    _, cone, _ = PATTERNS["cone"]
    alpha = 0.5
    radial = cone * [1, 1, 0]
    radial /= np.linalg.norm(radial, axis=1, keepdims=True)
    geometric_out = np.cos(alpha) * radial - np.sin(alpha) * np.array([0, 0, 1])
    out_of_material = -geometric_out if side == "inner" else geometric_out
    tips = F.fit_cone(_tips(OFFSET + cone, out_of_material, R_TIP))
    surf = F.compensate_tip(tips, R_TIP, side)
    np.testing.assert_allclose(surf.apex, OFFSET, rtol=0, atol=1e-9)
    assert abs(surf.half_angle - alpha) <= 1e-9
    along = (surf.point - surf.apex) @ surf.axis
    assert abs(surf.radius - along * np.tan(alpha)) <= 1e-9


def test_compensate_plane_and_line_round_trip():
    _, flat, _ = PATTERNS["plane"]
    surface = OFFSET + flat
    up = np.array([0.0, 0.0, 1.0])
    fit = F.fit_plane(_tips(surface, up, R_TIP), hint=up)
    surf = F.compensate_tip(fit, R_TIP)
    assert abs((surf.point - OFFSET) @ surf.normal) <= 1e-9
    same = F.compensate_tip(fit, R_TIP, toward_material=[0.1, 0, -1])
    np.testing.assert_allclose(same.point, surf.point, rtol=0, atol=0)
    _, edge, _ = PATTERNS["line"]
    line = F.fit_line(_tips(OFFSET + edge, np.array([1.0, 0, 0]), R_TIP), hint=up)
    comp = F.compensate_tip(line, R_TIP, toward_material=[-1, 0, 0.3])
    np.testing.assert_allclose(comp.point[:2], OFFSET[:2], rtol=0, atol=1e-9)


def test_compensate_batched_result():
    fit, nominal, kw = PATTERNS["circle2d"]
    res = fit(_perturbed(np.random.default_rng(8), nominal, 3), **kw)
    comp = F.compensate_tip(res, R_TIP, "inner")
    np.testing.assert_allclose(comp.radius, res.radius + R_TIP, rtol=0, atol=1e-18)


# ---------------------------------------------------------------- bad input

LINE3 = np.array([[0, 0, 0], [1, 1, 1], [2, 2, 2.0]]) * 0.01
SQUARE = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0.0]]) * 0.01

BAD = [
    (
        F.fit_plane,
        np.zeros((4, 2)),
        {},
        r"fit_plane: points must have shape \(n, 3\) or \(M, n, 3\); got shape \(4, 2\)",
    ),
    (F.fit_plane, np.zeros((2, 3, 4, 3)), {}, r"points must have shape .*got shape \(2, 3, 4, 3\)"),
    (F.fit_sphere, SQUARE[:3], {}, r"fit_sphere: needs at least 4 points per set; got n=3"),
    (F.fit_cone, SQUARE, {}, r"fit_cone: needs at least 6 points per set; got n=4"),
    (
        F.fit_line,
        [[0, 0, 0], [0, np.nan, 0]],
        {},
        r"fit_line: points contains NaN or inf \(first at points\[1\]\)",
    ),
    (
        F.fit_circle,
        np.stack([SQUARE, SQUARE + [0, 0, np.inf]]),
        {},
        r"NaN or inf \(first at points\[1, 0\]\)",
    ),
    (F.fit_line, [[1, 2, 3], [1, 2, 3]], {}, r"fit_line: all points of points are coincident"),
    (
        F.fit_plane,
        LINE3,
        {},
        r"fit_plane: points are collinear; a plane needs 3 non-collinear points",
    ),
    (
        F.fit_circle,
        LINE3,
        {},
        r"fit_circle: points are collinear; a circle needs 3 non-collinear points",
    ),
    (
        F.fit_circle,
        np.stack([SQUARE, np.r_[LINE3, [[0.03, 0.03, 0.03]]]]),
        {},
        r"fit_circle: points\[1\] are collinear",
    ),
    (
        F.fit_circle,
        [[0, 0, 0], [0.01, 0, 0.01], [0.02, 0, 0.005], [0.03, 0, 0.02]],
        {"normal": [0, 0, 1], "plane_point": [0, 0, 0]},
        r"collinear after projection on the given plane",
    ),
    (
        F.fit_sphere,
        np.r_[LINE3, [[0.03, 0.03, 0.03]]],
        {},
        r"fit_sphere: points are collinear; a sphere needs 4 points not in one plane",
    ),
    (
        F.fit_sphere,
        SQUARE,
        {},
        r"fit_sphere: points are coplanar; a sphere needs 4 points not in one plane",
    ),
    (F.fit_cylinder, np.r_[LINE3, LINE3 * 2], {}, r"fit_cylinder: points are collinear"),
    (F.fit_circle, SQUARE, {"normal": [0, 0, 1]}, r"give both normal and plane_point"),
    (
        F.fit_circle,
        SQUARE,
        {"normal": [0, 0, 0], "plane_point": [0, 0, 0]},
        r"normal must be a non-zero vector",
    ),
    (F.fit_plane, SQUARE, {"hint": [0, 1]}, r"fit_plane: hint must be a finite 3-vector"),
    (F.fit_plane, SQUARE, {"hint": [0, 0, 0]}, r"fit_plane: hint must be a non-zero vector"),
    (F.fit_line, SQUARE, {"xtol": 0.0}, r"fit_line: xtol must be a finite number > 0; got 0.0"),
    (F.fit_line, SQUARE, {"max_iter": 0}, r"fit_line: max_iter must be an integer >= 1; got 0"),
    (F.fit_line, SQUARE, {"max_iter": 2.5}, r"max_iter must be an integer >= 1; got 2.5"),
    (
        F.fit_sphere,
        SQUARE + [[0, 0, 0], [0, 0, 0], [0, 0, 0], [0, 0, 0.01]],
        {"start": "x"},
        r"start must be a SphereFit; got str",
    ),
]


@pytest.mark.parametrize("fit, pts, kw, message", BAD)
def test_bad_input_names_the_problem(fit, pts, kw, message):
    with pytest.raises(ValueError, match=message):
        fit(pts, **kw)


def test_bad_batched_start_shape():
    fit, nominal, kw = PATTERNS["circle2d"]
    start = fit(_perturbed(np.random.default_rng(9), nominal, 2), **kw)
    with pytest.raises(
        ValueError, match=r"start.center has shape \(2, 3\); expected one set or M=3"
    ):
        fit(_perturbed(np.random.default_rng(9), nominal, 3), start=start, **kw)


COMP_BAD = [
    ("circle", -1e-3, "inner", {}, r"tip_radius must be finite and >= 0 m; got -0.001"),
    ("circle", 1e-3, None, {}, r"side must be 'inner' or 'outer' for a CircleFit; got None"),
    ("circle", 1e-3, "outer", {}, r"compensated radius is <= 0"),
    (
        "circle",
        1e-3,
        "inner",
        {"toward_material": [0, 0, 1]},
        r"toward_material applies to planes and lines only",
    ),
    ("plane", 1e-3, "inner", {}, r"side must be None for a PlaneFit"),
    (
        "plane",
        1e-3,
        None,
        {"toward_material": [1, 0, 0]},
        r"toward_material is parallel to the plane",
    ),
    ("line", 1e-3, None, {}, r"toward_material is required for a LineFit"),
    (
        "line",
        1e-3,
        None,
        {"toward_material": [0, 0, 1]},
        r"toward_material is parallel to the line",
    ),
]


@pytest.mark.parametrize("kind, r_tip, side, kw, message", COMP_BAD)
def test_compensate_bad_input(kind, r_tip, side, kw, message):
    res = {
        "circle": F.fit_circle(_ring(4, 0.0005), normal=[0, 0, 1], plane_point=[0, 0, 0]),
        "plane": F.fit_plane(SQUARE, hint=[0, 0, 1]),
        "line": F.fit_line(LINE3[:, [0, 0, 2]] * [0, 0, 1] + [0, 0, 0], hint=[0, 0, 1]),
    }[kind]
    with pytest.raises(ValueError, match=message):
        F.compensate_tip(res, r_tip, side, **kw)


# ---------------------------------------------------------------- covariance vs finite differences


def _tilt(R, a, b):
    u = R @ np.array([a, b, 1.0])
    return u / np.linalg.norm(u)


def _perp(w, u):
    return w - (w @ u)[:, None] * u


def _model_residuals(name, res, pts, q):
    """Residuals written from the distance formulas, as functions of the documented local
    parameters q (zero at the solution) in the result's ``frame``."""
    R = res.frame
    if name == "line":
        p, u = res.point + R @ [q[0], q[1], 0], _tilt(R, q[2], q[3])
        w = _perp(pts - p, u)
        return np.r_[w @ R[:, 0], w @ R[:, 1]]
    if name == "plane":
        p, n = res.point + q[0] * R[:, 2], _tilt(R, q[1], q[2])
        return (pts - p) @ n
    if name == "circle3d":
        c, n = res.center + R @ q[:3], _tilt(R, q[3], q[4])
        w = pts - c
        return np.r_[np.linalg.norm(_perp(w, n), axis=1) - (res.radius + q[5]), w @ n]
    if name == "circle2d":
        c = res.center + R @ [q[0], q[1], 0]
        return np.linalg.norm(_perp(pts - c, R[:, 2]), axis=1) - (res.radius + q[2])
    if name == "sphere":
        return np.linalg.norm(pts - (res.center + q[:3]), axis=1) - (res.radius + q[3])
    if name == "cylinder":
        p, u = res.point + R @ [q[0], q[1], 0], _tilt(R, q[2], q[3])
        return np.linalg.norm(_perp(pts - p, u), axis=1) - (res.radius + q[4])
    if name == "cone":
        p, u = res.point + R @ [q[0], q[1], 0], _tilt(R, q[2], q[3])
        w = pts - p
        h, rho = w @ u, np.linalg.norm(_perp(w, u), axis=1)
        al = res.half_angle + q[5]
        return rho * np.cos(al) - h * np.sin(al) - (res.radius + q[4]) * np.cos(al)
    raise AssertionError(name)


@pytest.mark.parametrize("name", sorted(PATTERNS))
@pytest.mark.parametrize("hint_sign", [1.0, -1.0])
def test_covariance_matches_finite_difference_jacobian(name, hint_sign):
    """s^2 (J^T J)^-1 with J by central differences of independently written distances.

    Both hint signs are used so that the frame flip and its parameter signs are
    exercised.  Step 1e-7 (m or rad): rounding of 1 m coordinates gives J errors
    ~1e-16/1e-7 = 1e-9 against entries >= 0.01, truncation ~h^2; 1e-6 relative
    on the covariance has a wide margin.
    """
    fit, nominal, kw = PATTERNS[name]
    pts = _perturbed(np.random.default_rng(10), nominal, 1)[0]
    kw = dict(kw)
    if name in ("line", "plane", "circle3d", "cylinder"):
        kw["hint"] = hint_sign * np.array([0.2, 0.1, 1.0])
    res = fit(pts, **kw)
    assert res.converged
    k = len(res.parameter_names)
    d0 = _model_residuals(name, res, pts, np.zeros(k))
    J = np.empty((d0.size, k))
    h = 1e-7
    for j in range(k):
        e = np.zeros(k)
        e[j] = h
        J[:, j] = (_model_residuals(name, res, pts, e) - _model_residuals(name, res, pts, -e)) / (
            2 * h
        )
    assert np.abs(J.T @ d0).max() <= 1e-9 * np.abs(J).max() * np.abs(d0).max() * d0.size
    cov = np.sum(d0**2) / (d0.size - k) * np.linalg.inv(J.T @ J)
    np.testing.assert_allclose(res.covariance, cov, rtol=1e-6, atol=1e-6 * np.abs(cov).max())


def test_ring_monte_carlo_spread_matches_first_order_theory():
    """Thesis ring gauge, 4 points at 0/90/180/270 deg, each coordinate perturbed by sigma.

    To first order the fitted radius is the mean of the 4 radial deviations, so
    u(d) = 2 sigma / sqrt(4) = sigma, and the centre's in-plane coordinates each
    have u = sigma / sqrt(2).  With M = 40000 trials the relative standard error
    of a standard deviation is 1/sqrt(2M) = 0.35 %; 2 % is about 6 of them.
    """
    sigma, M = 1e-6, 40_000
    r = 38.13735e-3 / 2
    nominal = OFFSET + _ring(4, r)
    pts = nominal + np.random.default_rng(13).normal(scale=sigma, size=(M, 4, 3))
    fit = F.fit_circle(pts, normal=[0, 0, 1], plane_point=OFFSET)
    assert fit.converged.all()
    np.testing.assert_allclose(np.std(2 * fit.radius, ddof=1), sigma, rtol=0.02)
    np.testing.assert_allclose(np.std(fit.center[:, :2], axis=0, ddof=1), sigma / S2, rtol=0.02)
    np.testing.assert_allclose(np.mean(fit.radius), r, rtol=0, atol=5 * sigma / 2 / np.sqrt(M))


def test_compensate_batched_cone_and_plane():
    fit, nominal, _ = PATTERNS["cone"]
    res = fit(_perturbed(np.random.default_rng(14), nominal, 3), start=fit(OFFSET + nominal))
    comp = F.compensate_tip(res, R_TIP, "outer")
    np.testing.assert_allclose(
        comp.apex - res.apex, (R_TIP / np.sin(res.half_angle))[:, None] * res.axis, atol=1e-15
    )
    np.testing.assert_allclose(comp.radius, res.radius - R_TIP / np.cos(res.half_angle), atol=1e-15)
    _, flat, _ = PATTERNS["plane"]
    planes = F.fit_plane(_perturbed(np.random.default_rng(15), flat, 3), hint=[0, 0, 1])
    moved = F.compensate_tip(planes, R_TIP)
    np.testing.assert_allclose(moved.point - planes.point, -R_TIP * planes.normal, atol=1e-15)


def test_circle_in_per_set_planes_equals_set_by_set_fits():
    """Each trial with its own given plane (a part frame aligned per trial)."""
    rng = np.random.default_rng(16)
    _, nominal, _ = PATTERNS["circle2d"]
    pts = _perturbed(rng, nominal, 4)
    normals = np.array([0, 0, 1.0]) + rng.normal(scale=1e-3, size=(4, 3))
    q = OFFSET + rng.normal(scale=1e-5, size=(4, 3))
    batch = F.fit_circle(pts, normal=normals, plane_point=q)
    for m in range(4):
        single = F.fit_circle(pts[m], normal=normals[m], plane_point=q[m])
        np.testing.assert_allclose(batch.center[m], single.center, rtol=1e-12, atol=0)
        np.testing.assert_allclose(batch.radius[m], single.radius, rtol=1e-12, atol=0)
        np.testing.assert_allclose(batch.normal[m], single.normal, rtol=0, atol=1e-15)
        np.testing.assert_allclose(batch.out_of_plane[m], single.out_of_plane, rtol=0, atol=1e-18)
    with pytest.raises(
        ValueError, match=r"normal must have shape \(3,\) or \(M, 3\).*got shape \(3, 3\)"
    ):
        F.fit_circle(pts, normal=normals[:3], plane_point=q)


def test_warm_started_cylinder_refuses_collinear_points():
    """The warm path's rank test (no eigenproblem for clearly spread sets) still refuses a line."""
    fit, nominal, _ = PATTERNS["cylinder"]
    start = F.fit_cylinder(OFFSET + nominal)
    line = np.r_[LINE3, LINE3 * 2]
    with pytest.raises(ValueError, match=r"fit_cylinder: points\[1\] are collinear"):
        F.fit_cylinder(np.stack([OFFSET + nominal[: len(line)], line]), start=start)
