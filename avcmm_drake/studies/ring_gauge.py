"""The ring-gauge validation study of thesis chapter 6, as one command.

``run_ring_gauge_study(output)`` builds the 20 setups of Table 6.3 on the virtual
FN503, qualifies the probe on the 25.4 mm reference sphere for the setup's stylus
and angles (6.3: "the probe was calibrated and recalibrated using the reference
sphere whenever the stylus was changed or the angles of the probe were changed"),
runs the 4-point program of Fig 6.6 through the probing engine in each
(collision-checked), evaluates the bore diameter's uncertainty by adaptive Monte
Carlo (JCGM 101 7.9, n_dig = 1, p = 0.95; the reuse method by default, the batched
repeat method with ``method="repeat"``) with the FN503/TP2 error
model of ``errormaps/`` -- every trial re-simulating the qualification with its
own errors and a draw of the sphere's calibrated diameter -- and applies the
thesis's analysis (Appendix B ``cmp``) to the 600 measured values of Appendix A.
The qualification is not printed in the thesis: it is an uncertain input.  The
default is the common 5-point pattern as CMM software lays it out
(:data:`QUALIFICATION`, :data:`QUALIFICATION_SOURCES`): in the probe frame, from its
x' axis, the same for every setup (one software), with its four side touches on the
probe equator or 10-15° above it (PC-DMIS's default); a sensitivity table repeats
the prediction for each alternative alone and for other patterns.  Nothing is
chosen by how it scores on Appendix A.

Why these choices (issue 11).  *Frame*: the documented patterns turn with the head
(probe frame).  For the PH9 frame of eq 4.37 and B = 0° or 180° (every setup) a
pattern counted from the machine axes touches the same directions, so the choice
does not change the result.  *One unknown for all setups*: every figure the study
reports is per setup (mean, u, interval), i.e. a marginal of the unknown, so
drawing it per Monte Carlo trial is exact; only a joint figure (the difference of
two setups) would need the same draw across setups.  *Start longitude*: the
documented default is 0° from x', which is also the ring program's first direction
(Fig 6.6): on the equator the lobing then cancels in the diameter; off the equator
(10-15°) the fitted radius mixes in the pole touch, whose pre-travel is much smaller
than a side touch's (kinematic seat: the axial lever is short), and the effective tip
comes out too small, more so for the 60 mm stylus.  The TP2 model's latitude trend
(``errormaps/tp2/README.md``: pre-travel F_t(θ) (C_lat cos²θ + C_ax sin²θ)) is the
published kinematic-seat mechanism (Estler et al. 1996).

``workers``/``scheduler`` run one task per setup on Dask (:mod:`avcmm_drake.distributed`);
each task builds its own Drake station and uses the setup's streams ``[seed, setup]``
(Monte Carlo: the main run and each sensitivity row) and ``[seed, setup, 1]`` (budget;
its j-th contributor ``[seed, setup, 1, j]``), whatever the method, so 1 and N workers
give the same numbers bit for bit.  With ``method="repeat"`` each trial touches the
sphere once per distinct qualification alternative and then the bore, where that
trial's erroneous machine meets them (:func:`~avcmm_drake.estimate.repeat_runner`);
the count of trials a certificate sent back through the engine comes back with each
setup's task (``engine_trials``, also on Dask).  It writes to ``output``:

* ``predictions.csv``: per setup the predicted mean, u, U = 2u, coverage intervals;
* ``table_6_5.csv/.md`` and ``table_6_6.csv/.md``: the layouts of Tables 6.5 and
  6.6, ours beside the thesis's;
* ``fig_6_9.png`` (measured means vs predictions) and ``fig_6_10.png`` (values vs
  the acceptance band, per setup);
* ``summary.md`` / ``summary.json``: counts beside the thesis's (18 of 20 means;
  486 of 600 values = 81 %), the spread of the predicted and measured setup means
  (``spread_um``), their Pearson correlation (``correlation``; the thesis's own
  predictions: r = 0.71), U and the uncertainty budget per setup, the pattern
  sensitivity table, a setup-by-setup statement of disagreements, every
  error-model parameter with its source, the settings and the seed;
* ``budget_setup<N>.md/.json/.png``: the budget of each setup; ``sensitivity.csv/.md``.

No parameter is taken from, or tuned on, the Appendix A measurements: they are
the validation data.
"""

from __future__ import annotations

import copy
import csv
import json
import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from avcmm_drake.distributed import map_tasks, open_executor
from avcmm_drake.estimate import CircleMeasurand, estimate_uncertainty, repeat_runner, uncertainty_budget
from avcmm_drake.metrology.errors.config import ErrorModelConfig, ThermalConfig
from avcmm_drake.metrology.errors.model import build_error_model
from avcmm_drake.metrology.errors.random_error import repeatability_sigma
from avcmm_drake.metrology.uncertainty import report
from avcmm_drake.studies.ring_gauge_analysis import (
    U_CAL,
    Y_CAL,
    analyse_setup,
    load_measurements,
    load_thesis_predictions,
    thermal_correct,
)
from avcmm_drake.studies.ring_gauge_setups import DATA_DIR, RING_BORE, SETUPS, ring_program, ring_scenario

__all__ = ["study_error_config", "PARAMETER_SOURCES", "SetupPrediction", "run_ring_gauge_study",
           "THESIS_COUNTS"]

