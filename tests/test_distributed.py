"""Monte Carlo on Dask: the same numbers bit for bit for 1 and 2 workers, and after losing a worker."""

from __future__ import annotations

import os
import pickle
import signal
import threading
import time

import numpy as np
import pytest
from conftest import ROOT, SCENARIOS
from distributed import default_client
from numpy.testing import assert_array_equal

import avcmm_drake.estimate as estimate_module
from avcmm_drake import CircleMeasurand, VirtualCmm, load_scenario
from avcmm_drake.distributed import check_scheduler_address, open_executor
from avcmm_drake.estimate import RepeatTask, estimate_uncertainty, repeat_runner
from avcmm_drake.metrology.errors.model import build_error_model
from avcmm_drake.metrology.uncertainty import monte_carlo_simulation
from avcmm_drake.program import InspectionProgram
from avcmm_drake.systems.contacts import contact_batch

SCENARIO = SCENARIOS / "fn503_ring_gauge_errors.yaml"
PROGRAM = ROOT / "examples" / "programs" / "fn503_ring_gauge.yaml"


@pytest.fixture(scope="module")
def cluster(dask_executor):
    """The session's 2-worker LocalCluster (conftest; starting one costs seconds)."""
    return dask_executor


@pytest.fixture(scope="module")
def ring():
    scenario = load_scenario(SCENARIO)
    program = InspectionProgram.load(PROGRAM)
    cmm = VirtualCmm(scenario)
    contacts = cmm.replay(program).features["bore"]
    batch = contact_batch(contacts, cmm.station)
    step = next(s for s in program.steps if getattr(s, "name", None) == "bore")
    measurand = CircleMeasurand(normal=np.array(step.nominal[3:6]), plane_point=batch.tip_center[0],
                                tip_radius=program.stylus.tip_diameter / 2)
    return scenario, program, cmm, batch, measurand, build_error_model(scenario.errors, scenario.cmm.type)


def test_the_local_cluster_listens_on_loopback_only(cluster):
    info = default_client().scheduler_info()
    addresses = [info["address"], *info["workers"]]
    assert len(info["workers"]) == 2
    assert all(a.startswith("tcp://127.0.0.1:") for a in addresses), addresses


def test_reuse_method_on_two_workers_equals_one_bit_for_bit(cluster, ring):
    _, _, _, batch, measurand, model = ring
    kw = dict(error_model=model, measurand=measurand, n_dig=1, seed=2010, keep_samples=True, chunk=2000)
    serial = estimate_uncertainty(batch, **kw)
    spread = estimate_uncertainty(batch, **kw, executor=cluster)
    assert serial.trials == spread.trials >= 20_000
    assert_array_equal(spread.monte_carlo.samples, serial.monte_carlo.samples)
    assert_array_equal(spread.y, serial.y)
    assert_array_equal(spread.u, serial.u)
    assert_array_equal(spread.interval, serial.interval)


def test_repeat_method_on_workers_that_build_their_own_engine(cluster, ring):
    scenario, program, cmm, batch, measurand, model = ring
    kw = dict(error_model=model, measurand=measurand, method="repeat", trials=24, seed=7, keep_samples=True)
    serial = estimate_uncertainty(batch, **kw, repeat=repeat_runner(cmm, program, model, "bore"))
    spread = estimate_uncertainty(batch, **kw, repeat=RepeatTask(scenario, program, "bore"), executor=cluster)
    assert_array_equal(spread.monte_carlo.samples, serial.monte_carlo.samples)
    assert np.std(serial.monte_carlo.samples) > 1e-8  # the trials differ: a real Monte Carlo


def test_a_repeat_task_with_qualification_alternatives_carries_them_to_its_process(ring):
    # what a worker gets: the task pickled, its engine built from the scenario's YAML in that process,
    # both touch sets (an uncertain qualification, the first twice as likely) re-touched from the data
    scenario, program, cmm, batch, measurand, model = ring
    quals = (cmm.qualify(), cmm.qualify(), cmm.qualify("5", level_deg=15.0))
    task = pickle.loads(pickle.dumps(RepeatTask(scenario, program, "bore", quals)))
    assert len(task.touched) == 2 and task.key not in estimate_module._ENGINES
    kw = dict(error_model=model, measurand=measurand, method="repeat", trials=24, seed=7, keep_samples=True,
              qualification=tuple(q.monte_carlo for q in quals))
    serial = estimate_uncertainty(batch, **kw, repeat=repeat_runner(cmm, program, model, "bore", quals))
    moved = estimate_uncertainty(batch, **kw, repeat=task)
    assert task.runner().cmm is not cmm and serial.settings["qualification"]["distinct"] == 2
    assert moved.settings["engine_trials"] == serial.settings["engine_trials"] == 0
    assert_array_equal(moved.monte_carlo.samples, serial.monte_carlo.samples)


def _slow_normal(rng, m):
    time.sleep(0.3)
    return rng.normal(1.0, 0.1, m)


def test_a_killed_worker_is_replaced_and_the_result_is_the_same(ring):
    serial = monte_carlo_simulation(_slow_normal, trials=20_000, seed=11, chunk=1000, keep_samples=True)
    with open_executor(2) as executor:
        client = default_client()
        pids = client.run(os.getpid)  # worker address -> pid
        killed = []

        def kill_one():
            time.sleep(1.0)  # tasks are running by now
            pid = next(iter(pids.values()))
            os.kill(pid, signal.SIGKILL)
            killed.append(pid)

        t = threading.Thread(target=kill_one)
        t.start()
        spread = monte_carlo_simulation(_slow_normal, trials=20_000, seed=11, chunk=1000, keep_samples=True,
                                        executor=executor)
        t.join()
        assert killed and killed[0] not in client.run(os.getpid).values()  # the nanny started a new worker
    assert_array_equal(spread.samples, serial.samples)


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"workers": 0}, "workers=0 must be an integer >= 1"),
    ({"workers": 2.5}, r"workers=2.5 must be an integer >= 1"),
    ({"scheduler": "localhost"}, "scheduler='localhost' is not a Dask scheduler address"),
])
def test_open_executor_refuses_bad_settings(kwargs, match):
    with pytest.raises(ValueError, match=match):
        with open_executor(**kwargs):
            pass


def test_a_scheduler_that_does_not_answer_is_a_clear_error():
    with pytest.raises(ValueError, match=r"scheduler='tcp://127.0.0.1:9' did not answer within 2 s"):
        with open_executor(scheduler="tcp://127.0.0.1:9", timeout=2):
            pass
    assert check_scheduler_address(" tcp://10.0.0.1:8786 ") == "tcp://10.0.0.1:8786"


def test_executor_and_threads_together_are_refused():
    with pytest.raises(ValueError, match="give workers=2 threads or an executor, not both"):
        monte_carlo_simulation(_slow_normal, trials=100, workers=2, executor=object())
