"""Speed of the batched least-squares fits used by the reuse-method Monte Carlo.

Printed side by side, measured in the same run:

- 10**6 four-point circles in a given plane (the thesis ring gauge: 4 points at
  0/90/180/270 deg on a 38.137 mm bore, perturbed by 1 um), in one batched
  ``fit_circle`` call, from the default algebraic start and warm-started from
  the fit of the nominal pattern (target <= 2 s);
- the same 10**6 circles fitted in 3D (the plane estimated too, 6 parameters,
  the call a user writes first), with its time as a ratio to the in-plane fit
  measured just before (target <= 2);
- the same fits in a per-set Python loop (one ``fit_circle`` call per set, as
  the thesis's ``amcSim`` runs one trial after another), timed on 2000 sets and
  extrapolated to 10**6; the ratio of the two;
- the honest reference: the lean per-set fit a competent user writes without this
  library (:func:`lean_circle_fit`: plane coordinates, an algebraic start and
  Gauss-Newton steps by ``numpy.linalg.lstsq``, the same least-squares circle to
  rounding), looped the same way; the batched call's ratio against it;
- 10**4 five-point spheres (the design's 5-point sphere Monte Carlo) batched
  and looped the same way;
- 10**5 twelve-point cylinders warm-started from the nominal fit, 10**3 from
  the default multi-start, and a per-set loop of the multi-start fit; the
  warm-started time as a ratio to two in-plane circle fits of the same number
  of sets (10**5) timed beside it in the same run (a fit of M = 10**4 sets
  would carry fixed per-call costs that the circle at 10**6 spreads thinner):
  the 4-point ring circle (the issue's reading, target <= 2) and a circle in
  the cylinder's cross-section plane fitted to the same twelve points (the
  like-for-like reading: the same data per set, 3 parameters instead of 5).

The batched and looped results are compared on the looped subset (they are the
same code, so they agree to rounding).

Run: .venv/bin/python benchmarks/bench_fitting.py
"""

from __future__ import annotations

import time

import numpy as np
from _lean import lean_circle_fit
from _timing import best_of

from avcmm_drake.metrology.fitting import fit_circle, fit_cylinder, fit_sphere

M_CIRCLE = 1_000_000
M_SPHERE = 10_000
M_CYL_WARM, M_CYL_COLD, CYL_LOOP = 100_000, 1_000, 100
LOOP_SETS = 2000
SIGMA = 1e-6  # m, perturbation of each coordinate
RING_CENTER = np.array([0.45, 0.30, 0.12])  # m, in the part's x'y' plane
BORE_R = 38.13735e-3 / 2


def ring_pattern():
    t = np.radians([0, 90, 180, 270])
    return RING_CENTER + np.c_[BORE_R * np.cos(t), BORE_R * np.sin(t), np.zeros(4)]


def sphere_pattern():
    polar = np.radians([0, 60, 60, 60, 60])
    az = np.radians([0, 0, 90, 180, 270])
    r = 0.0125
    return (
        np.array([0.3, 0.2, 0.1])
        + r * np.c_[np.sin(polar) * np.cos(az), np.sin(polar) * np.sin(az), np.cos(polar)]
    )


def cylinder_pattern():
    t = np.radians(np.arange(0, 360, 30))
    z = np.tile([0.0, 0.02, 0.04], 4)
    return np.array([0.2, 0.5, 0.3]) + np.c_[0.01 * np.cos(t), 0.01 * np.sin(t), z]


def main():
    rng = np.random.default_rng(20261212)
    plane = {"normal": [0.0, 0.0, 1.0], "plane_point": RING_CENTER}
    nominal = ring_pattern()
    pts = nominal + rng.normal(scale=SIGMA, size=(M_CIRCLE,) + nominal.shape)
    start = fit_circle(nominal, **plane)

    t_cold, cold = best_of(lambda: fit_circle(pts, **plane))
    t_warm, warm = best_of(lambda: fit_circle(pts, start=start, **plane))

    t_3d, c3d = best_of(lambda: fit_circle(pts))

    def loop():
        return [fit_circle(pts[m], **plane).radius for m in range(LOOP_SETS)]

    t_loop, radii = best_of(loop, repeat=1)
    t_loop_full = t_loop / LOOP_SETS * M_CIRCLE
    diff = np.max(np.abs(np.array(radii) - cold.radius[:LOOP_SETS]))

    def lean():
        return [lean_circle_fit(pts[m], plane["normal"], plane["plane_point"]) for m in range(LOOP_SETS)]

    t_lean, lean_radii = best_of(lean, repeat=1)
    t_lean_full = t_lean / LOOP_SETS * M_CIRCLE
    lean_diff = np.max(np.abs(np.array(lean_radii) - cold.radius[:LOOP_SETS]))
    print(f"4-point circle in a given plane, M = {M_CIRCLE:,} sets")
    print(
        f"  batched, algebraic start : {t_cold:8.3f} s  (all converged: {cold.converged.all()}, "
        f"iterations {np.bincount(cold.iterations).tolist()})"
    )
    print(
        f"  batched, warm start      : {t_warm:8.3f} s  (all converged: {warm.converged.all()}, "
        f"iterations {np.bincount(warm.iterations).tolist()})"
    )
    print(
        f"  per-set loop             : {t_loop_full:8.1f} s  (extrapolated from {LOOP_SETS} sets: "
        f"{t_loop / LOOP_SETS * 1e6:.0f} us/set)"
    )
    print(f"  speed-up (loop / batched): {t_loop_full / t_cold:8.0f} x")
    print(f"  max |radius batched - loop| on the subset: {diff:.1e} m")
    print(
        f"  lean per-set numpy fit   : {t_lean_full:8.1f} s  (extrapolated from {LOOP_SETS} sets: "
        f"{t_lean / LOOP_SETS * 1e6:.0f} us/set; max |radius - batched| {lean_diff:.1e} m)"
    )
    print(f"  speed-up (lean loop / batched): {t_lean_full / t_cold:8.0f} x   <- the honest ratio")
    print(
        f"  3D circle (plane fitted)  : {t_3d:8.3f} s  = {t_3d / t_cold:.2f} x the in-plane fit "
        f"(target <= 2: {'meets' if t_3d <= 2 * t_cold else 'misses'}; all converged: {c3d.converged.all()}, "
        f"max |radius 3D - in-plane| {np.max(np.abs(c3d.radius - cold.radius)):.1e} m)"
    )
    print(f"  u(diameter) from the batch: {2 * np.std(cold.radius, ddof=1) * 1e6:.3f} um")
    target = "meets" if t_cold <= 2.0 else "misses"
    print(f"  target <= 2 s: {target}")

    snom = sphere_pattern()
    spts = snom + rng.normal(scale=SIGMA, size=(M_SPHERE,) + snom.shape)
    t_sb, sb = best_of(lambda: fit_sphere(spts))

    def sloop():
        return [fit_sphere(spts[m]).radius for m in range(LOOP_SETS)]

    t_sl, sr = best_of(sloop, repeat=1)
    t_sl_full = t_sl / LOOP_SETS * M_SPHERE
    print(f"5-point sphere, M = {M_SPHERE:,} sets")
    print(
        f"  batched                  : {t_sb * 1e3:8.1f} ms (all converged: {sb.converged.all()})"
    )
    print(f"  per-set loop             : {t_sl_full * 1e3:8.1f} ms (extrapolated from {LOOP_SETS})")
    print(f"  speed-up (loop / batched): {t_sl_full / t_sb:8.0f} x")
    sdiff = np.max(np.abs(np.array(sr) - sb.radius[:LOOP_SETS]))
    print(f"  max |radius batched - loop|: {sdiff:.1e} m")
    cylinders(rng, pts[:M_CYL_WARM], plane)