THESIS_COUNTS = {"plausible_means": 18, "setups": 20, "plausible_values": 486, "values": 600}
THESIS_CORRELATION = 0.71  # Pearson r of the thesis's predicted and measured setup means (issue 11)
#: m: the FN503's MPE_E = (3 + 3 L/1000) µm (thesis 5.5.4.1) at the gauge's length L = 38.137 mm: 3.114 µm
#: (issue 11 rounds it to 3.1 µm).
MPE_E_38MM = (3.0 + 3.0 * (RING_BORE * 1e3) / 1000.0) * 1e-6
#: Start longitudes of the "start unknown" sensitivity row (the 5-point pattern repeats every 90°).
START_LONGITUDES = (0.0, 15.0, 30.0, 45.0, 60.0, 75.0)
#: The qualification of the main run, as equally likely alternatives (pattern, start longitude [deg],
#: latitude of the side touches [deg]); see :data:`QUALIFICATION_SOURCES`.  The thesis names neither its
#: software nor its pattern (6.3).  Documented practice: the 5-point pattern is laid out in the probe frame
#: from its x' axis (start 0°); its four side touches lie on the probe equator (a sphere-calibration cycle
#: repeated "at the calculated height of the equator") or, as PC-DMIS does by default, "at either 10 or 15
#: degrees from the equator".  So: equator with probability 1/2, 10° and 15° with 1/4 each.
QUALIFICATION = (("5", 0.0, 0.0), ("5", 0.0, 0.0), ("5", 0.0, 10.0), ("5", 0.0, 15.0))
#: Rows of the sensitivity table: (label, alternatives).
SENSITIVITY = (
    ("5, equator", (("5", 0.0, 0.0),)),
    ("5, at 10°", (("5", 0.0, 10.0),)),
    ("5, at 15°", (("5", 0.0, 15.0),)),
    ("5, equator, start 45°", (("5", 45.0, 0.0),)),
    ("5, equator, start 0-75°", tuple(("5", st, 0.0) for st in START_LONGITUDES)),
    ("9", (("9", 0.0, 0.0),)),
    ("25", (("25", 0.0, 0.0),)),
    ("211", (("211", 0.0, 0.0),)),
)
#: What real CMM software does, looked up for issue 11 (the search tool's stored pages).
QUALIFICATION_SOURCES = (
    "PC-DMIS 2022.1 help, settings entry ProbeQualMode: the default calibration takes the hits 'around the "
    "spherical tool at either 10 or 15 degrees from the equator, plus one additional hit normal to the probe, "
    "90 degrees from the equator'; '0° is located at the equator of the probe' (docs.hexagonmi.com)",
    "Beckhoff TwinCAT 3 CNC measuring cycles, calibration on a sphere: one Z hit and four lateral hits, the "
    "first at 'probe angle ... in relation to the positive X axis', 'refers to the (co-rotated) X axis', "
    "default 0°, 90° apart, optionally repeated 'at the calculated height of the equator' (infosys.beckhoff.com)",
    "AUKOM e-learning unit 10 (stylus qualification): each stylus is qualified by 'probing the reference sphere "
    "in approximately 25 probing points' (aukom.info): the 25-point row of the sensitivity table",
)
MODELS = ("default", "spec")
#: Monte Carlo methods of the study's figures (``repeat``: the batched repeat method; the per-trial engine,
#: ``repeat-engine``, would take hours for 20 adaptive setups).
STUDY_METHODS = ("reuse", "repeat")


def study_error_config(*, parametric: bool = False, correlation: str = "per_machine") -> ErrorModelConfig:
    """The error model of the study; every number's source is in :data:`PARAMETER_SOURCES`.

    ``correlation="independent"`` draws every contact's errors on their own, as the thesis did.
    The random term is the thesis's repeatability (:func:`repeatability_sigma`: 0.9 µm / c4(30));
    the probe maps contribute their mean lobing only, since that repeatability was measured with
    the same probe (no double counting).
    """
    return ErrorModelConfig(
        parametric="fn503" if parametric else "",
        volumetric_map="fn503",
        probe_maps="tp2",
        probe_std=False,
        probe_outside="clamp",  # the thesis's closest-interval look-up above the maps (A > 0)
        correlation=correlation,
        correlation_length=0.1,
        random_sigma=repeatability_sigma(),
        thermal=ThermalConfig(temperature=20.0, u_temperature=0.1 / math.sqrt(3), cte=11.7e-6, u_cte=1.0e-6),
    )


PARAMETER_SOURCES = [
    ("random_sigma", "0.908 µm per contact and coordinate",
     "thesis 5.5.4.3: mean of 37 per-point stds of 30 repeats, 0.9 µm, / c4(30) = 0.9914 "
     "(metrology/errors/random_error.py)"),
    ("probe_std", "off: the TP2 maps' 0.175 µm node std is not drawn",
     "the thesis's 0.9 µm repeatability was measured with the same probe and contains it (no double counting)"),
    ("qualification", "5-point pattern (pole + 4 side touches 90° apart from the probe frame's x'), start "
     "longitude 0°, side touches on the probe equator (probability 1/2) or 10° / 15° above it (1/4 each), "
     "the same for every setup",
     "not printed in the thesis (6.3); the documented practice of CMM software (QUALIFICATION_SOURCES): an "
     "uncertain input, each Monte Carlo trial takes one alternative; see the sensitivity table"),
    ("reference sphere", "Ø25.4 mm at (300, 270) mm on the table, u(D) = 0.25 µm",
     "thesis 6.3 (25.4 mm, right-hand side); position ours; u(D) from the 19.9960 ± 0.0005 mm sphere of 5.5.4.2 "
     "read as k = 2"),
    ("volumetric_map", "FN503 gravity-deflection map (gravity_map_full.csv), |e| 0.92-2.38 µm",
     "errormaps/fn503: beam finite-element model with thesis Table 5.1 materials, checked against the thesis's "
     "FEA summary (5.5.4.1: 1.3-3.1 µm, mean 1.6 µm)"),
    ("probe_maps", "TP2 lobing maps, L = 30/60/80 mm, A = 0/45/90°",
     "errormaps/tp2: kinematic pre-travel model scaled to Renishaw's TP2 pre-travel variation; 211-point "
     "pattern of thesis 5.5.4.2"),
    ("parametric", "21 FN503 parametric error tables (only with --parametric)",
     "errormaps/fn503: synthetic shapes scaled to the FN503 specification MPE_E = (3 + 3L/1000) µm (5.5.4.1)"),
    ("correlation", "per_machine (default; --correlation independent as the thesis), correlation length 0.1 m",
     "physical default of this product (README, error model)"),
    ("thermal.u_temperature", "0.058 K (0.1 °C thermometer accuracy, rectangular)", "thesis 6.3"),
    ("thermal.cte, u_cte", "11.7 ppm/K ± 1 ppm/K", "thesis 6.5 (steel); u_cte: typical spread of steels"),
    ("ring", "bore 38.13735 mm, outer 70 mm, height 29 mm", "thesis Table 6.1, section 6.3"),
    ("styli", "30 mm / Ø2 mm and 60 mm / Ø5 mm", "thesis 6.3"),
    ("probe angles", "Table 6.3", "thesis 6.3-6.4"),
]


@dataclass(frozen=True)
class SetupPrediction:
    """Our prediction for one setup (metres); ``budget``: the diameter's budget (``UncertaintyBudget.to_dict()``).

    ``qualification``: the alternatives ``(pattern, start longitude [deg], side latitude [deg])``
    the trials drew from (equally likely); ``tip_radius``: the effective tip radius of the first
    alternative on the errors of the scenario's session; ``method``: the Monte Carlo method of
    ``y``/``u`` (:data:`~avcmm_drake.estimate.METHODS`); ``engine_trials``: trials of the batched
    repeat method that a certificate sent back through the engine (None for reuse).
    """

    setup: int
    y: float
    u: float
    U: float
    low: float
    high: float
    shortest_low: float
    shortest_high: float
    trials: int
    stable: bool
    seconds: float
    qualification: tuple = (("5", 0.0, 0.0),)
    tip_radius: float = 0.0
    budget: dict | None = None
    method: str = "reuse"
    engine_trials: int | None = None


