"""Smoke test of the ring-gauge study with tiny settings, and its counts recomputed from its own outputs."""

import csv
import json

import numpy as np
import pytest

from avcmm_drake.metrology.errors.random_error import repeatability_sigma
from avcmm_drake.studies.ring_gauge import run_ring_gauge_study
from avcmm_drake.studies.ring_gauge_analysis import analyse_setup, load_measurements
from avcmm_drake.studies.ring_gauge_setups import DATA_DIR, SETUPS


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    out = tmp_path_factory.mktemp("ring_gauge")
    summary = run_ring_gauge_study(out, quick=True, seed=7, sensitivity=False, budget_trials=500, log=lambda m: None)
    return out, summary


@pytest.fixture(scope="module")
def sensitivity(tmp_path_factory):
    out = tmp_path_factory.mktemp("ring_gauge_sensitivity")
    summary = run_ring_gauge_study(out, quick=True, seed=7, setups=[1, 16], budget_trials=200, sensitivity_trials=200,
                                   log=lambda m: None)
    return out, summary


def test_outputs_written(study):
    out, summary = study
    for name in ("predictions.csv", "table_6_5.csv", "table_6_5.md", "table_6_6.csv", "table_6_6.md",
                 "fig_6_9.png", "fig_6_10.png", "summary.md", "summary.json"):
        assert (out / name).stat().st_size > 100, name
    text = (out / "summary.md").read_text()
    assert "the thesis (18 of 20)" in text and "the thesis (486 of 600) = 81 %" in text and "seed 7" in text
    assert len(summary["setups"]) == 20 and summary["ours"]["values"] == 598
    sources = {p["parameter"] for p in summary["parameter_sources"]}
    assert {"random_sigma", "volumetric_map", "probe_maps"} <= sources


def test_counts_recomputed_from_csv_data_and_predictions(study):
    out, summary = study
    measured = load_measurements(DATA_DIR / "appendix_a_measurements.csv")
    with open(out / "predictions.csv", newline="") as f:
        pred = {int(r["setup"]): (float(r["y_mm"]) / 1000, float(r["U_mm"]) / 1000) for r in csv.DictReader(f)}
    means = values = 0
    for s in SETUPS:
        a = analyse_setup(s.setup, measured[s.setup], s.temperature, *pred[s.setup])
        means += a.plausible_mean
        values += a.n_plausible
    assert means == summary["ours"]["plausible_means"]
    assert values == summary["ours"]["plausible_values"]
    assert json.loads((out / "summary.json").read_text())["ours"] == summary["ours"]


