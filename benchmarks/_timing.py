"""Shared timing helper of the benchmark scripts."""

import time


def best_of(f, repeat: int = 3):
    """(shortest wall time of ``repeat`` calls of f [s], the last call's result)."""
    times, out = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = f()
        times.append(time.perf_counter() - t0)
    return min(times), out


def bare_replays(cmm, program, n: int) -> float:
    """Wall time [s] of ``n`` replays of ``program`` by the engine alone: the floor of any per-trial
    engine (no error model in the machine, no fit; the session machine paused, so no contact is
    measured with the scenario's errors)."""
    t0 = time.perf_counter()
    with cmm.session_errors.paused():
        for _ in range(n):
            cmm.replay(program)
    return time.perf_counter() - t0