@dataclass(frozen=True)
class _SetupRun:
    """One setup on the virtual FN503: machine, its program, the bore's true contacts, measurand and error model."""

    cmm: object
    batch: object
    measurand: CircleMeasurand
    model: object
    program: object = None


def spec_error_config() -> ErrorModelConfig:
    """The study's error model known only from the FN503's specification (``--model spec``).

    MPE_E = (3 + 3L/1000) µm (thesis 5.5.4.1), sampled and screened by
    :mod:`avcmm_drake.metrology.errors.spec` (its prior includes probe lobing), plus the study's
    random and thermal errors; no error maps (they would describe the same machine twice).
    """
    from avcmm_drake.metrology.errors.config import MpeConfig, SpecConfig

    config = study_error_config()
    config.volumetric_map = config.probe_maps = ""
    config.spec = SpecConfig(mpe_e=MpeConfig(a=3.0e-6, k=1000 / 3))
    return config


def _setup_run(setup, *, config, error_model=None) -> _SetupRun:
    from avcmm_drake.studies.iso10360 import nominal_scenario
    from avcmm_drake.systems.contacts import contact_batch
    from avcmm_drake.vcmm import VirtualCmm

    scenario = ring_scenario(setup)
    scenario.errors = copy.deepcopy(config)
    # With a sampled (spec) model the engine records the true contacts; the model is applied to them.
    cmm = VirtualCmm(scenario if error_model is None else nominal_scenario(scenario))
    program = ring_program(scenario)
    run = cmm.replay(program)
    batch = contact_batch(run.features["bore"], cmm.station)
    X_MR = scenario.workpieces[0].pose.GetDeterministicValue()
    measurand = CircleMeasurand(normal=X_MR.rotation().matrix()[:, 2], plane_point=batch.tip_center[0],
                                tip_radius=scenario.stylus.tip_diameter / 2, inner=True)
    model = build_error_model(scenario.errors, scenario.cmm.type) if error_model is None else error_model
    return _SetupRun(cmm, batch, measurand, model, program)


def _check_alternatives(value, name="qualification") -> tuple:
    """The qualification alternatives as a tuple of (pattern, start [deg], side latitude [deg])."""
    from avcmm_drake.metrology.qualification import qualification_pattern

    try:
        alts = tuple((str(a[0]), float(a[1]), float(a[2])) for a in value)
    except (TypeError, ValueError, IndexError):
        raise ValueError(f"{name}={value!r} must be a sequence of (pattern, start longitude [deg], side latitude "
                         "[deg]) alternatives") from None
    if not alts:
        raise ValueError(f"{name} is empty; give at least one (pattern, start, side latitude) alternative")
    for pt, st, lv in alts:
        qualification_pattern(pt, start_longitude_deg=st, level_deg=lv)
    return alts


def _predict(setup, run: _SetupRun, *, alternatives, seed, n_dig, p, trials, budget_trials=0,
             progress=None, cache: dict | None = None, method: str = "reuse",
             budget_method: str | None = None) -> tuple[SetupPrediction, float]:
    """The setup's prediction with the qualification ``alternatives``; ``cache``: qualifications of
    this setup's machine already made, by alternative (a qualification is one engine run).

    ``method`` makes ``y``/``u`` (reuse, or the batched repeat method: each trial touches the sphere
    once per distinct alternative and the bore with its own machine), ``budget_method`` the budget
    (default ``method``); the repeat budget shares the main run's engine and nominal run."""
    t0 = time.perf_counter()
    done: dict = {} if cache is None else cache
    for alt in alternatives:  # a repeated alternative weighs more; it is qualified once
        if alt not in done:
            pt, st, lv = alt
            done[alt] = run.cmm.qualify(pt, start_longitude_deg=st, level_deg=lv)
    qs = [done[alt] for alt in alternatives]
    qual = qs[0].monte_carlo if len(qs) == 1 else tuple(q.monte_carlo for q in qs)
    budget_method = method if budget_method is None else budget_method
    runner = None
    if "repeat" in (method, budget_method):
        runner = repeat_runner(run.cmm, run.program, run.model, "bore", qs)
    result = estimate_uncertainty(run.batch, error_model=run.model, measurand=run.measurand, p=p, n_dig=n_dig,
                                  trials=trials, seed=[seed, setup.setup], progress=progress, qualification=qual,
                                  method=method, repeat=None if method == "reuse" else runner)
    budget = None
    if budget_trials:
        budget = uncertainty_budget(run.batch, error_model=run.model, measurand=run.measurand, trials=budget_trials,
                                    seed=[seed, setup.setup, 1], qualification=qual, method=budget_method,
                                    repeat=None if budget_method == "reuse" else runner).to_dict()
    seconds = time.perf_counter() - t0
    return SetupPrediction(
        setup=setup.setup, y=float(result.y[0]), u=float(result.u[0]), U=float(2 * result.u[0]),
        low=float(result.interval[0, 0]), high=float(result.interval[0, 1]),
        shortest_low=float(result.shortest_interval[0, 0]), shortest_high=float(result.shortest_interval[0, 1]),
        trials=int(result.trials), stable=bool(result.stable), seconds=seconds, qualification=tuple(alternatives),
        tip_radius=qs[0].tip_radius, budget=budget, method=method,
        engine_trials=result.settings.get("engine_trials"),
    ), float(result.nominal[0])


@dataclass(frozen=True)
class _SetupTask:
    """Everything one setup needs, picklable: run on a Dask worker (it builds its own Drake station)
    or in this process; the same numbers either way (streams ``[seed, setup]``, ``[seed, setup, 1]``)."""

    config: ErrorModelConfig
    qualification: tuple
    sensitivity: tuple
    seed: int
    n_dig: int | None
    p: float
    trials: int | None
    budget_trials: int
    sensitivity_trials: int
    error_model: object = None
    methods: tuple = ("reuse", "reuse", "reuse")  # of the main run, the budget, the sensitivity rows

    def __call__(self, number: int) -> tuple:
        setup = SETUPS[number - 1]
        run = _setup_run(setup, config=self.config, error_model=self.error_model)
        cache: dict = {}
        main, budget, rows = self.methods
        pred, nominal = _predict(setup, run, alternatives=self.qualification, seed=self.seed, n_dig=self.n_dig,
                                 p=self.p, trials=self.trials, budget_trials=self.budget_trials, cache=cache,
                                 method=main, budget_method=budget)
        if abs(nominal - RING_BORE) > 1e-9:
            raise RuntimeError(f"setup {number}: errors-off diameter {nominal!r} differs from the nominal bore")
        sens = tuple(_predict(setup, run, alternatives=alts, seed=self.seed, n_dig=None, p=self.p,
                              trials=self.sensitivity_trials, cache=cache, method=rows)[0]
                     for _, alts in self.sensitivity)
        return pred, sens


