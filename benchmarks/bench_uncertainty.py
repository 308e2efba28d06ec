#!/usr/bin/env python3
"""Benchmark of the CMM Monte Carlo (reuse method) beside a plain per-trial loop.

Targets (the project's performance table): 10^4 trials of the 5-point sphere and of the 4-point ring <= 50 ms each,
10^6 trials of the ring <= 3 s.  The reference is a straightforward loop like the thesis's
`amcSim`, written leanly: one Generator for the run, for each trial draw that trial's errors,
add them to the points and fit one circle (or sphere) with a plain per-set numpy fit
(`benchmarks/_lean.py`, not the library's batched call on one set); it is timed on a subset
and extrapolated.  Prints figures; asserts nothing.
"""

import time

import numpy as np
from _lean import lean_circle_fit, lean_sphere_fit
from _timing import bare_replays, best_of

from avcmm_drake import VirtualCmm
from avcmm_drake.estimate import CircleMeasurand, SphereMeasurand, estimate_uncertainty
from avcmm_drake.metrology.errors.model import build_error_model
from avcmm_drake.studies.ring_gauge import study_error_config
from avcmm_drake.studies.ring_gauge_setups import ring_program, ring_scenario
from avcmm_drake.systems.contacts import contact_batch


def ring_case():
    sc = ring_scenario(1)
    sc.errors = study_error_config()
    cmm = VirtualCmm(sc)
    contacts = cmm.replay(ring_program(sc)).features["bore"]
    batch = contact_batch(contacts, cmm.station)
    meas = CircleMeasurand(normal=np.array([0, 0, 1.0]), plane_point=batch.tip_center[0], tip_radius=0.001)
    return batch, meas, build_error_model(sc.errors, sc.cmm.type)


def sphere_case():
    """Thesis 5.6 / Table 5.2: the '1 on top, 4 on the equator' program on a 40 mm sphere."""
    from avcmm_drake.studies.sphere_timing import sphere_program, sphere_scenario

    sc = sphere_scenario(study_error_config())
    cmm = VirtualCmm(sc)
    contacts = cmm.replay(sphere_program(5)).features["sphere"]
    return (contact_batch(contacts, cmm.station), SphereMeasurand(tip_radius=0.001),
            build_error_model(sc.errors, sc.cmm.type))


def repeat_benchmark(trials: int = 200):
    """Repetition method: the whole 4-point program re-run through the station per trial (no view),
    beside the same number of bare program replays (no errors, no fit, the session machine paused)."""
    from avcmm_drake.estimate import repeat_runner

    sc = ring_scenario(1)
    sc.errors = study_error_config(parametric=True)
    cmm = VirtualCmm(sc)
    program = ring_program(sc)
    contacts = cmm.replay(program).features["bore"]
    batch = contact_batch(contacts, cmm.station)
    meas = CircleMeasurand(normal=np.array([0, 0, 1.0]), plane_point=batch.tip_center[0], tip_radius=0.001)
    model = build_error_model(sc.errors, sc.cmm.type)
    run = repeat_runner(cmm, program, model, "bore")
    t0 = time.perf_counter()
    estimate_uncertainty(batch, error_model=model, measurand=meas, trials=trials, seed=1, method="repeat-engine",
                         repeat=run)
    t_rep = time.perf_counter() - t0
    t_bare = bare_replays(cmm, program, trials)
    print(f"repeat-engine method (per trial; batched: bench_repeat.py), 4-point ring, full FN503/TP2 model: "
          f"{trials / t_rep:6.0f} trials/s   bare replays: "
          f"{trials / t_bare:6.0f} /s   (thesis: 100 trials in 8-10 min)   target >= 100 trials/s")


def per_trial_loop(batch, meas, model, trials, seed=0):
    """Diameters of ``trials`` trials, one at a time: draw, add, lean fit, tip compensation."""
    rng = np.random.default_rng(seed)
    out = np.empty(trials)
    tip = meas.tip_radius if meas.inner else -meas.tip_radius
    for i in range(trials):
        pts = model.measure(rng, batch, 1)[0]
        if isinstance(meas, CircleMeasurand):
            r = lean_circle_fit(pts, meas.normal, meas.plane_point)
        else:
            r = lean_sphere_fit(pts)
        out[i] = 2 * (r + tip)
    return out


def timed(f, repeat=3):
    return best_of(f, repeat)[0]


def main():
    for name, case in (("5-point sphere", sphere_case), ("4-point ring", ring_case)):
        batch, meas, model = case()
        n_loop = 300
        t_vec = timed(lambda b=batch, m=meas, e=model: estimate_uncertainty(b, error_model=e, measurand=m,
                                                                            trials=10_000, seed=1))
        t_loop = timed(lambda b=batch, m=meas, e=model, k=n_loop: per_trial_loop(b, m, e, k), repeat=1)
        t_loop *= 10_000 / n_loop
        print(f"reuse, 10^4 trials, {name}: {t_vec * 1e3:8.1f} ms   per-trial loop: {t_loop * 1e3:9.0f} ms "
              f"(extrapolated from {n_loop})   ratio {t_loop / t_vec:6.0f}x   target <= 50 ms")
    batch, meas, model = ring_case()
    repeat_benchmark()
    t_big = timed(lambda: estimate_uncertainty(batch, error_model=model, measurand=meas, trials=1_000_000,
                                               seed=1), repeat=1)
    t_loop = timed(lambda: per_trial_loop(batch, meas, model, 300), repeat=1) * 1_000_000 / 300
    print(f"reuse, 10^6 trials, 4-point ring: {t_big:8.2f} s    per-trial loop: {t_loop:9.0f} s (extrapolated)"
          f"   ratio {t_loop / t_big:6.0f}x   target <= 3 s")


if __name__ == "__main__":
    main()
