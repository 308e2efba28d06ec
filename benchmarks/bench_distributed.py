"""Monte Carlo on a Dask LocalCluster: 2 worker processes against 1, the same numbers.

Printed, measured in the same run on the FN503 ring-gauge measurement with its full
error model (examples/scenarios/fn503_ring_gauge_errors.yaml):

- the per-trial repeat method (``repeat-engine``: every trial re-runs the program through the
  engine, one task per trial, each worker building its own engine once) with ``ENGINE_TRIALS``
  trials, and the batched repeat method (``repeat``: chunks of 1000 trials re-solved at once,
  one task per chunk) with ``REPEAT_TRIALS`` trials, serially in this process, then on a local
  cluster of 1 and of 2 worker processes (each warmed up first, so its engine is built);
- the reuse method, ``REUSE_TRIALS`` trials in chunks of 10 000, the same way.

- the ring-gauge study (thesis chapter 6) reduced to ``RING_SETUPS`` setups in quick mode
  (2000 trials per setup, budget ``RING_BUDGET`` trials per contributor, no sensitivity table):
  serially in this process, then with ``workers=1`` and ``workers=2`` (one Dask task per setup,
  each worker building its own Drake stations); every predicted figure must be identical.

Cluster start-up is timed separately and not counted.  Every run must give the same
samples bit for bit; the script says so (or fails).  On a 2-core machine the ideal
speed-up is 2; task overhead and the machine's other load take some of it.

Run: .venv/bin/python benchmarks/bench_distributed.py [--ring-only]
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from avcmm_drake import CircleMeasurand, VirtualCmm, load_scenario
from avcmm_drake.distributed import open_executor
from avcmm_drake.estimate import RepeatTask, estimate_uncertainty, repeat_runner
from avcmm_drake.metrology.errors.model import build_error_model
from avcmm_drake.program import InspectionProgram
from avcmm_drake.systems.contacts import contact_batch

ROOT = Path(__file__).resolve().parents[1]
ENGINE_TRIALS = 200
REPEAT_TRIALS = 100_000
REUSE_TRIALS = 400_000
RING_SETUPS = (1, 6, 11, 16, 3, 8, 13, 18)
RING_BUDGET = 1000


def _ring_numbers(summary) -> np.ndarray:
    out = []
    for r in summary["setups"]:
        out += [r["predicted_mm"], r["u_um"], r["U_um"]]
        out += [v for c in r["budget"]["measurands"][0]["contributors"] for v in (c["mean_shift"], c["u"])]
    return np.array(out)


def ring_study() -> None:
    """The reduced ring-gauge study: serial in-process, then on local clusters of 1 and 2 workers."""

    from avcmm_drake.distributed import local_cluster
    from avcmm_drake.studies.ring_gauge import run_ring_gauge_study

    kw = dict(quick=True, seed=2010, setups=list(RING_SETUPS), sensitivity=False, budget_trials=RING_BUDGET,
              log=lambda m: None)
    with tempfile.TemporaryDirectory() as tmp:
        run_ring_gauge_study(Path(tmp) / "warm", **{**kw, "setups": [1]})  # imports and maps loaded once here
        t0 = time.perf_counter()
        ref = _ring_numbers(run_ring_gauge_study(Path(tmp) / "serial", **kw))
        t_serial = time.perf_counter() - t0
        rows = []
        for workers in (1, 2):
            t0 = time.perf_counter()
            with local_cluster(workers) as cluster:
                address = cluster.scheduler_address
                # each worker imports pydrake and loads the maps on its first task: not counted, as the start
                run_ring_gauge_study(Path(tmp) / f"warm{workers}", scheduler=address,
                                     **{**kw, "setups": list(RING_SETUPS[:2 * workers])})
                start = time.perf_counter() - t0
                t0 = time.perf_counter()
                got = _ring_numbers(run_ring_gauge_study(Path(tmp) / f"w{workers}", scheduler=address, **kw))
                rows.append((workers, time.perf_counter() - t0, start))
            if not np.array_equal(got, ref):
                raise SystemExit(f"ring study on {workers} worker(s) gave other numbers than the serial run")
    n = len(RING_SETUPS)
    print(f"ring-gauge study, {n} setups (quick, budget {RING_BUDGET} trials/contributor): serial in-process "
          f"{t_serial:6.2f} s ({t_serial / n:.2f} s per setup)")
    for workers, t, start in rows:
        print(f"  Dask, {workers} worker(s), one task per setup: {t:6.2f} s (cluster start and warm-up "
              f"{start:.1f} s not counted)")
    print(f"  speed-up 2 workers / 1 worker : {rows[0][1] / rows[1][1]:5.2f} x; "
          f"2 workers / serial in-process: {t_serial / rows[1][1]:5.2f} x")
    print("ring-study figures identical bit for bit: serial, 1 worker, 2 workers")


def main() -> None:
    if "--ring-only" in sys.argv[1:]:
        ring_study()
        return
    scenario = load_scenario(ROOT / "examples" / "scenarios" / "fn503_ring_gauge_errors.yaml")
    program = InspectionProgram.load(ROOT / "examples" / "programs" / "fn503_ring_gauge.yaml")
    cmm = VirtualCmm(scenario)
    batch = contact_batch(cmm.replay(program).features["bore"], cmm.station)
    step = next(s for s in program.steps if getattr(s, "name", None) == "bore")
    measurand = CircleMeasurand(normal=np.array(step.nominal[3:6]), plane_point=batch.tip_center[0],
                                tip_radius=program.stylus.tip_diameter / 2)
    model = build_error_model(scenario.errors, scenario.cmm.type)
    engine = dict(error_model=model, measurand=measurand, method="repeat-engine", trials=ENGINE_TRIALS, seed=1,
                  keep_samples=True)
    repeat = dict(error_model=model, measurand=measurand, method="repeat", trials=REPEAT_TRIALS, seed=1,
                  keep_samples=True)
    reuse = dict(error_model=model, measurand=measurand, trials=REUSE_TRIALS, seed=1, keep_samples=True)

    def timed(**kw):
        t0 = time.perf_counter()
        r = estimate_uncertainty(batch, **kw)
        return time.perf_counter() - t0, r.monte_carlo.samples

    run = repeat_runner(cmm, program, model, "bore")
    t_eng_serial, ref_eng = timed(**engine, repeat=run)
    t_serial, ref = timed(**repeat, repeat=run)
    t_reuse_serial, ref_reuse = timed(**reuse)
    rows = []
    for workers in (1, 2):
        t0 = time.perf_counter()
        with open_executor(workers, force_cluster=True) as ex:
            start = time.perf_counter() - t0
            task = RepeatTask(scenario, program, "bore")
            # warm-up: enough chunks that every worker builds its engine and batched solver
            timed(**{**repeat, "trials": 8000}, repeat=task, executor=ex)
            t_eng, s_eng = timed(**engine, repeat=task, executor=ex)
            t_rep, s_rep = timed(**repeat, repeat=task, executor=ex)
            t_reu, s_reu = timed(**reuse, executor=ex)
        if not (np.array_equal(s_eng, ref_eng) and np.array_equal(s_rep, ref) and np.array_equal(s_reu, ref_reuse)):
            raise SystemExit(f"{workers} worker(s) gave other numbers than the serial run")
        rows.append((workers, t_eng, t_rep, t_reu, start))
    for label, n, t_ser, col in (("per-trial repeat method (repeat-engine)", ENGINE_TRIALS, t_eng_serial, 1),
                                 ("batched repeat method (repeat)", REPEAT_TRIALS, t_serial, 2)):
        print(f"{label}, {n:,} trials: serial in-process {t_ser:6.2f} s ({n / t_ser:8.1f} trials/s)")
        for r in rows:
            print(f"  Dask, {r[0]} worker(s)          : {r[col]:6.2f} s ({n / r[col]:8.1f} trials/s; "
                  f"cluster start {r[4]:.1f} s not counted)")
        print(f"  speed-up 2 workers / 1 worker : {rows[0][col] / rows[1][col]:5.2f} x")
    print(f"reuse method, {REUSE_TRIALS:,} trials: serial {t_reuse_serial:6.2f} s")
    for r in rows:
        print(f"  Dask, {r[0]} worker(s)          : {r[3]:6.2f} s")
    print(f"  speed-up 2 workers / 1 worker : {rows[0][3] / rows[1][3]:5.2f} x")
    print("samples identical bit for bit: serial, 1 worker, 2 workers")
    ring_study()


if __name__ == "__main__":
    main()
