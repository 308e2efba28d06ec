"""Cost of the session machine: what measuring every contact at probe time adds (issue 17 D4).

Printed side by side, measured in the same run, on the FN503 ring gauge with the full error
model of ``examples/scenarios/fn503_ring_gauge_errors.yaml`` (parametric, gravity map, TP2
lobing, random, thermal):

- the median wall time of one ``VirtualCmm.probe`` hit on the bore with the session machine
  measuring the contact, and with it paused (the engine alone, as in a repeat-method trial);
- the median time of measuring one contact through the station's error injection
  (``SessionErrors.measure``: the contact's realization into the Context, the contact on
  the ``probe.true_contacts`` port, ``probe.measured_points`` evaluated) beside the lean loop a
  user would write for the same numbers: ``ErrorModel.displacement`` of that realization on a
  one-contact ``ContactBatch`` (the two agree to 1e-15 m, checked here);
- the median time of each contributor's ``evaluate`` on those one-contact batches (where the
  lean call's time goes).

The figures are printed, nothing is asserted (speed is a benchmark, not a test).

Run: .venv/bin/python benchmarks/bench_session_machine.py
"""

from __future__ import annotations

import statistics
import time
from pathlib import Path

import numpy as np

from avcmm_drake import VirtualCmm, load_scenario
from avcmm_drake.systems.contacts import contact_batch

SCENARIO = Path(__file__).resolve().parents[1] / "examples" / "scenarios" / "fn503_ring_gauge_errors.yaml"
CENTRE = np.array([0.25, 0.15, 0.0145])  # mid-bore [m]
HITS = 72


def ring_hits(cmm, n: int) -> list:
    """n hits around the bore; their wall times [s] as the second value."""
    cmm.move_to(CENTRE + [0, 0, 0.045])
    cmm.move_to(CENTRE)
    hits, times = [], []
    for t in np.linspace(0, 2 * np.pi, n, endpoint=False):
        d = np.array([np.cos(t), np.sin(t), 0.0])
        t0 = time.perf_counter()
        hits.append(cmm.probe(CENTRE + 0.0190687 * d, -d))
        times.append(time.perf_counter() - t0)
    cmm.move_to(CENTRE + [0, 0, 0.045])
    return hits, times


def main() -> None:
    cmm = VirtualCmm(load_scenario(SCENARIO))
    session = cmm.session_errors
    ring_hits(cmm, 8)  # warm the remembered clearance balls
    hits, measured = ring_hits(cmm, HITS)
    with session.paused():
        _, bare = ring_hits(cmm, HITS)
    model, station = session.model, cmm.station
    # the same per-contact realizations, through the diagram and by the lean numpy loop
    realizations = []
    for _ in hits:
        fresh = model.sample(session._stream, 1)
        realizations.append([f if per else s for per, s, f in
                             zip(session._per_contact, session.realization, fresh, strict=True)])
    inj, ctx = station.error_injection, session._contact_context
    diagram, lean, worst = [], [], 0.0
    per_contributor = {c.name: [] for c in model.contributors}
    for c, r in zip(hits, realizations, strict=True):
        batch = contact_batch([c], station)
        for contributor, part in zip(model.contributors, r, strict=True):
            t0 = time.perf_counter()
            contributor.evaluate(part, batch)
            per_contributor[contributor.name].append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        inj.set_realization(inj.GetMyMutableContextFromRoot(ctx), r)
        station.record_contacts(ctx, [c])
        via_diagram = station.measured_points(ctx)[0]
        diagram.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        via_numpy = c.tip_center + model.displacement(r, contact_batch([c], station), 1)[0, 0]
        lean.append(time.perf_counter() - t0)
        worst = max(worst, float(np.max(np.abs(via_diagram - via_numpy))))
    ms = 1e3
    print(f"FN503 ring, full error model, {HITS} hits")
    print(f"  probe hit, session machine measuring   median {statistics.median(measured) * ms:8.3f} ms")
    print(f"  probe hit, session machine paused      median {statistics.median(bare) * ms:8.3f} ms")
    print(f"  measuring one contact, error injection median {statistics.median(diagram) * ms:8.3f} ms")
    print(f"  the same, lean numpy loop              median {statistics.median(lean) * ms:8.3f} ms   "
          f"(diagram / numpy = {statistics.median(diagram) / statistics.median(lean):.2f}; "
          f"largest difference {worst:.1e} m)")
    for name, times in per_contributor.items():
        print(f"    {name + '.evaluate':36s} median {statistics.median(times) * ms:8.3f} ms")


if __name__ == "__main__":
    main()
