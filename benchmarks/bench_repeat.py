#!/usr/bin/env python3
"""Benchmark of the batched repeat method beside the per-trial repeat method, measured in the same run.

The reference is the per-trial repeat method (``method="repeat-engine"``): every trial re-runs the
4-point ring program through the Drake probing engine with that trial's errors in the kinematic
chain, as a user of the engine would write it (one ``repeat_runner``, one call per trial), and bare
replays of the program (no errors, no fit) as the floor of any per-trial engine.  The batched
method (``method="repeat"``) finds the program's contacts once and re-solves every trial's contacts
on the exact primitives for a chunk of trials at once.  Targets (issue 16): >= 10x the per-trial
repeat method, >= 4x the bare replays, >= 10^4 trials/s on the 4-point ring; the repeat-method ring
study (20 setups, adaptive) in <= 10 minutes on 2 cores.  Prints figures; asserts nothing.

``python benchmarks/bench_repeat.py --study [--workers N] [--repeat-only]`` also runs the ring study
itself (``run_ring_gauge_study``, its default run: 20 setups, the qualification alternatives, adaptive
n_dig = 1, budget and sensitivity rows) by the batched repeat method and, as the reference in the same
run, by the reuse method; it prints wall and CPU time, the load, and both runs' figures side by side.
"""

import sys
import time

from _timing import bare_replays

from avcmm_drake import VirtualCmm
from avcmm_drake.estimate import CircleMeasurand, estimate_uncertainty, repeat_runner
from avcmm_drake.metrology.errors.model import build_error_model
from avcmm_drake.studies.ring_gauge import study_error_config
from avcmm_drake.studies.ring_gauge_setups import ring_program, ring_scenario
from avcmm_drake.systems.contacts import contact_batch

ENGINE_TRIALS = 100
BATCHED_TRIALS = 50_000


def ring(setup: int = 1, qualified: bool = False):
    sc = ring_scenario(setup)
    sc.errors = study_error_config(parametric=True)
    cmm = VirtualCmm(sc)
    program = ring_program(sc)
    batch = contact_batch(cmm.replay(program).features["bore"], cmm.station)
    X_MR = sc.workpieces[0].pose.GetDeterministicValue()
    meas = CircleMeasurand(normal=X_MR.rotation().matrix()[:, 2], plane_point=batch.tip_center[0],
                           tip_radius=sc.stylus.tip_diameter / 2)
    model = build_error_model(sc.errors, sc.cmm.type)
    q = cmm.qualify("5", start_longitude_deg=0.0) if qualified else None
    return cmm, program, batch, meas, model, q


def rates(qualified: bool):
    cmm, program, batch, meas, model, q = ring(qualified=qualified)
    kw = dict(error_model=model, measurand=meas, seed=1, qualification=None if q is None else q.monte_carlo)
    run = repeat_runner(cmm, program, model, "bore", q)
    t0 = time.perf_counter()
    engine = estimate_uncertainty(batch, method="repeat-engine", trials=ENGINE_TRIALS, repeat=run, **kw)
    t_engine = time.perf_counter() - t0
    t_bare = bare_replays(cmm, program, ENGINE_TRIALS)
    t0 = time.perf_counter()
    run.batched()
    t_setup = time.perf_counter() - t0
    t0 = time.perf_counter()
    fast = estimate_uncertainty(batch, method="repeat", trials=BATCHED_TRIALS, repeat=run, **kw)
    t_fast = time.perf_counter() - t0
    r_engine, r_bare, r_fast = ENGINE_TRIALS / t_engine, ENGINE_TRIALS / t_bare, BATCHED_TRIALS / t_fast
    what = "with 5-point qualification" if qualified else "no qualification"
    print(f"repeat method, 4-point ring, full FN503/TP2 model, {what}:")
    print(f"  per-trial engine {r_engine:8.0f} trials/s   bare replays {r_bare:6.0f} /s   batched {r_fast:8.0f} "
          f"trials/s (nominal run {t_setup:.2f} s, {fast.settings['engine_trials']} trials re-run by the engine)")
    print(f"  ratio batched / per-trial {r_fast / r_engine:6.0f}x (target >= 10)   / bare replays "
          f"{r_fast / r_bare:6.0f}x (target >= 4)   target >= 10^4 trials/s")
    print(f"  u(D): per-trial {engine.u[0] * 1e6:.3f} µm ({ENGINE_TRIALS} trials), batched {fast.u[0] * 1e6:.3f} µm "
          f"({BATCHED_TRIALS} trials)")


def study(workers: int = 1, methods=("repeat", "reuse")):
    """The ring study itself (``run_ring_gauge_study``, the default run: 20 setups, adaptive n_dig = 1,
    budget and sensitivity rows) by each method, in the same run; the reuse run is the reference."""
    import os
    import tempfile

    from avcmm_drake.studies.ring_gauge import run_ring_gauge_study

    rows = []
    for method in methods:
        with tempfile.TemporaryDirectory() as out:
            load = os.getloadavg()[0]
            t0, c0 = time.perf_counter(), time.process_time()
            s = run_ring_gauge_study(out, method=method, workers=workers, log=lambda m: None)
            wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        o = s["ours"]
        rows.append((method, wall, cpu, load, s))
        print(f"ring study, {method:6s} method, {workers} worker(s): {wall:6.0f} s wall, {cpu:6.0f} s CPU in this "
              f"process (load {load:.1f} at the start); {o['plausible_means']}/{o['setups']} means, "
              f"{o['plausible_values']}/{o['values']} values plausible; spread {s['spread_um']['predicted']:.2f} µm, "
              f"r = {s['correlation']['pearson_r']:.2f}, U {s['U_um']['min']:.2f}-{s['U_um']['max']:.2f} µm, "
              f"trials {sum(r['trials'] for r in s['sensitivity'][:1])}, engine trials "
              f"{s['settings']['engine_trials']}", flush=True)
    if len(rows) == 2:
        a, b = rows[0][4], rows[1][4]
        dy = [(x["predicted_mm"] - y["predicted_mm"]) * 1e3 for x, y in zip(a["setups"], b["setups"], strict=True)]
        du = [x["u_um"] / y["u_um"] - 1 for x, y in zip(a["setups"], b["setups"], strict=True)]
        print(f"  {rows[0][0]} - {rows[1][0]} per setup: mean {min(dy):+.3f} to {max(dy):+.3f} µm, "
              f"u {100 * min(du):+.1f} to {100 * max(du):+.1f} %; time ratio {rows[0][1] / rows[1][1]:.2f} "
              f"(target: the repeat study <= 600 s on 2 cores)")


def main():
    rates(qualified=False)
    rates(qualified=True)
    if "--study" in sys.argv:
        workers = int(sys.argv[sys.argv.index("--workers") + 1]) if "--workers" in sys.argv else 1
        study(workers, ("repeat",) if "--repeat-only" in sys.argv else ("repeat", "reuse"))


if __name__ == "__main__":
    main()