def _run_setups(task: _SetupTask, numbers, *, executor, log) -> list:
    """``task`` for every setup number, on ``executor`` (one task per setup, logged as they complete) or here."""
    count = [0]

    def done(k, result):
        pred = result[0]
        count[0] += 1
        log(f"setup {pred.setup:2d}: D = {pred.y * 1e3:.5f} mm, u = {pred.u * 1e6:.2f} µm, "
            f"{pred.trials} trials"
            + ("" if pred.engine_trials is None else f" ({pred.engine_trials} through the engine)")
            + f", {pred.seconds:.1f} s ({count[0]} of {len(numbers)} setups done)")

    return map_tasks(task, numbers, executor=executor, done=done)


def _label(alternatives) -> str:
    """A qualification's alternatives for people: 'pattern (start, side latitude)', weights by count."""
    counts: dict = {}
    for a in alternatives:
        counts[a] = counts.get(a, 0) + 1
    parts = []
    for (pt, st, lv), c in counts.items():
        w = "" if len(counts) == 1 else f" p={c}/{len(alternatives)}"
        parts.append(f"{pt}-point from {st:g}°" + (f" at {lv:g}°" if lv else "") + w)
    return "; ".join(parts)


def _engine_total(preds) -> int | None:
    """Trials of the batched repeat method re-run through the engine, over the setups (None: reuse)."""
    counts = [q.engine_trials for q in preds if q.engine_trials is not None]
    return int(sum(counts)) if counts else None


def _methods_text(methods: dict, preds) -> str:
    """Which Monte Carlo method made which figure, for the summary's settings line."""
    def name(m):
        return "batched repeat method" if m == "repeat" else "reuse method"

    text = name(methods["prediction"])
    if methods["prediction"] == "repeat":
        per = ", ".join(f"{q.setup}: {q.engine_trials}" for q in preds if q.engine_trials)
        text += (f" ({_engine_total(preds)} trials re-run through the engine" + (f"; by setup {per}" if per else "")
                 + ")")
    others = [f"{what} by the {name(m)}" for what, m in (("budget", methods["budget"]),
                                                         ("sensitivity rows", methods["sensitivity"]))
              if m != methods["prediction"]]
    return text + (" (" + ", ".join(others) + ")" if others else "")


def _pearson(a, b) -> float:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if a.size < 3 or a.std() == 0 or b.std() == 0:
        return float("nan")
    return float(np.corrcoef(a, b)[0, 1])


def _std_um(values) -> float:
    return float(np.std(values, ddof=1) * 1e6) if len(values) > 1 else 0.0