def test_predictions_are_near_the_nominal_with_realistic_u(study):
    out, _ = study
    with open(out / "predictions.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    sigma = repeatability_sigma()
    for r in rows:
        assert abs(float(r["y_mm"]) - 38.13735) < 0.003  # within 3 µm of the bore (lobing left by qualification)
        # random error at the 4 bore points (u(D) = sigma) and at the 4 equator touches of the qualification
        # (u(2 r_eff) = 2 sigma / sqrt(4) = sigma): at least sqrt(2) sigma; the lobing and sphere add to it.
        # At most: the alternatives' lobing biases lie in [-4.5, 0] µm (60 mm stylus, 15° side touches), so
        # their mixture's std is below 2.25 µm; the random term of the 15° fit is below 1.8 µm
        assert np.sqrt(2) * sigma * 0.95 < float(r["u_um"]) * 1e-6 < np.hypot(2.25e-6, 1.8e-6)


def test_summary_has_spread_correlation_budget_and_acceptance_figures(study):
    out, summary = study
    assert summary["spread_um"]["predicted"] >= 0.3  # the systematic effects exist (default qualification)
    assert -1 <= summary["correlation"]["pearson_r"] <= 1 and summary["correlation"]["thesis_pearson_r"] == 0.71
    # the thesis's r recomputed from its backed-out means and Appendix A
    assert abs(summary["correlation"]["thesis_pearson_r_recomputed"] - 0.71) < 0.15
    for r in summary["setups"]:
        (m,) = r["budget"]["measurands"]
        labels = [c["label"] for c in m["contributors"]]
        assert labels == ["volumetric map", "probe lobing", "random", "thermal", "qualification sphere"]
        assert abs(sum(c["variance_share"] for c in m["contributors"]) - 1) < 1e-12
        assert (out / f"budget_setup{r['setup']}.png").stat().st_size > 1000
    # MPE_E = (3 + 3 L/1000) µm at the gauge's length L = 38.13735 mm (thesis 5.5.4.1), by hand
    assert abs(summary["U_um"]["mpe_e_38mm"] - (3 + 3 * 38.13735 / 1000)) < 1e-12
    assert "no pattern or parameter was chosen by how well it scores on Appendix A" in summary["notes"][-1]


def test_sensitivity_table_covers_the_patterns(sensitivity):
    out, summary = sensitivity
    rows = summary["sensitivity"]
    assert [r["label"] for r in rows] == ["main", "5, equator", "5, at 10°", "5, at 15°", "5, equator, start 45°",
                                          "5, equator, start 0-75°", "9", "25", "211"]
    assert rows[0]["qualification"] == [["5", 0.0, 0.0], ["5", 0.0, 0.0], ["5", 0.0, 10.0], ["5", 0.0, 15.0]]
    assert rows[5]["qualification"] == [["5", float(s), 0.0] for s in range(0, 90, 15)]
    assert all(r["values"] == 60 for r in rows)
    text = (out / "summary.md").read_text()
    assert "## Qualification sensitivity" in text and "| 211 | 211-point from 0° |" in text


def test_the_main_qualification_is_a_mixture_of_its_alternatives(sensitivity):
    # each trial takes one alternative (equator 1/2, 10° 1/4, 15° 1/4): the predicted mean is the
    # weighted mean of the single-alternative predictions, up to the Monte Carlo noise of the runs
    # (main: 2000 trials, u < 2.5 µm: 0.06 µm; rows: 200 trials, u < 1.8 µm: 0.13 µm; 5 sigma of the
    # weighted combination: 0.45 µm), while the alternatives differ by 1-4 µm
    _, summary = sensitivity
    rows = {r["label"]: {p["setup"]: p["y_mm"] * 1e-3 for p in r["per_setup"]} for r in summary["sensitivity"]}
    for setup in (1, 16):
        eq, at10, at15 = rows["5, equator"][setup], rows["5, at 10°"][setup], rows["5, at 15°"][setup]
        mix = (2 * eq + at10 + at15) / 4
        np.testing.assert_allclose(rows["main"][setup], mix, rtol=0, atol=0.45e-6)
        assert eq - at15 > 1.0e-6  # the 15° touches leave the pole in the effective tip: a smaller bore


def test_acceptance_block_reads_the_main_run_and_each_known_practice(sensitivity):
    # issue 11's checks recomputed from the per-setup figures: U of the main run (practice unknown)
    # against MPE_E(38.137 mm) = (3 + 3 * 38.137/1000) µm, and the U each single practice gives
    out, summary = sensitivity
    acc = summary["acceptance"]
    mpe = 3.0 + 3.0 * 38.13735 / 1000
    np.testing.assert_allclose(acc["mpe_e_38mm_um"], mpe, rtol=0, atol=1e-9)
    U = {r["setup"]: r["U_um"] for r in summary["setups"]}
    assert acc["setups_above_mpe"] == [k for k, v in U.items() if v > mpe]
    assert acc["all_U_below_mpe"] == all(v <= mpe for v in U.values())
    assert acc["spread_at_least_0_3_um"] == (summary["spread_um"]["predicted"] >= 0.3)
    singles = [r for r in summary["sensitivity"] if len({tuple(a) for a in r["qualification"]}) == 1]
    assert [k["label"] for k in acc["known_practice"]] == [r["label"] for r in singles]
    for k, r in zip(acc["known_practice"], singles, strict=True):
        assert k["setups_above_mpe"] == sum(p["U_um"] > mpe for p in r["per_setup"])
    # the random term alone: 2 u from the budget's random entry of every setup
    rnd = [2 * c["u_um"] for s in summary["setups"] for c in s["budget"]["measurands"][0]["contributors"]
           if c["contributor"] == "random"]
    np.testing.assert_allclose(acc["U_random_only_um"], [min(rnd), max(rnd)], rtol=1e-12)
    assert "## U against the machine's MPE_E" in (out / "summary.md").read_text()


def test_headline_counts_are_pinned(study):
    # The headline of the study, pinned on a documented, seeded reduced run (the fixture: quick,
    # 2000 a-priori trials per setup, seed 7; the default run is adaptive with n_dig = 1, seed
    # 2010): plausible means of the 20 setups and plausible values of the 598 Appendix A values
    # (thesis: 18 of 20, 486 of 600).  A change of the model or of the analysis that moves them
    # must update these numbers knowingly.  History: 18 / 534 with the 5-point qualification on the
    # equator from an uncertain start longitude (0-75°); 19 / 560 since its side touches are on the
    # equator or 10° / 15° above it (documented CMM-software practice, issue 11) from start 0°.
    _, summary = study
    ours = summary["ours"]
    assert (ours["plausible_means"], ours["setups"], ours["plausible_values"], ours["values"]) == (19, 20, 560, 598)


def _numbers(summary) -> np.ndarray:
    """Every predicted figure of a study summary (not its timings), in a fixed order."""
    out = []
    for r in summary["setups"]:
        out += [r["predicted_mm"], r["u_um"], r["U_um"], r["qualified_tip_diameter_mm"]]
        out += [v for c in r["budget"]["measurands"][0]["contributors"] for v in (c["mean_shift"], c["u"])]
    for row in summary["sensitivity"]:
        out += [v for p in row["per_setup"] for v in (p["y_mm"], p["U_um"])]
    return np.array(out)


def test_two_dask_workers_give_the_same_study_bit_for_bit(sensitivity, tmp_path):
    # one task per setup on a 2-process LocalCluster, each building its own Drake station: the same
    # numbers as the serial run of the fixture (same streams [seed, setup]), bit for bit
    _, serial = sensitivity
    logged = []
    spread = run_ring_gauge_study(tmp_path, quick=True, seed=7, setups=[1, 16], budget_trials=200,
                                  sensitivity_trials=200, workers=2, log=logged.append)
    assert spread["settings"]["workers"] == 2 and spread["ours"] == serial["ours"]
    np.testing.assert_array_equal(_numbers(spread), _numbers(serial))
    assert sum("setups done" in m for m in logged) == 2  # progress as the tasks complete


@pytest.fixture(scope="module")
def repeat_study(tmp_path_factory):
    """Setups 1 and 16 (30 and 60 mm styli) by the batched repeat method, as the ``sensitivity`` fixture."""
    out = tmp_path_factory.mktemp("ring_gauge_repeat")
    summary = run_ring_gauge_study(out, quick=True, seed=7, setups=[1, 16], budget_trials=200, sensitivity=False,
                                   method="repeat", log=lambda m: None)
    return out, summary


def test_the_repeat_method_study_states_its_method_and_engine_trials(repeat_study):
    out, summary = repeat_study
    settings = summary["settings"]
    assert settings["method"] == "repeat"
    assert settings["methods"] == {"prediction": "repeat", "budget": "repeat", "sensitivity": "repeat"}
    for r in summary["setups"]:
        assert r["method"] == "repeat" and r["budget"]["method"] == "repeat"
        assert isinstance(r["engine_trials"], int) and r["engine_trials"] == 0  # the ring: all certified
    assert settings["engine_trials"] == 0
    assert "batched repeat method (0 trials re-run through the engine)" in (out / "summary.md").read_text()


def test_reuse_and_repeat_predictions_agree_within_monte_carlo_noise(repeat_study, sensitivity):
    # A second method: the reuse method perturbs the recorded contacts, the repeat method moves each
    # contact along its search line where the trial's machine touches.  For a bore diameter (and the
    # sphere of the qualification) the move along the surface is a flat direction: the two differ by
    # (tangential error)^2 / R ~ 1e-10 m, far below the noise.  Same seed, different draws: independent
    # estimates, 2000 trials each, u <= 2.3 µm: the means differ by < 5 sqrt(2) u / sqrt(2000) = 0.36 µm,
    # the u's by < 5 sqrt(2) / sqrt(2 * 2000) = 11 % (relative standard error of a std).
    _, rep = repeat_study
    _, reuse = sensitivity
    for a, b in zip(rep["setups"], reuse["setups"], strict=True):
        assert a["setup"] == b["setup"]
        np.testing.assert_allclose(a["predicted_mm"] * 1e-3, b["predicted_mm"] * 1e-3, rtol=0,
                                   atol=5 * np.sqrt(2) * 2.3e-6 / np.sqrt(2000))
        np.testing.assert_allclose(a["u_um"], b["u_um"], rtol=0.11)
    # the budget's contributors, each by its own method (200 trials: u within 5 sqrt(2) / sqrt(400) = 35 %
    # or 0.05 µm for a tiny one)
        for ca, cb in zip(a["budget"]["measurands"][0]["contributors"], b["budget"]["measurands"][0]["contributors"],
                          strict=True):
            assert ca["label"] == cb["label"]
            assert abs(ca["u_um"] - cb["u_um"]) <= 0.35 * cb["u_um"] + 0.05, ca["label"]


def test_a_sensitivity_row_by_the_repeat_method(sensitivity):
    # the setup task's rows by the repeat method (one row: the 15° side touches alone), against the same
    # row by reuse (200 trials each, u < 1.8 µm: within 5 sqrt(2) 1.8 / sqrt(200) = 0.9 µm; the
    # alternatives differ by 1-4 µm)
    from avcmm_drake.studies.ring_gauge import QUALIFICATION, _SetupTask, study_error_config

    row = ("5, at 15°", (("5", 0.0, 15.0),))
    task = _SetupTask(study_error_config(), QUALIFICATION, (row,), seed=7, n_dig=None, p=0.95, trials=200,
                      budget_trials=0, sensitivity_trials=200, methods=("reuse", "reuse", "repeat"))
    _, (pred,) = task(1)
    assert pred.method == "repeat" and pred.engine_trials == 0 and pred.qualification == row[1]
    _, summary = sensitivity
    reuse = next(p for r in summary["sensitivity"] if r["label"] == row[0] for p in r["per_setup"] if p["setup"] == 1)
    np.testing.assert_allclose(pred.y, reuse["y_mm"] * 1e-3, rtol=0, atol=0.9e-6)


def test_the_repeat_method_study_on_two_dask_workers_equals_the_serial_run(repeat_study, dask_executor, tmp_path):
    # one task per setup on the session's 2-worker cluster, each worker building its own Drake station and
    # batched solver; the engine-fallback count comes back with each task
    from distributed import default_client

    _, serial = repeat_study
    spread = run_ring_gauge_study(tmp_path, quick=True, seed=7, setups=[1, 16], budget_trials=200, sensitivity=False,
                                  method="repeat", scheduler=default_client().scheduler.address, log=lambda m: None)
    np.testing.assert_array_equal(_numbers(spread), _numbers(serial))
    assert [r["engine_trials"] for r in spread["setups"]] == [r["engine_trials"] for r in serial["setups"]] == [0, 0]


@pytest.mark.parametrize("kwargs, match", [
    (dict(method="repeat-engine"), r"prediction method='repeat-engine' must be one of \('reuse', 'repeat'\)"),
    (dict(budget_method="bootstrap"), "budget method='bootstrap'"),
    (dict(method="repeat", model="spec"), "method='repeat' with model='spec'"),
])
def test_bad_study_methods_are_refused(kwargs, match, tmp_path):
    with pytest.raises(ValueError, match=match):
        run_ring_gauge_study(tmp_path, quick=True, setups=[1], log=lambda m: None, **kwargs)
