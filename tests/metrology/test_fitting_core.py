"""The closed-form kernels behind the batched fits, against LAPACK and a second method."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import least_squares

from avcmm_drake.metrology import fitting as F
from avcmm_drake.metrology import fitting_core as FC


def _centred(X):
    return X - X.mean(axis=1, keepdims=True)


def _sets(rng):
    """(name, X (3, n, M)) point sets with every eigenvalue pattern a fit meets."""
    t = np.radians([0, 90, 180, 270])
    ring = np.stack([np.cos(t), np.sin(t), 0 * t])[:, :, None]
    line = np.linspace(0, 1, 5)[None, :, None] * rng.normal(size=(3, 1, 300))
    return [
        ("anisotropic", rng.normal(size=(3, 6, 300)) * np.array([3.0, 1.0, 0.01])[:, None, None]),
        ("noisy ring (double eigenvalue on top)", ring + rng.normal(scale=1e-6, size=(3, 4, 300))),
        ("exact ring", np.repeat(ring, 3, axis=2)),
        ("near collinear (double eigenvalue at zero)", line + rng.normal(scale=1e-12, size=(3, 5, 300))),
        ("isotropic", rng.normal(size=(3, 40, 300))),
        ("axis-aligned box", np.repeat(np.diag([3.0, 2.0, 1.0])[:, :, None], 2, axis=2) * [[[1], [-1], [1]]]),
    ]


@pytest.mark.parametrize("case", range(6))
def test_principal_axes_closed_form_agrees_with_lapack(case):
    name, X = _sets(np.random.default_rng(7))[case]
    X = _centred(X)
    sv, axes = FC.principal_axes(X)
    C = np.einsum("inm,jnm->mij", X, X)
    w, _ = np.linalg.eigh(C)
    sv_ref = np.sqrt(np.clip(w[:, ::-1], 0, None)).T
    # Both read the eigenvalues off the scatter matrix: ~1e-8 of the largest singular value.
    np.testing.assert_allclose(sv, sv_ref, rtol=0, atol=5e-8 * sv_ref[0].max(), err_msg=name)
    assert np.all(np.diff(sv, axis=0) <= 1e-12 * sv[0]), name
    np.testing.assert_allclose(np.einsum("ijm,ikm->jkm", axes, axes), np.broadcast_to(
        np.eye(3)[:, :, None], axes.shape), rtol=0, atol=1e-14, err_msg=name)
    # Eigen equation C v = lambda v, to the rounding of C.
    lhs = np.einsum("mij,jkm->ikm", C, axes)
    np.testing.assert_allclose(lhs, axes * (sv**2)[None], rtol=0, atol=1e-9 * sv[0].max() ** 2, err_msg=name)


def test_plane_normals_are_the_least_spread_axis_and_flag_collinear_sets():
    rng = np.random.default_rng(3)
    X = _centred(rng.normal(size=(3, 8, 500)) * np.array([2.0, 1.0, 0.05])[:, None, None])
    normal, sv = FC.plane_normals(X)
    _, axes = FC.principal_axes(X)
    np.testing.assert_allclose(np.abs(np.sum(normal * axes[:, 2], axis=0)), 1.0, rtol=0, atol=1e-12)
    line = _centred(np.linspace(0, 1, 4)[None, :, None] * rng.normal(size=(3, 1, 10)))
    _, sv_line = FC.plane_normals(line)
    assert np.all(sv_line[1] <= FC.RANK_RTOL * sv_line[0])
    with pytest.raises(ValueError, match=r"points\[0\] are collinear"):
        F.fit_circle(np.transpose(line, (2, 1, 0)) + 0.5)  # (M, n, 3) sets about 0.5 m


def test_cholesky_step_equals_the_qr_step_and_factor():
    rng = np.random.default_rng(5)
    J = rng.normal(size=(6, 10, 50))
    d = rng.normal(size=(10, 50))
    p_qr, T_qr, ok_qr = FC.qr_lstsq(list(J), d)
    N = np.einsum("imk,jmk->ijk", J, J)
    g = np.einsum("imk,mk->ik", J, d)
    p_ch, T_ch, ok_ch = FC.cholesky_lstsq(N, g)
    assert ok_qr.all() and ok_ch.all()
    np.testing.assert_allclose(p_ch, p_qr, rtol=0, atol=1e-12)
    np.testing.assert_allclose(T_ch, T_qr, rtol=0, atol=1e-12)
    # A rank-deficient set (two equal columns) is flagged, its step zero.
    N[1, :, 0], N[:, 1, 0] = N[0, :, 0], N[:, 0, 0]
    N[1, 1, 0] = N[0, 0, 0]
    p, _, ok = FC.cholesky_lstsq(N, g)
    assert not ok[0] and ok[1:].all() and np.all(p[:, 0] == 0.0)


def test_circle_3d_normal_equations_match_scipy_least_squares_and_its_covariance():
    rng = np.random.default_rng(11)
    n_hat = np.array([0.3, -0.5, 0.81]) / np.linalg.norm([0.3, -0.5, 0.81])
    R = FC.frames_from_axis(n_hat[:, None])[:, :, 0]
    t = np.radians([5, 60, 100, 170, 240, 300, 330])
    pts = np.array([0.4, 0.2, 0.3]) + (R @ np.stack([0.02 * np.cos(t), 0.02 * np.sin(t), 0 * t])).T
    pts = pts + rng.normal(scale=2e-6, size=pts.shape)
    fit = F.fit_circle(pts, hint=n_hat)

    def resid(q):
        c, (th, ph), r = q[:3], q[3:5], q[5]
        nv = np.array([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)])
        D = pts - c
        h = D @ nv
        rho = np.linalg.norm(D - h[:, None] * nv, axis=1)
        return np.r_[rho - r, h]

    th, ph = np.arccos(n_hat[2]), np.arctan2(n_hat[1], n_hat[0])
    sol = least_squares(resid, np.r_[pts.mean(0), th, ph, 0.02], xtol=1e-15, ftol=1e-15, gtol=1e-15)
    nv = np.array([np.sin(sol.x[3]) * np.cos(sol.x[4]), np.sin(sol.x[3]) * np.sin(sol.x[4]), np.cos(sol.x[3])])
    assert fit.converged
    np.testing.assert_allclose(fit.center, sol.x[:3], rtol=0, atol=1e-12)
    np.testing.assert_allclose(fit.normal, nv * np.sign(nv @ n_hat), rtol=0, atol=1e-10)
    assert abs(fit.radius - sol.x[5]) <= 1e-12
    # Radius variance: s^2 (J^T J)^-1 of scipy's Jacobian at the optimum, same model.
    s2 = np.sum(sol.fun**2) / (2 * len(pts) - 6)
    cov = s2 * np.linalg.inv(sol.jac.T @ sol.jac)
    np.testing.assert_allclose(fit.covariance[5, 5], cov[5, 5], rtol=1e-5)


def test_chord_step_equals_the_step_of_the_same_factor():
    """With the factor of the same normal matrix the chord step is the Cholesky step itself."""
    rng = np.random.default_rng(8)
    J = rng.normal(size=(5, 12, 40))
    d = rng.normal(size=(12, 40))
    N = np.einsum("imk,jmk->ijk", J, J)
    g = np.einsum("imk,mk->ik", J, d)
    p, T, ok = FC.cholesky_lstsq(N, g)
    assert ok.all()
    np.testing.assert_allclose(FC.chord_step(T, g), p, rtol=0, atol=1e-12)
    # And it solves the normal equations, an independent check of both.
    np.testing.assert_allclose(np.einsum("ijk,jk->ik", N, p), -g, rtol=0, atol=1e-10)


def _cylinder_sets(rng, M, sigma=1e-6):
    t = np.radians(np.arange(0, 360, 30))
    z = np.tile([0.0, 0.02, 0.04], 4)
    nominal = np.array([0.2, 0.5, 0.3]) + np.c_[0.01 * np.cos(t), 0.01 * np.sin(t), z]
    return nominal, nominal + rng.normal(scale=sigma, size=(M,) + nominal.shape)


def test_cylinder_normal_equations_match_the_explicit_jacobian():
    """The closed-form J^T J and J^T d of the warm-started cylinder against J from _cyl_evaluate."""
    rng = np.random.default_rng(4)
    nominal, pts = _cylinder_sets(rng, 30, sigma=30e-6)
    ps = FC.as_point_sets("t", pts, 5)
    start = F.fit_cylinder(nominal)
    axis = np.broadcast_to((start.axis + [0.01, -0.02, 0.0])[:, None], (3, 30))  # off the optimum
    state = {
        "p": F._norm_point(np.broadcast_to(start.point[:, None], (3, 30)), ps) + 0.01,
        "R": FC.frames_from_axis(F._unit(np.ascontiguousarray(axis))),
        "r": start.radius / ps.scale * 1.01,
    }
    d_ref, J = F._cyl_evaluate(state, ps.X)
    J = np.stack(J)
    d, N, g = F._cyl_normal(state, ps.X)
    np.testing.assert_allclose(d, d_ref, rtol=0, atol=1e-15)
    np.testing.assert_allclose(N, np.einsum("imk,jmk->ijk", J, J), rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(g, np.einsum("imk,mk->ik", J, d_ref), rtol=1e-13, atol=1e-15)
    d2, g2 = F._cyl_gradient(state, ps.X)
    np.testing.assert_allclose(g2, g, rtol=0, atol=0)
    np.testing.assert_allclose(F._cyl_residual(state, ps.X), d, rtol=0, atol=0)


@pytest.mark.parametrize("element", ["circle3d", "cylinder"])
def test_chord_steps_end_where_full_steps_do(monkeypatch, element):
    """Chord steps (the default) against full Gauss-Newton steps only (CHORD_REACH = 0).

    Same fitted elements to rounding, iteration counts equal, covariances within the
    documented relative change (CHORD_REACH); and chord steps were really taken.
    """
    rng = np.random.default_rng(6)
    if element == "circle3d":
        t = np.radians([0, 50, 130, 200, 260, 320])
        nominal = np.array([0.4, 0.2, 0.3]) + np.c_[0.02 * np.cos(t), 0.02 * np.sin(t), 0 * t]
        pts = nominal + rng.normal(scale=3e-6, size=(64,) + nominal.shape)

        def fit(p):
            return F.fit_circle(p)

        keys = ("center", "normal", "radius", "residuals", "out_of_plane")
    else:
        nominal, pts = _cylinder_sets(rng, 64)
        start = F.fit_cylinder(nominal)

        def fit(p):
            return F.fit_cylinder(p, start=start)

        keys = ("point", "axis", "radius", "residuals")
    calls = []
    real = FC.chord_step
    monkeypatch.setattr(FC, "chord_step", lambda T, g: calls.append(g.shape[-1]) or real(T, g))
    with_chord = fit(pts)
    assert calls, "no chord step was tried"
    monkeypatch.setattr(FC, "CHORD_REACH", 0.0)
    calls.clear()
    full = fit(pts)
    assert not calls
    for key in keys:
        np.testing.assert_allclose(getattr(with_chord, key), getattr(full, key), rtol=0, atol=1e-15,
                                   err_msg=key)
    np.testing.assert_array_equal(with_chord.iterations, full.iterations)
    assert with_chord.converged.all() and full.converged.all()
    c1, c2 = with_chord.covariance, full.covariance
    sd = np.sqrt(np.einsum("mii->mi", c2))
    assert np.max(np.abs(c1 - c2) / (sd[:, :, None] * sd[:, None, :])) <= 1e-7


def test_circle_start_through_three_points_is_the_circumcircle():
    """3 points: the start (Kasa's centre, mean distance) is exact, one step confirms it."""
    a, b, c = np.array([0.31, 0.12, 0.05]), np.array([0.35, 0.18, 0.06]), np.array([0.28, 0.2, 0.04])
    la, lb, lc = np.linalg.norm(b - c), np.linalg.norm(a - c), np.linalg.norm(a - b)
    area = 0.5 * np.linalg.norm(np.cross(b - a, c - a))
    fit = F.fit_circle(np.stack([a, b, c]))
    assert fit.converged and fit.iterations == 1
    assert abs(fit.radius - la * lb * lc / (4 * area)) <= 1e-15
    np.testing.assert_allclose(fit.residuals, 0.0, rtol=0, atol=1e-16)


@pytest.mark.parametrize("case", range(6))
def test_least_eigenvalue_agrees_with_lapack(case):
    """Newton on the characteristic polynomial (near-planar sets) or the trigonometric value.

    Near-collinear sets are left out: there plane_normals asks principal_axes (the
    trigonometric value alone keeps only half the digits at a double eigenvalue).
    """
    name, X = _sets(np.random.default_rng(3))[case]
    X = _centred(X)
    C = FC._scatter(X)
    ref = np.linalg.eigvalsh(np.moveaxis(C, -1, 0))  # ascending
    with np.errstate(invalid="ignore", divide="ignore"):
        lam = FC._least_eigenvalue(C)
    used = ~FC._near_collinear(C)
    assert used.any() or "collinear" in name
    np.testing.assert_allclose(lam[used], ref[used, 0], rtol=0, atol=1e-12 * ref[:, -1].max(), err_msg=name)


def test_warm_cylinder_final_residuals_from_the_last_step_match_direct_distances(monkeypatch):
    """Residuals after the converging step as d + J p (no closing evaluation), against
    distances computed independently from the returned axis: |(P - point) x axis| - radius.

    Tolerance 2e-16 m: about two ulps of the 0.5 m coordinates, the rounding of the
    reference itself (the neglected second-order term is below 1e-16 of the 20 mm scale).
    """
    rng = np.random.default_rng(9)
    nominal, pts = _cylinder_sets(rng, 48)
    start = F.fit_cylinder(nominal)
    calls = []
    real = F._CylinderRows.residual
    monkeypatch.setattr(F._CylinderRows, "residual",
                        lambda self, s, X: calls.append(X.shape[-1]) or real(self, s, X))
    fit = F.fit_cylinder(pts, start=start)
    assert fit.converged.all()
    assert not calls, "a closing residual evaluation was made"
    ref = np.linalg.norm(np.cross(pts - fit.point[:, None, :], fit.axis[:, None, :]), axis=-1)
    np.testing.assert_allclose(fit.residuals, ref - fit.radius[:, None], rtol=0, atol=2e-16)
    # Without the linearisation (closing evaluation at the final state) the same residuals.
    monkeypatch.setattr(FC, "CHORD_REACH", 0.0)
    exact = F.fit_cylinder(pts, start=start)
    assert calls
    np.testing.assert_allclose(fit.residuals, exact.residuals, rtol=0, atol=2e-17)


@pytest.mark.parametrize("near", [(0.01, 0.02, 1.0), (1.0, 0.3, 0.2), (0.3, 1.0, 0.1), None])
def test_frames_from_axis_against_the_construction_written_out(near):
    """Frames about one nominal axis (each coordinate axis picked by all) and random ones
    (picks mixed) against the rule written with argmin and np.cross, to the last bit:
    x = e x z / |e x z| with e the coordinate axis of least |z_k|, y = z x x."""
    rng = np.random.default_rng(12)
    z = rng.normal(size=(3, 200)) if near is None else np.array(near)[:, None] + 1e-3 * rng.normal(size=(3, 200))
    z /= np.linalg.norm(z, axis=0)
    e = np.eye(3)[np.argmin(np.abs(z), axis=0)]  # (M, 3)
    x = np.cross(e, z.T)
    x /= np.sqrt(np.sum(x * x, axis=1))[:, None]
    y = np.cross(z.T, x)
    ref = np.stack([x.T, y.T, z], axis=1)
    R = FC.frames_from_axis(z)
    np.testing.assert_allclose(R, ref, rtol=0, atol=0)  # the same numbers (a zero's sign aside)
    np.testing.assert_allclose(np.einsum("ijm,ikm->jkm", R, R), np.eye(3)[:, :, None] * np.ones(200),
                               rtol=0, atol=1e-15)


def test_circle3d_final_residuals_from_the_last_step_match_direct_distances(monkeypatch):
    """4-point rings fitted in 3D converge in the first step; their residuals (in-plane and
    out-of-plane, d + J p from that step's evaluation) against distances computed from the
    returned circle: |w - (w.n) n| - radius and w.n, w = P - center.  Tolerance as for the
    cylinder (2e-16 m, two ulps of 0.5 m coordinates)."""
    rng = np.random.default_rng(14)
    t = np.radians([0, 90, 180, 270])
    nominal = np.array([0.45, 0.3, 0.12]) + np.c_[0.019 * np.cos(t), 0.019 * np.sin(t), 0 * t]
    pts = nominal + rng.normal(scale=1e-6, size=(64,) + nominal.shape)
    calls = []
    real = F._local
    monkeypatch.setattr(F, "_local", lambda *a: calls.append(1) or real(*a))
    fit = F.fit_circle(pts)
    assert fit.converged.all() and (fit.iterations == 1).all()
    assert len(calls) == 1, "the residuals were evaluated again at the final state"
    w = pts - fit.center[:, None, :]
    h = np.einsum("mni,mi->mn", w, fit.normal)
    rho = np.linalg.norm(w - h[..., None] * fit.normal[:, None, :], axis=-1)
    np.testing.assert_allclose(fit.out_of_plane, h, rtol=0, atol=2e-16)
    np.testing.assert_allclose(fit.residuals, rho - fit.radius[:, None], rtol=0, atol=2e-16)


def test_warm_cylinder_residuals_when_only_some_sets_converge_with_a_tiny_step(monkeypatch):
    """xtol = 1e-5 with 1 um and 30 um noise mixed: the 1 um sets converge with a step below
    CHORD_REACH (residuals d + J p), the 30 um sets with a larger one (evaluated again, only
    those); all residuals against the direct distances."""
    rng = np.random.default_rng(6)
    nominal, _ = _cylinder_sets(rng, 1)
    sigma = np.where(np.arange(40) % 2 == 0, 1e-6, 30e-6)[:, None, None]
    pts = nominal + sigma * rng.normal(size=(40,) + nominal.shape)
    calls = []
    real = F._CylinderRows.residual
    monkeypatch.setattr(F._CylinderRows, "residual",
                        lambda self, s, X: calls.append(X.shape[-1]) or real(self, s, X))
    fit = F.fit_cylinder(pts, start=F.fit_cylinder(nominal), xtol=1e-5)
    assert fit.converged.all()
    assert len(calls) == 1 and 20 <= calls[0] < 40  # the 30 um sets, not all
    ref = np.linalg.norm(np.cross(pts - fit.point[:, None, :], fit.axis[:, None, :]), axis=-1)
    np.testing.assert_allclose(fit.residuals, ref - fit.radius[:, None], rtol=0, atol=2e-16)