def _markdown(header, rows) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(v) for v in r) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def _write_table(output: Path, stem: str, header, rows) -> None:
    with open(output / f"{stem}.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        w.writerows(rows)
    (output / f"{stem}.md").write_text(_markdown(header, rows))


def run_ring_gauge_study(output: str | Path, *, quick: bool = False, seed: int = 2010, n_dig: int = 1,
                         p: float = 0.95, parametric: bool = False, correlation: str = "per_machine",
                         setups=None, qualification=QUALIFICATION, sensitivity: bool = True,
                         budget_trials: int | None = None, sensitivity_trials: int | None = None,
                         model: str = "default", spec_candidates: int | None = None, workers: int = 1,
                         scheduler: str | None = None, method: str = "reuse", budget_method: str | None = None,
                         sensitivity_method: str | None = None, log=print) -> dict:
    """Run the study and write its outputs (module docstring).  Returns the summary dict.

    Parameters
    ----------
    quick : 2000 a-priori trials per setup instead of the adaptive Monte Carlo (smoke tests).
    setups : restrict the run to these setup numbers (1-20).
    qualification : the main run's qualification, equally likely alternatives ``(pattern, start
        longitude [deg], side-touch latitude [deg])`` (default :data:`QUALIFICATION`).
    sensitivity : repeat the prediction for the rows of :data:`SENSITIVITY` with
        ``sensitivity_trials`` a-priori trials (default 2000, quick 1000).
    budget_trials : trials per contributor of each setup's budget (default 5000, quick 1000).
    model : ``"default"`` (the error maps of ``errormaps/``) or ``"spec"``: machines sampled from the
        FN503's MPE_E (:func:`spec_error_config`), screened once on the virtual ISO 10360-2 test with
        setup 1's stylus and shared by every setup; the default model's counts are reported beside.
    spec_candidates : candidate machines screened for ``model="spec"`` (default that of
        :class:`~avcmm_drake.metrology.errors.config.SpecConfig`, 10 000).
    workers, scheduler : run one task per setup on a Dask cluster
        (:func:`avcmm_drake.distributed.open_executor`: ``workers`` local processes, or a running
        scheduler's address); the numbers are the same bit for bit as with ``workers=1``.
    method : the Monte Carlo method of the main prediction: ``"reuse"`` (the recorded true contacts
        perturbed, thesis's non-repetition method) or ``"repeat"`` (the batched repeat method: every
        trial touches the sphere once per distinct qualification alternative and the bore where
        its own erroneous machine meets them; trials a certificate cannot cover go through the
        engine and are counted per setup, ``engine_trials``).
    budget_method, sensitivity_method : the method of the budget and of the sensitivity rows
        (default ``method``); the summary states which method made which figure.

    Raises
    ------
    ValueError : an unknown model, method or setup number, bad qualification alternatives, bad
        workers, or the repeat method with ``model="spec"`` (its sampled machines are not an error
        model the batched repeat method evaluates along the kinematic chain).
    """
    if model not in MODELS:
        raise ValueError(f"model={model!r} must be 'default' or 'spec'")
    methods = {"prediction": method,
               "budget": method if budget_method is None else budget_method,
               "sensitivity": method if sensitivity_method is None else sensitivity_method}
    for name, value in methods.items():
        if value not in STUDY_METHODS:
            raise ValueError(f"{name} method={value!r} must be one of {STUDY_METHODS}")
    if model == "spec" and "repeat" in methods.values():
        raise ValueError("method='repeat' with model='spec': the machines sampled from the specification are not "
                         "kinematic-chain errors the repeat method can move the machine by; use method='reuse'")
    if setups is not None:
        bad = [n for n in setups if not (isinstance(n, (int, np.integer)) and 1 <= n <= len(SETUPS))]
        if bad or not len(setups):
            raise ValueError(f"setups={list(setups)!r} must be setup numbers in 1..{len(SETUPS)} (thesis Table 6.3)")
    qualification = _check_alternatives(qualification)
    output = Path(output)
    output.mkdir(parents=True, exist_ok=True)
    config = study_error_config(parametric=parametric, correlation=correlation)
    chosen = [s for s in SETUPS if setups is None or s.setup in setups]
    measured = load_measurements(DATA_DIR / "appendix_a_measurements.csv")
    thesis_pred = load_thesis_predictions(DATA_DIR / "predicted_means_backed_out.csv")
    with open(DATA_DIR / "table_6_5_plausibility.csv", newline="") as f:
        thesis_rows = {int(r["setup"]): r for r in csv.DictReader(f)}
    t_start = time.perf_counter()
    budget_trials = budget_trials if budget_trials is not None else (1000 if quick else 5000)
    sensitivity_trials = sensitivity_trials if sensitivity_trials is not None else (1000 if quick else 2000)
    rows = tuple(r for r in SENSITIVITY if _check_alternatives(r[1]) != qualification) if sensitivity else ()
    numbers = [s.setup for s in chosen]
    common = dict(seed=seed, n_dig=None if quick else n_dig, p=p, trials=2000 if quick else None)
    default_counts = None
    with open_executor(workers, scheduler) as executor:
        if executor is not None:
            log("Dask: " + (f"scheduler {scheduler}" if scheduler else f"local cluster of {workers} workers")
                + f", one task per setup ({len(numbers)} tasks)")
        error_model = None
        if model == "spec":
            from avcmm_drake.studies.iso10360 import spec_error_model

            log("default model first (for the comparison)")
            base = _run_setups(_SetupTask(config, qualification, (), budget_trials=0, sensitivity_trials=0,
                                          **common), numbers, executor=executor, log=log)
            default_counts = _counts(chosen, measured, [b[0] for b in base])
            config = spec_error_config()
            if spec_candidates is not None:
                config.spec.candidates = spec_candidates
            first = ring_scenario(chosen[0])
            first.errors = copy.deepcopy(config)
            error_model, _ = spec_error_model(first, seed=seed, log=log)
        results = _run_setups(_SetupTask(config, qualification, tuple(rows), budget_trials=budget_trials,
                                         sensitivity_trials=sensitivity_trials, error_model=error_model,
                                         methods=tuple(methods.values()), **common),
                              numbers, executor=executor, log=log)
    preds = [r[0] for r in results]
    sens_preds = {label: [r[1][j] for r in results] for j, (label, _) in enumerate(rows)}
    analyses = [analyse_setup(s.setup, measured[s.setup], s.temperature, q.y, q.U)
                for s, q in zip(chosen, preds, strict=True)]
    thesis_analyses = [analyse_setup(s.setup, measured[s.setup], s.temperature, *thesis_pred[s.setup])
                       for s in chosen]

    _write_table(output, "predictions",
                 ["setup", "y_mm", "u_um", "U_mm", "interval_low_mm", "interval_high_mm", "shortest_low_mm",
                  "shortest_high_mm", "trials", "stable", "seconds"],
                 [[q.setup, f"{q.y * 1e3:.8f}", f"{q.u * 1e6:.4f}", f"{q.U * 1e3:.8f}", f"{q.low * 1e3:.6f}",
                   f"{q.high * 1e3:.6f}", f"{q.shortest_low * 1e3:.6f}", f"{q.shortest_high * 1e3:.6f}", q.trials,
                   q.stable, f"{q.seconds:.2f}"] for q in preds])
    _write_table(output, "table_6_5",
                 ["setup", "ybar_mm", "U_mm", "plausible", "thesis_ybar_mm", "thesis_U_mm", "thesis_plausible"],
                 [[a.setup, f"{a.ybar * 1e3:.5f}", f"{a.U * 1e3:.4f}", "Yes" if a.plausible_mean else "No",
                   thesis_rows[a.setup]["ybar_mm"], thesis_rows[a.setup]["U_mm"],
                   thesis_rows[a.setup]["plausible_mean_t6_5"]] for a in analyses])
    _write_table(output, "table_6_6",
                 ["setup", "U_mm", "n_plausible", "n", "proportion", "thesis_n_plausible", "thesis_proportion"],
                 [[a.setup, f"{a.U * 1e3:.4f}", a.n_plausible, a.n_values, f"{100 * a.proportion:.0f}%",
                   thesis_rows[a.setup]["n_plausible_t6_6"], thesis_rows[a.setup]["proportion_t6_6"]]
                  for a in analyses])
    _figures(output, chosen, preds, analyses, thesis_analyses, measured)
    table = _sensitivity(output, chosen, measured, preds, sens_preds, rows, qualification)
    for q in preds:
        report.write_budget(output, q.budget, stem=f"budget_setup{q.setup}",
                            title=f"setup {q.setup}: budget of the bore diameter")
    elapsed = time.perf_counter() - t_start
    summary = _summary(output, chosen, preds, analyses, thesis_analyses, thesis_rows, config, seed, n_dig, p,
                       quick, parametric, elapsed, table, model=model, default_counts=default_counts,
                       workers=workers, scheduler=scheduler, methods=methods)
    log(f"ring-gauge study: {summary['ours']['plausible_means']} of {len(chosen)} means and "
        f"{summary['ours']['plausible_values']} of {summary['ours']['values']} values plausible "
        f"(thesis: {THESIS_COUNTS['plausible_means']} of {THESIS_COUNTS['setups']}, "
        f"{THESIS_COUNTS['plausible_values']} of {THESIS_COUNTS['values']}); {elapsed:.0f} s; outputs in {output}")
    return summary


def _counts(chosen, measured, preds) -> dict:
    """Counts, spread and correlation of one set of predictions against Appendix A."""
    analyses = [analyse_setup(s.setup, measured[s.setup], s.temperature, q.y, q.U)
                for s, q in zip(chosen, preds, strict=True)]
    y = [q.y for q in preds]
    return {"plausible_means": int(sum(a.plausible_mean for a in analyses)), "setups": len(analyses),
            "plausible_values": int(sum(a.n_plausible for a in analyses)),
            "values": int(sum(a.n_values for a in analyses)),
            "spread_predicted_um": _std_um(y),
            "correlation": _pearson(y, [a.mean_corrected for a in analyses]),
            "U_max_um": float(max(q.U for q in preds) * 1e6), "U_min_um": float(min(q.U for q in preds) * 1e6),
            "per_setup": [{"setup": q.setup, "y_mm": q.y * 1e3, "U_um": q.U * 1e6} for q in preds]}


def _sensitivity(output, chosen, measured, preds, sens_preds, rows, qualification) -> list:
    """The counts for every qualification (main run first); sensitivity.csv/.md."""
    out = [{"label": "main", "qualification": [list(a) for a in qualification], "describe": _label(qualification),
            "trials": int(sum(q.trials for q in preds)), "main": True, **_counts(chosen, measured, preds)}]
    for label, alts in rows:
        qs = sens_preds[label]
        out.append({"label": label, "qualification": [list(a) for a in alts], "describe": _label(alts),
                    "trials": int(sum(q.trials for q in qs)), "main": False, **_counts(chosen, measured, qs)})
    header = ["label", "qualification", "main", "plausible_means", "plausible_values", "values",
              "spread_predicted_um", "correlation", "U_min_um", "U_max_um", "trials"]
    _write_table(output, "sensitivity", header,
                 [[r["label"], r["describe"], "yes" if r["main"] else "no", r["plausible_means"],
                   r["plausible_values"], r["values"], f"{r['spread_predicted_um']:.3f}", f"{r['correlation']:.3f}",
                   f"{r['U_min_um']:.3f}", f"{r['U_max_um']:.3f}", r["trials"]] for r in out])
    return out


def _acceptance(preds, spread, table) -> dict:
    """Issue 11's two checks on the main run, and the U each single known practice gives.

    The main run's U is a prediction for a lab whose qualification practice is unknown (the
    thesis prints none): it contains the spread between the practices.  A lab that knows its
    practice states the U of that practice alone (a sensitivity row with one alternative).
    Both are reported; neither is chosen by how it compares with the MPE or Appendix A.
    """
    over = [q.setup for q in preds if q.U > MPE_E_38MM]
    random_U = []
    for q in preds:
        for c in (q.budget or {"measurands": [{"contributors": []}]})["measurands"][0]["contributors"]:
            if c["contributor"] == "random":
                random_U.append(2 * c["u_um"])
    known = []
    for r in table:
        if not r["main"] and len({tuple(a) for a in r["qualification"]}) == 1:
            above = sum(1 for s in r["per_setup"] if s["U_um"] > MPE_E_38MM * 1e6)
            known.append({"label": r["label"], "U_min_um": r["U_min_um"], "U_max_um": r["U_max_um"],
                          "setups_above_mpe": above, "setups": r["setups"],
                          "spread_predicted_um": r["spread_predicted_um"]})
    n_alt = len(set(preds[0].qualification))
    reading = (f"The main run's U ({min(q.U for q in preds) * 1e6:.2f}-{max(q.U for q in preds) * 1e6:.2f} µm) "
               + (f"predicts the result of a lab whose qualification practice is unknown ({n_alt} alternatives "
                  "drawn per trial), so it contains the spread between the practices. " if n_alt > 1 else
                  "is for the one qualification practice given. ")
               + (f"It is below MPE_E(38.137 mm) = {MPE_E_38MM * 1e6:.3f} µm in every setup. " if not over else
                  f"It exceeds MPE_E(38.137 mm) = {MPE_E_38MM * 1e6:.3f} µm in {len(over)} of {len(preds)} "
                  "setups. ")
               + (f"The random term alone (the thesis's 0.9 µm repeatability, in the ring's and the "
                  f"qualification's touches) gives U = {min(random_U):.2f}-{max(random_U):.2f} µm. "
                  if len(random_U) == len(preds) else "")
               + "MPE_E is specified for the maker's reference stylus; the setups use 30 mm and 60 mm styli at "
               "A up to 90°. Nothing is scaled to meet the MPE.")
    return {"spread_predicted_um": spread["predicted"], "spread_at_least_0_3_um": bool(spread["predicted"] >= 0.3),
            "mpe_e_38mm_um": MPE_E_38MM * 1e6, "U_max_um": max(q.U for q in preds) * 1e6,
            "all_U_below_mpe": not over, "setups_above_mpe": over,
            "U_random_only_um": [min(random_U), max(random_U)] if len(random_U) == len(preds) else None,
            "known_practice": known, "reading": reading}


def _figures(output, chosen, preds, analyses, thesis_analyses, measured) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x = [s.setup for s in chosen]
    fig, ax = plt.subplots(figsize=(9, 4.5))
    ax.plot(x, [a.mean_corrected * 1e3 for a in analyses], "o-", label="measured mean (corrected to 20 °C)")
    ax.plot(x, [q.y * 1e3 for q in preds], "s-", label="predicted mean (this AVCMM)")
    ax.plot(x, [a.predicted_mean * 1e3 for a in thesis_analyses], "^--", alpha=0.7,
            label="predicted mean (thesis, backed out of Table 6.5)")
    ax.axhline(Y_CAL * 1e3, color="k", lw=0.8, ls=":", label="calibrated 38.13735 mm")
    ax.set_xlabel("setup (Table 6.3)")
    ax.set_ylabel("bore diameter / mm")
    ax.set_xticks(x)
    ax.ticklabel_format(axis="y", useOffset=False)
    ax.set_title("Mean values of measurement results versus prediction (cf. thesis Fig 6.9)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(output / "fig_6_9.png", dpi=120)
    plt.close(fig)

    n = len(chosen)
    cols = 5
    rows = math.ceil(n / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3 * cols, 2.4 * rows), squeeze=False)
    for k, (s, a) in enumerate(zip(chosen, analyses, strict=True)):
        axk = axes[k // cols][k % cols]
        values = thermal_correct(measured[s.setup], s.temperature) + (Y_CAL - a.predicted_mean)
        half = math.sqrt(U_CAL**2 + a.U**2)
        axk.axhspan((Y_CAL - half) * 1e3, (Y_CAL + half) * 1e3, color="tab:green", alpha=0.2)
        inside = np.abs(values - Y_CAL) <= half
        idx = np.arange(1, len(values) + 1)
        axk.plot(idx[inside], values[inside] * 1e3, ".", color="tab:blue", ms=4)
        axk.plot(idx[~inside], values[~inside] * 1e3, "x", color="tab:red", ms=4)
        axk.axhline(Y_CAL * 1e3, color="k", lw=0.6)
        axk.set_title(f"setup {s.setup}: {a.n_plausible}/{a.n_values}", fontsize=9)
        axk.ticklabel_format(axis="y", useOffset=False)
        axk.tick_params(labelsize=7)
    for k in range(n, rows * cols):
        axes[k // cols][k % cols].axis("off")
    fig.suptitle("Compensated measured values vs the eq 6.2 band y_cal ± sqrt(U_cal² + U²) (cf. thesis Fig 6.10)",
                 fontsize=10)
    fig.tight_layout()
    fig.savefig(output / "fig_6_10.png", dpi=110)
    plt.close(fig)


def _summary(output, chosen, preds, analyses, thesis_analyses, thesis_rows, config, seed, n_dig, p, quick,
             parametric, elapsed, table, *, model="default", default_counts=None, workers=1, scheduler=None,
             methods=None) -> dict:
    """summary.json and summary.md; every sentence of the markdown is computed from the results."""
    methods = methods or {"prediction": "reuse", "budget": "reuse", "sensitivity": "reuse"}
    y = [q.y for q in preds]
    means_meas = [a.mean_corrected for a in analyses]
    correlation = _pearson(y, means_meas)
    thesis_r = _pearson([a.predicted_mean for a in thesis_analyses], means_meas)
    ours = {"plausible_means": int(sum(a.plausible_mean for a in analyses)), "setups": len(chosen),
            "plausible_values": int(sum(a.n_plausible for a in analyses)),
            "values": int(sum(a.n_values for a in analyses))}
    ours["proportion_values"] = ours["plausible_values"] / ours["values"]
    T = THESIS_COUNTS
    per_setup = []
    for s, q, a in zip(chosen, preds, analyses, strict=True):
        t = thesis_rows[s.setup]
        diff_um = (a.mean_corrected - q.y) * 1e6
        notes = []
        if a.plausible_mean != (t["plausible_mean_t6_5"] == "Yes"):
            notes.append(f"mean verdict differs from the thesis ({'Yes' if a.plausible_mean else 'No'} vs "
                         f"{t['plausible_mean_t6_5']})")
        if not a.plausible_mean:
            notes.append(f"measured mean - predicted mean = {diff_um:+.2f} µm exceeds sqrt(U_cal² + U²) = "
                         f"{math.sqrt(U_CAL**2 + a.U**2) * 1e6:.2f} µm")
        if a.proportion < 0.9:
            notes.append(f"only {a.n_plausible} of {a.n_values} values plausible (thesis: {t['n_plausible_t6_6']})")
        if q.U > MPE_E_38MM:
            notes.append(f"U = {q.U * 1e6:.3f} µm exceeds MPE_E = {MPE_E_38MM * 1e6:.3f} µm")
        b = q.budget["measurands"][0] if q.budget else None
        per_setup.append({"setup": s.setup, "predicted_mm": q.y * 1e3, "u_um": q.u * 1e6, "U_um": q.U * 1e6,
                          "measured_mean_corrected_mm": a.mean_corrected * 1e3, "difference_um": diff_um,
                          "plausible_mean": a.plausible_mean, "n_plausible": a.n_plausible, "n": a.n_values,
                          "thesis_plausible_mean": t["plausible_mean_t6_5"] == "Yes",
                          "thesis_n_plausible": int(t["n_plausible_t6_6"]), "qualified_tip_diameter_mm":
                          2 * q.tip_radius * 1e3, "budget": q.budget,
                          "budget_rss_um": None if b is None else b["u_sum_um"], "method": q.method,
                          "engine_trials": q.engine_trials, "notes": notes})
    spread = {"predicted": _std_um(y), "measured": _std_um(means_meas),
              "thesis_predicted": _std_um([a.predicted_mean for a in thesis_analyses])}
    U_max = max(preds, key=lambda q: q.U)
    U_min = min(preds, key=lambda q: q.U)
    over = [q.setup for q in preds if q.U > MPE_E_38MM]
    short = [(a.setup, a.n_values) for a in analyses if a.n_values < 30]
    notes = []
    if short:
        notes.append("Appendix A has fewer than 30 legible values for setup(s) "
                     + ", ".join(f"{n} ({k} values)" for n, k in short)
                     + f"; the missing rows are left out, so the total is out of {ours['values']}.")
    notes += [
        "The corner coordinates of Fig 6.1 are not printed; see avcmm_drake/studies/ring_gauge_setups.py.",
        "U = 2 u(y) as in Appendix B cmp.",
        "The qualification is not printed in the thesis; the main run's alternatives follow documented CMM "
        "software practice (qualification.sources); the sensitivity table shows the counts for other patterns; "
        "no pattern or parameter was chosen by how well it scores on Appendix A.",
    ]
    qual = preds[0].qualification
    acceptance = _acceptance(preds, spread, table)
    summary = {
        "study": "ring gauge, thesis chapter 6 (Tables 6.3-6.6)",
        "model": model,
        "ours": ours,
        "default_model": default_counts,
        "thesis": T,
        "settings": {"seed": seed, "n_dig": None if quick else n_dig, "p": p, "quick": quick,
                     "trials_per_setup_quick": 2000 if quick else None, "method": methods["prediction"],
                     "methods": dict(methods), "engine_trials": _engine_total(preds),
                     "parametric_errors": parametric, "errors": asdict(config), "elapsed_s": elapsed,
                     "workers": workers, "scheduler": scheduler},
        "parameter_sources": [{"parameter": a, "value": b, "source": c} for a, b, c in PARAMETER_SOURCES],
        "spread_um": spread,
        "correlation": {"pearson_r": correlation, "thesis_pearson_r_recomputed": thesis_r,
                        "thesis_pearson_r": THESIS_CORRELATION,
                        "what": "Pearson r of the predicted and the measured (20 °C) setup means"},
        "U_um": {"max": U_max.U * 1e6, "max_setup": U_max.setup, "min": U_min.U * 1e6, "min_setup": U_min.setup,
                 "mpe_e_38mm": MPE_E_38MM * 1e6, "all_below_mpe": not over, "setups_above_mpe": over},
        "qualification": {"alternatives": [list(a) for a in qual], "describe": _label(qual),
                          "sphere": "Ø25.4 mm reference sphere, every setup (thesis 6.3)",
                          "sources": list(QUALIFICATION_SOURCES)},
        "sensitivity": table,
        "acceptance": acceptance,
        "setups": per_setup,
        "notes": notes,
    }
    (output / "summary.json").write_text(json.dumps(summary, indent=2))

    def verdict(n, of, thesis_n, thesis_of):
        rel = "as many as" if n * thesis_of == thesis_n * of else ("more than" if n * thesis_of > thesis_n * of
                                                                    else "fewer than")
        return f"{rel} the thesis ({thesis_n} of {thesis_of})"

    if model == "spec":
        model_line = ("- model: machines sampled from the FN503's MPE_E = (3 + 3L/1000) µm and screened on the "
                      "virtual ISO 10360-2 test (--model spec)" + (
                          "" if default_counts is None else
                          f"; the default model gives {default_counts['plausible_means']} of "
                          f"{default_counts['setups']} means and {default_counts['plausible_values']} of "
                          f"{default_counts['values']} values"))
    else:
        model_line = "- model: the error maps of errormaps/ (FN503 gravity map, TP2 lobing), random and thermal errors"
    r_text = "not defined (fewer than 3 setups or no spread)" if not np.isfinite(correlation) else f"{correlation:.2f}"
    if not np.isfinite(correlation) or not np.isfinite(thesis_r):
        r_cmp = ""
    else:
        r_cmp = (": higher than" if correlation > thesis_r else ": lower than") + " the thesis's predictions"
    mpe_text = (f"no setup's U exceeds the FN503's MPE_E at L = {RING_BORE * 1e3:.3f} mm, {MPE_E_38MM * 1e6:.3f} µm"
                if not over else
                f"{len(over)} of {len(preds)} setups ({', '.join(map(str, over))}) exceed the FN503's MPE_E at "
                f"L = {RING_BORE * 1e3:.3f} mm, {MPE_E_38MM * 1e6:.3f} µm")
    rss = [(r["setup"], r["budget_rss_um"], r["u_um"]) for r in per_setup if r["budget_rss_um"] is not None]
    worst = max(rss, key=lambda t: abs(t[1] - t[2]) / t[2]) if rss else None
    lines = [
        "# Ring-gauge study (thesis chapter 6)", "",
        f"- plausible setup means (eq 6.1): **{ours['plausible_means']} of {len(chosen)}**, "
        + verdict(ours["plausible_means"], len(chosen), T["plausible_means"], T["setups"]),
        f"- plausible values (eq 6.2): **{ours['plausible_values']} of {ours['values']} = "
        f"{100 * ours['proportion_values']:.0f} %**, "
        + verdict(ours["plausible_values"], ours["values"], T["plausible_values"], T["values"])
        + f" = {100 * T['plausible_values'] / T['values']:.0f} %",
        model_line,
        f"- settings: seed {seed}, {'quick (2000 trials a priori)' if quick else f'adaptive n_dig = {n_dig}'}, "
        f"p = {p}, {_methods_text(methods, preds)}, parametric errors {'on' if parametric else 'off'}, "
        f"{config.correlation} errors; {elapsed:.0f} s" + (f" on {workers} Dask workers" if workers > 1 else "")
        + (f" on the Dask scheduler {scheduler}" if scheduler else ""), "",
        f"- spread across setups (std of the {len(chosen)} means): predicted {spread['predicted']:.2f} µm, "
        f"measured {spread['measured']:.2f} µm, the thesis's predictions {spread['thesis_predicted']:.2f} µm "
        "(backed out of its Table 6.5).",
        f"- Pearson correlation of predicted and measured setup means: r = {r_text} (the thesis's predictions: "
        f"{thesis_r:.2f} recomputed, {THESIS_CORRELATION} as quoted){r_cmp}.",
        f"- U per setup {U_min.U * 1e6:.2f} µm (setup {U_min.setup}) to {U_max.U * 1e6:.2f} µm (setup "
        f"{U_max.setup}); {mpe_text}.",
    ]
    if worst is not None:
        lines.append(f"- budget check: the root sum of squares of the one-contributor u's agrees with the full "
                     f"model's u to within {100 * abs(worst[1] - worst[2]) / worst[2]:.0f} % in every setup "
                     f"(largest difference: setup {worst[0]}, {worst[1]:.2f} vs {worst[2]:.2f} µm), so no "
                     "contributor is counted twice and they act nearly independently.")
    lines += [
        f"- qualification on the 25.4 mm sphere for every setup, re-simulated in every Monte Carlo trial: "
        f"{_label(qual)}" + (" (equally likely alternatives; each trial takes one)" if len(set(qual)) > 1 else "")
        + ". The thesis prints neither its pattern nor its software: the alternatives follow documented "
        "practice (sources in summary.json, `qualification.sources`), and the sensitivity table repeats the "
        "prediction for each alone and for other patterns. Nothing was chosen by its score on Appendix A.", "",
    ]
    lines += ["## U against the machine's MPE_E", "", acceptance["reading"], ""]
    if acceptance["known_practice"]:
        lines += [_markdown(["practice known to the lab", "U / µm", "setups above MPE_E", "spread / µm"],
                            [[r["label"], f"{r['U_min_um']:.2f}-{r['U_max_um']:.2f}",
                              f"{r['setups_above_mpe']} of {r['setups']}", f"{r['spread_predicted_um']:.2f}"]
                             for r in acceptance["known_practice"]]),
                  "Each row: the sensitivity run with that one practice (its a-priori trials), i.e. the U a lab "
                  "that knows it qualifies that way would state.", ""]
    if len(table) > 1:
        lines += ["## Qualification sensitivity", "",
                  _markdown(["qualification", "alternatives", "plausible means", "plausible values", "spread / µm",
                             "r", "U / µm"],
                            [[r["label"], r["describe"], f"{r['plausible_means']} of {r['setups']}",
                              f"{r['plausible_values']} of {r['values']}", f"{r['spread_predicted_um']:.2f}",
                              f"{r['correlation']:.2f}", f"{r['U_min_um']:.2f}-{r['U_max_um']:.2f}"]
                             for r in table])]
    if preds[0].budget:
        lines += ["## Uncertainty budget per setup (µm; variance share)", "",
                  _markdown(["setup"] + [c["label"] for c in preds[0].budget["measurands"][0]["contributors"]]
                            + ["RSS", "u"],
                            [[q.setup] + [f"{c['mean_shift_um']:+.2f} / {c['u_um']:.2f} "
                                          f"({100 * c['variance_share']:.0f} %)"
                                          for c in q.budget["measurands"][0]["contributors"]]
                             + [f"{q.budget['measurands'][0]['u_sum_um']:.2f}", f"{q.u * 1e6:.2f}"]
                             for q in preds]),
                  "Each cell: mean shift / standard uncertainty with only that contributor on (variance share); "
                  "RSS: root sum of squares of the cells' u; u: the full model.", ""]
    lines += ["## Where the prediction and the measurements disagree", ""]
    if not any(r["notes"] for r in per_setup):
        lines.append("No setup fails either test.")
    for r in per_setup:
        status = "; ".join(r["notes"]) if r["notes"] else "agrees (mean plausible, ≥ 90 % of values plausible)"
        lines.append(f"- setup {r['setup']}: predicted {r['predicted_mm']:.5f} mm (U = {r['U_um']:.2f} µm), "
                     f"measured {r['measured_mean_corrected_mm']:.5f} mm ({r['difference_um']:+.2f} µm): {status}")
    lines += ["", "## Error-model parameters and their sources", "",
              _markdown(["parameter", "value", "source"], PARAMETER_SOURCES), "## Notes", ""]
    lines += [f"- {n}" for n in notes]
    (output / "summary.md").write_text("\n".join(lines) + "\n")
    return summary