def interleaved(fns, repeat: int = 5):
    """Best wall and process times [s] of each of ``fns``, called in turn ``repeat`` times.

    Calling them in turn (not each ``repeat`` times in a row) exposes every one to the
    same load of a shared machine; the ratios of the best times are then fair.
    Returns (wall times, CPU times, last results).
    """
    wall, cpu, out = [np.inf] * len(fns), [np.inf] * len(fns), [None] * len(fns)
    for _ in range(repeat):
        for i, f in enumerate(fns):
            t0, c0 = time.perf_counter(), time.process_time()
            out[i] = f()
            wall[i] = min(wall[i], time.perf_counter() - t0)
            cpu[i] = min(cpu[i], time.process_time() - c0)
    return wall, cpu, out


def cylinders(rng, ring_pts, plane):
    """12-point cylinders beside in-plane circles of as many sets (``ring_pts``: 4-point ring sets)."""
    cnom = cylinder_pattern()
    cpts = cnom + rng.normal(scale=SIGMA, size=(M_CYL_WARM,) + cnom.shape)
    start = fit_cylinder(cnom)
    (t_w, t_c4, t_c12), (cpu_w, cpu_c4, cpu_c12), (w, _, _) = interleaved(
        [
            lambda: fit_cylinder(cpts, start=start),
            lambda: fit_circle(ring_pts, **plane),
            lambda: fit_circle(cpts, normal=[0.0, 0.0, 1.0], plane_point=cnom.mean(0)),
        ]
    )
    t_c, c = best_of(lambda: fit_cylinder(cpts[:M_CYL_COLD]), repeat=1)
    t_l, lr = best_of(lambda: [fit_cylinder(cpts[m]).radius for m in range(CYL_LOOP)], repeat=1)
    diff = np.max(np.abs(w.radius[:M_CYL_COLD] - c.radius))
    ldiff = np.max(np.abs(np.array(lr) - c.radius[:CYL_LOOP]))
    per_w, per_c = t_w / M_CYL_WARM * 1e6, t_c / M_CYL_COLD * 1e6
    print("12-point cylinder")
    print(f"  batched, warm start, M = {M_CYL_WARM:,}: {t_w:8.3f} s  ({per_w:.2f} us/set)")
    ratio = t_w / t_c4
    print(
        f"  = {ratio:.2f} x the 4-point in-plane circle, M = {M_CYL_WARM:,} in this run "
        f"({t_c4 / M_CYL_WARM * 1e6:.2f} us/set; target <= 2: {'meets' if ratio <= 2 else 'misses'})"
    )
    print(
        f"  = {t_w / t_c12:.2f} x an in-plane circle on the same 12 points, M = {M_CYL_WARM:,} "
        f"({t_c12 / M_CYL_WARM * 1e6:.2f} us/set)"
    )
    print(
        f"  the same ratios in process CPU time: {cpu_w / cpu_c4:.2f} x (4-point circle), "
        f"{cpu_w / cpu_c12:.2f} x (12-point circle)"
    )
    print(f"  batched, multi-start, M = {M_CYL_COLD:,}: {t_c:8.3f} s  ({per_c:.0f} us/set)")
    print(f"  per-set loop, multi-start      : {t_l / CYL_LOOP * 1e6:8.0f} us/set")
    print(f"  max |radius warm - multi-start|: {diff:.1e} m; loop vs batch: {ldiff:.1e} m")
    print(f"  all converged: {w.converged.all()} (warm), {c.converged.all()} (multi-start)")


if __name__ == "__main__":
    main()
