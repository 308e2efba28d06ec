"""Task-specific uncertainty of a CMM measurement by Monte Carlo (thesis 4.6, 5.6).

``estimate_uncertainty`` evaluates the measurand(s) of a recorded measurement
(the true contacts of one feature) over many simulated error realizations:

* method ``reuse`` (the thesis's non-repetition method): the recorded true
  contacts are perturbed by vectorised error realizations, chunk by chunk, and
  the features are refitted in batches;
* method ``repeat``: each trial's contacts are found where that trial's erroneous
  machine touches the part, with its geometric error realization along the kinematic
  chain; the probe, random and thermal errors are added to the reported points.  By
  default the batched solver does it (:mod:`avcmm_drake.metrology.repeat_batch`): the
  program runs once through the engine, and every trial's contacts are re-solved on
  the exact surface primitives for a chunk of trials at once, reproducing the engine's
  contact refinement; a trial whose deviation could change a verdict of the engine
  (another surface, a crash) is re-run through the engine;
* method ``repeat-engine``: the whole inspection program is re-run through the Drake
  station for each trial (contact search and crash checks included), the reference
  the batched solver is tested against.

Both draw from the same seed machinery (:mod:`avcmm_drake.metrology.uncertainty.streams`):
one ``SeedSequence`` child per fixed-size chunk of trials (reuse) or per trial
(repeat), so the same seed gives the same numbers, serial or parallel.

Measurands are small objects with ``names``, ``units`` and ``__call__(points)``
mapping measured tip centres (m, n, 3) to values (m, k); :class:`CircleMeasurand`
and :class:`SphereMeasurand` cover the thesis's ring and sphere, any callable with
the same shape contract works.
"""

from __future__ import annotations

import uuid
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from avcmm_drake.exceptions import CrashError, ProbeMissError, TravelLimitError
from avcmm_drake.metrology import fitting
from avcmm_drake.metrology.convergence import NonConvergedFitError, require_converged
from avcmm_drake.metrology.errors.base import ContactBatch, ErrorModel
from avcmm_drake.metrology.qualification import (
    SphereQualification,
    concatenate_batches,
    distinct_alternatives,
    draw_sphere_diameter,
)
from avcmm_drake.metrology.uncertainty import (
    DEFAULT_MAX_TRIALS,
    ChunkValues,
    MonteCarloResult,
    monte_carlo_simulation,
)

__all__ = ["CircleMeasurand", "SphereMeasurand", "UncertaintyResult", "estimate_uncertainty", "repeat_runner",
           "BudgetEntry", "UncertaintyBudget", "uncertainty_budget", "CONTRIBUTOR_LABELS",
           "METHODS", "RepeatTask", "planned_contacts"]

METHODS = ("reuse", "repeat", "repeat-engine")


class _SizeMeasurand:
    """Shared part of the fitted-feature measurands: output names, units, checks, tip compensation."""

    KNOWN: tuple = ()
    FORM: str = ""

    def __post_init__(self):
        kind = type(self).__name__
        for name in self.outputs:
            if name not in self.KNOWN:
                raise ValueError(f"{kind} output {name!r} is not one of {self.KNOWN}")
        if not self.tip_radius > 0:
            raise ValueError(f"{kind}.tip_radius={self.tip_radius!r} must be positive")

    @property
    def names(self) -> tuple:
        return tuple(self.outputs)

    @property
    def units(self) -> tuple:
        return tuple("m" for _ in self.outputs)

    def _values(self, fit, tip_radius=None) -> np.ndarray:
        require_converged(fit, type(self).__name__, "the measured points are not close enough to the feature "
                          "(check the error model's magnitudes)")
        # tip compensation: inner features gain the tip radius, outer ones lose it; a qualified
        # measurement passes each trial's effective tip radius (m,)
        r = self.tip_radius if tip_radius is None else np.asarray(tip_radius, dtype=float)
        radius = fit.radius + (r if self.inner else -r)
        cols = {"diameter": 2 * radius, "center_x": fit.center[..., 0], "center_y": fit.center[..., 1],
                "center_z": fit.center[..., 2], self.FORM: fit.form_error}
        return np.stack([np.asarray(cols[n], dtype=float) for n in self.outputs], axis=-1)


@dataclass(frozen=True)
class CircleMeasurand(_SizeMeasurand):
    """Circle fitted in a given plane (the part's x'y' plane, thesis Fig 6.8).

    Outputs any of ``diameter``, ``center_x``, ``center_y``, ``center_z``,
    ``roundness`` (metres; the surface diameter after tip compensation: inner
    features gain the tip diameter, outer ones lose it).
    """

    normal: np.ndarray
    plane_point: np.ndarray
    tip_radius: float
    inner: bool = True
    outputs: tuple = ("diameter",)
    start: object = None

    KNOWN = ("diameter", "center_x", "center_y", "center_z", "roundness")
    FORM = "roundness"

    def with_start(self, points) -> "CircleMeasurand":
        """The same measurand warm-started from a fit of ``points`` (n, 3)."""
        fit = fitting.fit_circle(points, normal=self.normal, plane_point=self.plane_point)
        return CircleMeasurand(self.normal, self.plane_point, self.tip_radius, self.inner, self.outputs, fit)

    def __call__(self, points: np.ndarray, tip_radius=None) -> np.ndarray:
        """Values (m, k) of the measured tip centres (m, n, 3); ``tip_radius`` (m,) overrides the nominal."""
        return self._values(fitting.fit_circle(points, normal=self.normal, plane_point=self.plane_point,
                                               start=self.start), tip_radius)


@dataclass(frozen=True)
class SphereMeasurand(_SizeMeasurand):
    """Least-squares sphere; outputs ``diameter``, ``center_x/y/z``, ``form`` [m] (outer: tip subtracted)."""

    tip_radius: float
    outputs: tuple = ("diameter",)
    inner: bool = False
    start: object = None

    KNOWN = ("diameter", "center_x", "center_y", "center_z", "form")
    FORM = "form"

    def with_start(self, points) -> "SphereMeasurand":
        """The same measurand warm-started from a fit of ``points`` (n, 3)."""
        return SphereMeasurand(self.tip_radius, self.outputs, self.inner, fitting.fit_sphere(points))

    def __call__(self, points: np.ndarray, tip_radius=None) -> np.ndarray:
        """Values (m, k) of the measured tip centres (m, n, 3); ``tip_radius`` (m,) overrides the nominal."""
        return self._values(fitting.fit_sphere(points, start=self.start), tip_radius)


@dataclass(frozen=True)
class UncertaintyResult:
    """Monte Carlo result of a CMM measurement, per measurand (SI units).

    ``y``, ``u``: (k,) estimates and standard uncertainties; ``interval`` and
    ``shortest_interval``: (k, 2) 100p % coverage intervals; ``nominal``: (k,)
    values of the measurands at the true contacts (errors off); ``names``/``units``;
    ``method``, ``trials``, ``stable``, ``p``; ``covariance``/``correlation`` (k, k);
    ``monte_carlo``: the full :class:`MonteCarloResult`.  A crash or probe miss in a trial of
    the repeat method stops the run with its error (never a silently dropped trial).
    """

    names: tuple
    units: tuple
    y: np.ndarray
    u: np.ndarray
    interval: np.ndarray
    shortest_interval: np.ndarray
    nominal: np.ndarray
    method: str
    trials: int
    stable: bool
    p: float
    covariance: np.ndarray
    correlation: np.ndarray
    monte_carlo: MonteCarloResult
    settings: dict = field(default_factory=dict)

    @property
    def expanded(self) -> np.ndarray:
        """Half-width of the symmetric coverage interval (the thesis's U at p = 95 %)."""
        return (self.interval[:, 1] - self.interval[:, 0]) / 2

    def to_dict(self) -> dict:
        """Plain data: SI values, and mm / µm figures for people."""
        out = {"method": self.method, "trials": int(self.trials), "stable": bool(self.stable), "p": self.p,
               "settings": self.settings, "measurands": []}
        for i, name in enumerate(self.names):
            entry = {
                "name": name, "unit": self.units[i], "y": float(self.y[i]), "u": float(self.u[i]),
                "interval": [float(v) for v in self.interval[i]],
                "shortest_interval": [float(v) for v in self.shortest_interval[i]],
                "nominal": float(self.nominal[i]),
            }
            if self.units[i] == "m":
                entry["human"] = {"y_mm": float(self.y[i] * 1e3), "u_um": float(self.u[i] * 1e6),
                                  "interval_mm": [float(v * 1e3) for v in self.interval[i]],
                                  "nominal_mm": float(self.nominal[i] * 1e3),
                                  "bias_um": float((self.y[i] - self.nominal[i]) * 1e6)}
            out["measurands"].append(entry)
        out["correlation"] = np.asarray(self.correlation).tolist()
        return out


@dataclass(frozen=True)
class _Spec:
    names: tuple
    units: tuple


def _check_method(method: str) -> None:
    if method not in METHODS:
        raise ValueError(f"method={method!r} must be one of {METHODS}")


def _wrap(result: MonteCarloResult, *, measurand, nominal, method, settings) -> UncertaintyResult:
    k = len(measurand.names)
    y = np.atleast_1d(np.asarray(result.y, dtype=float))
    u = np.atleast_1d(np.asarray(result.u, dtype=float))
    # MonteCarloResult intervals are (low, high) pairs of (k,) arrays
    interval = np.stack([np.atleast_1d(np.asarray(v, dtype=float)) for v in result.interval], axis=-1)
    shortest = np.stack([np.atleast_1d(np.asarray(v, dtype=float)) for v in result.shortest_interval], axis=-1)
    if k > 1:
        cov = np.asarray(result.covariance, dtype=float)
        corr = np.asarray(result.correlation, dtype=float)
    else:
        cov = np.array([[u[0] ** 2]])
        corr = np.array([[1.0]])
    return UncertaintyResult(
        names=tuple(measurand.names), units=tuple(measurand.units), y=y, u=u, interval=interval,
        shortest_interval=shortest, nominal=np.asarray(nominal, dtype=float).reshape(k), method=method,
        trials=int(result.trials), stable=bool(result.stable), p=float(result.p), covariance=cov,
        correlation=corr, monte_carlo=result, settings=settings,
    )


def estimate_uncertainty(
    contacts: ContactBatch,
    *,
    error_model: ErrorModel,
    measurand: Callable[[np.ndarray], np.ndarray],
    method: str = "reuse",
    p: float = 0.95,
    trials: int | None = None,
    n_dig: int | None = None,
    max_trials: int = DEFAULT_MAX_TRIALS,
    seed=None,
    chunk: int | None = None,
    progress=None,
    keep_samples: bool = False,
    repeat: Callable[[np.random.Generator], np.ndarray] | None = None,
    qualification: SphereQualification | tuple | None = None,
    executor=None,
) -> UncertaintyResult:
    """Monte Carlo uncertainty of ``measurand`` for one recorded measurement.

    Parameters
    ----------
    contacts : the true contacts of the measurement (ContactBatch, machine coordinates).
    error_model : the contributors to simulate.
    measurand : callable (m, n, 3) -> (m, k) (or (m,)), with ``names`` and ``units``
        attributes if it has more than one output (see CircleMeasurand).
    method : "reuse", "repeat" or "repeat-engine" (for both repeat methods ``repeat`` must be
        given: :func:`repeat_runner` or :class:`RepeatTask`).  ``repeat`` re-solves each chunk of
        trials at once with the batched solver (``settings["engine_trials"]`` counts the trials a
        certificate sent back to the engine, also on an executor); ``repeat-engine`` re-runs the
        program through the engine for every trial.  With the same ``seed`` and ``chunk`` both give the same
        numbers (to 1e-12 m per point); a plain callable ``repeat`` always runs per trial.
    p, trials, n_dig, max_trials, seed, progress, keep_samples : as for
        :func:`avcmm_drake.metrology.uncertainty.monte_carlo` (exactly one of
        ``trials`` = a-priori M and ``n_dig`` = adaptive, JCGM 101 7.9).
    chunk : trials per random stream and per vectorised evaluation; default 10 000 (reuse),
        1000 (repeat, batched) and 1 (repeat-engine: one stream per trial).
    qualification : the probe qualification of the measurement's stylus and angle
        (:class:`~avcmm_drake.metrology.qualification.SphereQualification`, e.g.
        ``VirtualCmm.qualify(...).monte_carlo``).  Each trial then simulates the
        qualification touches with that trial's error realization (the same machine,
        probe-map and thermal draws as the measurement, its own per-contact random
        draws) and a draw of the sphere's calibrated diameter, and evaluates the
        measurand on the trial's measured points corrected by the trial's tip offset,
        with the trial's effective tip radius.  For the repeat methods the ``repeat``
        callable must then return the qualification's points followed by the
        measurement's (see :func:`repeat_runner`).  ``None``: the nominal tip (the
        thesis's "ideal" probe).  A sequence of them: an uncertain qualification (e.g.
        the unknown start longitude of the pattern), each trial taking one of the
        equally likely alternatives (drawn after the sphere diameter, the same rule for
        every method).  The reuse method simulates every listed alternative's touches; the
        repeat methods' ``repeat`` touches each distinct one once (a repeated alternative
        is a weight) and returns their points in first-appearance order.
    executor : concurrent.futures.Executor, optional
        Run the Monte Carlo chunks (reuse) or trials (repeat) there, e.g. on a Dask
        cluster from :func:`avcmm_drake.distributed.open_executor`; the results are the
        same bit for bit as without it.  For ``method="repeat"`` the ``repeat`` callable
        must then be picklable: a :class:`RepeatTask`, which builds the engine once per
        worker process.

    Raises
    ------
    ValueError : an unknown method, no contacts, a measurand of the wrong shape, a
        qualification of another stylus or angle than the measurement's, or error data that
        do not cover the contacts (before any trial: the file, the needed and the covered range).
    NonConvergedFitError : a fit (measurand or qualification) did not converge in a trial;
        the message names the trial and the active error contributors with their files.
    """
    _check_method(method)
    if not isinstance(contacts, ContactBatch):
        raise TypeError(f"contacts must be a ContactBatch; got {type(contacts).__name__}")
    if contacts.n == 0:
        raise ValueError("the measurement has no contacts; record the feature's hits first")
    names = tuple(getattr(measurand, "names", ("value",)))
    units = tuple(getattr(measurand, "units", ("",) * len(names)))
    nominal = np.asarray(measurand(contacts.tip_center[None]), dtype=float).reshape(-1)
    if nominal.shape != (len(names),) or not np.all(np.isfinite(nominal)):
        raise ValueError(
            f"measurand returned {nominal.tolist()} for the true contacts; expected {len(names)} finite values "
            f"named {names}"
        )
    meas = measurand.with_start(contacts.tip_center) if hasattr(measurand, "with_start") else measurand

    spec = _Spec(names, units)
    settings = {"method": method, "p": p, "trials": trials, "n_dig": n_dig, "max_trials": max_trials,
                "seed": seed, "contributors": [c.name for c in error_model.contributors]}
    quals = _qualifications(qualification, contacts)
    k_q = sum(q.contacts.n for q in quals)
    if quals:
        settings["qualification"] = {"pattern": quals[0].pattern, "touches": k_q, "alternatives": len(quals),
                                     "sphere_diameter": quals[0].sphere_diameter,
                                     "u_sphere_diameter": quals[0].u_sphere_diameter}
    # reuse: every alternative's touches are simulated, in the order given; the repeat methods touch each
    # distinct alternative once (a repeated one is a weight) and return their points in first-appearance order
    layout = _Layout.of(quals, distinct=method != "reuse")
    evaluated = contacts
    for q in reversed(layout.touched):
        evaluated = concatenate_batches(q.contacts, evaluated)

    def values(rng, m, measured):
        """The measurand of one chunk of measured points (qualification touches first)."""
        try:
            return fitted(rng, m, measured)
        except NonConvergedFitError as e:
            raise _in_trials(e, rng, m, error_model) from None

    def fitted(rng, m, measured):
        if not quals:
            return np.asarray(meas(measured), dtype=float).reshape(m, len(names))
        diameter = draw_sphere_diameter(rng, m, quals[0].sphere_diameter, quals[0].u_sphere_diameter)
        fits = [q.fit(measured[:, lo:hi], diameter) for q, (lo, hi) in zip(layout.touched, layout.blocks,
                                                                          strict=True)]
        if len(quals) == 1:
            r_eff, offset = fits[0].tip_radius, fits[0].offset
        else:  # an uncertain qualification: each trial takes one of the equally likely alternatives
            pick = layout.which[rng.integers(0, len(quals), size=m)]
            r_eff = np.stack([f.tip_radius for f in fits])[pick, np.arange(m)]
            offset = np.stack([f.offset for f in fits])[pick, np.arange(m)]
        out = meas(measured[:, layout.touches:] - offset[:, None, :], tip_radius=r_eff)
        return np.asarray(out, dtype=float).reshape(m, len(names))

    error_model.check_coverage(evaluated)  # data that do not cover the contacts fail now, not in a trial
    if method == "reuse":
        chunk = int(chunk or 10_000)

        def simulate(rng, m):
            return values(rng, m, error_model.measure(rng, evaluated, m))

        result = monte_carlo_simulation(simulate, p=p, trials=trials, n_dig=n_dig, max_trials=max_trials,
                                        seed=seed, chunk=chunk, progress=progress, keep_samples=keep_samples,
                                        executor=executor)
        return _wrap(result, measurand=spec, nominal=nominal, method=method,
                     settings={**settings, "chunk": chunk})
    if repeat is None:
        raise ValueError(f"method={method!r} needs repeat=, a callable(trial rng) -> measured points (n, 3) such as "
                         "repeat_runner(...) or RepeatTask(...)")
    _check_repeat_alternatives(repeat, layout.touched)
    if quals:
        settings["qualification"]["distinct"] = len(layout.touched)

    def check(points):
        if points.shape[-2:] != evaluated.tip_center.shape:
            raise ValueError(
                f"the repeat run returned {points.shape[-2]} points; the measurement has {contacts.n}"
                + (f" after {layout.touches} qualification touches ({len(layout.touched)} distinct alternatives)"
                   if quals else "")
            )
        return points

    def engine_trial(run, realizations, i, label):
        try:
            return np.asarray(run(realizations, i), dtype=float)
        except (CrashError, ProbeMissError, TravelLimitError) as e:
            e.add_note(f"in Monte Carlo trial {label} of the repeat method (its errors moved the machine there)")
            raise

    batched = method == "repeat" and callable(getattr(repeat, "batched", None))
    if batched:
        chunk = int(chunk or 1000)
        if executor is None:
            repeat.batched()  # the nominal run (and its refusal of an unknown primitive) before any trial

        def simulate_batched(rng, m):
            realizations = error_model.sample(rng, m)
            got = repeat.batched().measure(error_model, realizations, m)
            points = np.array(check(got.points))
            fallback = np.flatnonzero(~got.certified)
            for i in fallback:
                # a deviation beyond a certificate: this trial goes through the engine
                points[i] = check(engine_trial(repeat.trial, realizations, int(i), f"{int(i) + 1} of a chunk"))
            # the count travels with the chunk's values, so it is known from an executor's workers too
            return ChunkValues(values(rng, m, points), {"engine_trials": int(fallback.size)})

        result = monte_carlo_simulation(simulate_batched, p=p, trials=trials, n_dig=n_dig, max_trials=max_trials,
                                        seed=seed, chunk=chunk, progress=progress, keep_samples=keep_samples,
                                        executor=executor)
        return _wrap(result, measurand=spec, nominal=nominal, method=method,
                     settings={**settings, "chunk": chunk, "engine": "batched",
                               "engine_trials": int((result.counts or {}).get("engine_trials", 0))})

    chunk = int(chunk or 1)
    if chunk > 1 and not callable(getattr(repeat, "trial", None)):
        raise ValueError(f"chunk={chunk} draws the errors of {chunk} trials at once: repeat= must have "
                         "trial(realizations, i) (repeat_runner(...) or RepeatTask(...)); a plain callable runs "
                         "with chunk=1")
    done = [0]

    def simulate_repeat(rng, m):
        if chunk == 1:  # one stream per trial, as trial_generators(seed, n) gives them
            done[0] += 1
            try:
                points = np.asarray(repeat(rng), dtype=float)
            except (CrashError, ProbeMissError, TravelLimitError) as e:
                e.add_note(f"in Monte Carlo trial {done[0]} of the repeat method (its errors moved the machine there)")
                raise
            return values(rng, m, check(points)[None])
        realizations = error_model.sample(rng, m)
        points = np.stack([check(engine_trial(repeat.trial, realizations, i, f"{i + 1} of a chunk"))
                           for i in range(m)])
        return values(rng, m, points)

    result = monte_carlo_simulation(simulate_repeat, p=p, trials=trials, n_dig=n_dig, max_trials=max_trials,
                                    seed=seed, chunk=chunk, progress=progress, keep_samples=keep_samples,
                                    executor=executor)
    return _wrap(result, measurand=spec, nominal=nominal, method=method,
                 settings={**settings, "chunk": chunk, "engine": "per-trial"})


def planned_contacts(cmm, program) -> ContactBatch | None:
    """The contacts a program's hits will make, from their nominal points, before it is run.

    Each hit's tip centre is its surface point plus the tip radius along the nominal normal,
    its axes that minus the stylus offset at the probe angles in force (the machine's now,
    then each angle step's), its probing direction minus the normal.  A real run differs by
    the errors (micrometres), so this is what a check of the error data's coverage before the
    run needs (:meth:`~avcmm_drake.metrology.errors.base.ErrorModel.check_coverage`).

    Parameters
    ----------
    cmm : VirtualCmm
        The machine the program will run on (its station, stylus and current angles).
    program : InspectionProgram

    Returns
    -------
    ContactBatch, or None for a program without hits.
    """
    station = cmm.station
    a, b = cmm.probe_angles
    r = station.tip_radius
    tips, axes, dirs, angles = [], [], [], []
    for step in program.steps:
        kind = type(step).__name__
        if kind == "AnglesStep":
            a, b = float(step.a_deg), float(step.b_deg)
        elif kind == "HitStep":
            n = np.asarray(step.normal, dtype=float)
            n = n / np.linalg.norm(n)
            tip = np.asarray(step.point, dtype=float) + r * n
            tips.append(tip)
            axes.append(tip - station.probe_offset(a, b))
            dirs.append(-n)
            angles.append((a, b))
    if not tips:
        return None
    angles = np.array(angles)
    return ContactBatch(tip_center=tips, axes=axes, direction=dirs, a_deg=angles[:, 0], b_deg=angles[:, 1],
                        stylus_length=cmm.stylus.length, tip_diameter=cmm.stylus.tip_diameter,
                        R_MH=station.info.R_MH)


def _in_trials(error: NonConvergedFitError, rng: np.random.Generator, m: int,
               error_model: ErrorModel) -> NonConvergedFitError:
    """The error of fits that did not converge in a chunk of ``m`` trials, naming the trials and contributors.

    The chunk's index is the last element of its stream's spawn key
    (:func:`avcmm_drake.metrology.uncertainty.streams.chunk_stream`), so trial numbers are the
    run's own, serial or on an executor.
    """
    key = getattr(getattr(rng.bit_generator, "seed_seq", None), "spawn_key", ())
    first = int(key[-1]) * m if key else 0
    trials = first + error.sets
    shown = ", ".join(str(int(t)) for t in trials[:5]) + (", ..." if trials.size > 5 else "")
    active = "; ".join(error_model.sources) or "none (the true contacts)"
    return NonConvergedFitError(
        f"Monte Carlo trial {int(trials[0])}: the {error.what} fit did not converge ({trials.size} of the {m} "
        f"trials {first}-{first + m - 1}: {shown}); active error contributors: {active}; check their data "
        "(magnitudes, units): the measured points are not close enough to the feature to fit",
        what=error.what, sets=trials, total=m,
    )


def _qualifications(qualification, contacts: ContactBatch) -> list:
    """The qualification alternatives as a checked list ([] for none)."""
    if qualification is None:
        return []
    quals = [qualification] if isinstance(qualification, SphereQualification) else list(qualification)
    if not quals:
        raise ValueError("qualification is an empty sequence; give a SphereQualification or None")
    for q in quals:
        _check_qualification(q, contacts)
        if (q.sphere_diameter, q.u_sphere_diameter) != (quals[0].sphere_diameter, quals[0].u_sphere_diameter):
            raise ValueError("the qualification alternatives use different reference spheres; they are alternatives "
                             "of one qualification on one sphere")
    return quals


@dataclass(frozen=True)
class _Layout:
    """Where each qualification alternative's touches are among a trial's points.

    ``touched``: the qualifications whose touches a trial's points hold, in order; ``blocks``:
    their (start, stop) columns; ``which`` (len(alternatives),): each alternative's index in
    ``touched``; ``touches``: the column where the measurement's points start.
    """

    touched: list
    blocks: list
    which: np.ndarray
    touches: int

    @classmethod
    def of(cls, quals: list, *, distinct: bool) -> "_Layout":
        if distinct:
            touched, which = distinct_alternatives(quals)
        else:
            touched, which = list(quals), np.arange(len(quals))
        ends = np.cumsum([0] + [q.contacts.n for q in touched]).tolist()
        return cls(touched, list(zip(ends[:-1], ends[1:], strict=True)), which, ends[-1])


def _check_repeat_alternatives(repeat, touched: list) -> None:
    """The repeat run must touch the distinct qualification alternatives the estimate compensates with."""
    own = getattr(repeat, "sphere_qualifications", None)
    if own is None:
        return  # a plain callable: only the number of points it returns is checked
    own = list(own)
    if len(own) != len(touched) or not all(len(distinct_alternatives([a, b])[0]) == 1
                                           for a, b in zip(own, touched, strict=True)):
        raise ValueError(
            f"the repeat run touches {len(own)} distinct qualification alternative(s); qualification= has "
            f"{len(touched)} distinct one(s) that differ from them: give repeat_runner(..., qualification=) the "
            "same Qualification objects (in the same order) whose .monte_carlo go to qualification="
        )


def _check_qualification(qualification, contacts: ContactBatch) -> None:
    if not isinstance(qualification, SphereQualification):
        raise TypeError(f"qualification is a {type(qualification).__name__}; expected a SphereQualification "
                        "(VirtualCmm.qualify(...).monte_carlo)")
    L, d, a, b = qualification.setup
    for name, value, ref in (("stylus_length", contacts.stylus_length, L), ("tip_diameter", contacts.tip_diameter, d),
                             ("a_deg", contacts.a_deg, a), ("b_deg", contacts.b_deg, b)):
        bad = np.flatnonzero(np.abs(np.asarray(value) - ref) > 1e-9)
        if bad.size:
            raise ValueError(
                f"contact {int(bad[0])} has {name}={float(value[bad[0]])!r}; the qualification is of {name}={ref!r}: "
                "a measurement is compensated with the qualification of its own stylus and angle"
            )


def repeat_runner(cmm, program, error_model: ErrorModel, feature: str, qualification=None) -> "RepeatRun":
    """A per-trial callable for ``estimate_uncertainty(method="repeat", repeat=...)``.

    With ``qualification`` (a :class:`~avcmm_drake.qualify.Qualification` of the feature's
    stylus and angle) each trial first re-touches the reference sphere at the same points
    with the trial's machine, and returns those points followed by the feature's (pass
    ``qualification=q.monte_carlo`` to :func:`estimate_uncertainty`).  A sequence of them
    (an uncertain qualification, equally likely alternatives): each trial touches the sphere
    once per *distinct* alternative (:func:`~avcmm_drake.metrology.qualification.distinct_alternatives`:
    one listed twice is a weight, touched once), all with the trial's machine, and returns
    their points in first-appearance order, then the feature's; pass the same sequence's
    ``.monte_carlo`` to :func:`estimate_uncertainty`, which picks the alternative per trial
    as the reuse method does.

    Each call draws one trial's realization from the given Generator, puts the
    geometric errors into the machine (the parametric errors as error frames of the
    Drake kinematic chain, evaluated through the plant; a volumetric map as a tip
    displacement), re-runs ``program`` through the probing engine (contact search
    and crash checks included), and returns the reported points of ``feature``: the
    nominal tip of the readouts at each contact plus the probe, random and thermal
    errors of that trial evaluated at the contact.  The returned :class:`RepeatRun` also
    runs trial ``i`` of a realization of several trials (:meth:`RepeatRun.trial`) and builds
    the batched solver of the same program (:meth:`RepeatRun.batched`).

    Raises
    ------
    ValueError : the program has no such feature, or the model uses the thesis's sign
        for geometric errors (the repeat method simulates the physical machine, whose
        reported point is the true one minus the volumetric error).
    """
    return RepeatRun(cmm, program, error_model, feature, qualification)


def _distinct_qualifications(qualification) -> list:
    """The distinct alternatives (vcmm ``Qualification`` objects) of a repeat run's qualification."""
    if qualification is None:
        return []
    if hasattr(qualification, "monte_carlo"):
        quals = [qualification]
    elif isinstance(qualification, (list, tuple)):
        quals = list(qualification)
    else:
        raise TypeError(f"qualification is a {type(qualification).__name__}; expected the Qualification of "
                        "VirtualCmm.qualify() or a list/tuple of them (alternatives)")
    if not quals:
        raise ValueError("qualification is an empty sequence; give a Qualification, a sequence of them, or None")
    for q in quals:
        if not hasattr(q, "monte_carlo"):
            raise TypeError(f"qualification holds a {type(q).__name__}; expected the Qualification of "
                            "VirtualCmm.qualify() (its touches are re-run in every trial)")
    _, which = distinct_alternatives([q.monte_carlo for q in quals])
    return [quals[int(np.flatnonzero(which == j)[0])] for j in range(int(which.max()) + 1)]


class RepeatRun:
    """One program's repeat-method trials through the engine (see :func:`repeat_runner`).

    ``run(rng)``: one trial drawn from ``rng`` (the per-trial streams of the repeat method).
    ``run.trial(realizations, i)``: trial ``i`` of ``error_model.sample(rng, k)``, the draws the
    batched method uses for a chunk of ``k`` trials (its engine fallback and reference).
    ``run.batched()``: the :class:`~avcmm_drake.metrology.repeat_batch.BatchedRepeat` of the
    program, from one nominal run through the engine (cached).
    """

    def __init__(self, cmm, program, error_model: ErrorModel, feature: str, qualification=None):
        from avcmm_drake.metrology.errors.parametric import ParametricErrors
        from avcmm_drake.metrology.errors.volumetric_map import VolumetricMapErrors

        names = [s.name for s in program.steps if type(s).__name__ == "BeginFeature"]
        if feature not in names:
            raise ValueError(f"feature={feature!r} is not in the program; it has {names}")
        for c in error_model.contributors:
            if isinstance(c, (ParametricErrors, VolumetricMapErrors)):
                raise ValueError(
                    f"error contributor {c.name!r} uses the thesis's sign (measured = true + Delta); the repeat "
                    "method simulates the physical machine (measured = true - Delta): use geometric_sign='reported'"
                )
        self.cmm, self.program, self.error_model = cmm, program, error_model
        self.feature, self.qualification = feature, qualification
        self.touched = _distinct_qualifications(qualification)
        self._chain_ctx = cmm.station.diagram.CreateDefaultContext()
        self._batched = None
        self._source = None  # the run whose engine and batched solver this one shares (with_error_model)

    @property
    def sphere_qualifications(self) -> list:
        """The :class:`SphereQualification` of each distinct alternative this run touches, in order."""
        return [q.monte_carlo for q in self.touched]

    def with_error_model(self, error_model: ErrorModel) -> "RepeatRun":
        """The same program and qualifications with another error model (e.g. one contributor of a
        budget), sharing this run's engine and its batched solver (the nominal run does not depend
        on the errors)."""
        other = RepeatRun.__new__(RepeatRun)
        other.__dict__.update(self.__dict__)
        other.error_model = error_model
        other._source = self if self._source is None else self._source
        return other

    def __call__(self, rng: np.random.Generator) -> np.ndarray:
        return self.trial(self.error_model.sample(rng, 1), 0)

    def _run(self):
        """Qualification touches and the program's run; (contacts returned, all contacts, retracts)."""
        cmm, station = self.cmm, self.cmm.station
        touched = []
        for qualification in self.touched:  # each distinct alternative once, with the trial's machine
            from avcmm_drake.qualify import touch_sphere

            cmm.set_probe_angles(qualification.a_deg, qualification.b_deg)
            touched += touch_sphere(cmm, np.array([c.nominal_normal for c in qualification.contacts]),
                                    qualification.monte_carlo.reference_centre,
                                    clearance=station.scenario.qualification.clearance)
        result = cmm.replay(self.program)
        retract = [station.scenario.motion.retract] * len(touched)
        retract += [s.retract if s.retract is not None else station.scenario.motion.retract
                    for s in self.program.steps if type(s).__name__ == "HitStep"]
        return touched + result.features[self.feature], touched + result.contacts, retract

    def trial(self, realizations: list, i: int = 0) -> np.ndarray:
        """The reported points (n, 3) of trial ``i`` of ``realizations`` (one per contributor)."""
        from avcmm_drake.machine.error_frames import ChainErrors
        from avcmm_drake.metrology.errors.model import Reported
        from avcmm_drake.metrology.errors.parametric import ParametricErrors
        from avcmm_drake.metrology.errors.volumetric_map import VolumetricMapErrors
        from avcmm_drake.systems.contacts import contact_batch

        cmm, station, chain_ctx = self.cmm, self.cmm.station, self._chain_ctx
        chains, maps, others = [], [], []
        for c, r in zip(self.error_model.contributors, realizations, strict=True):
            inner = c.contributor if isinstance(c, Reported) else None
            if isinstance(inner, ParametricErrors):
                chains.append(ChainErrors(c, r, trial=i))
            elif isinstance(inner, VolumetricMapErrors):
                maps.append((inner, r))
            else:
                others.append((c, r))

        def tip_error(q):
            a, b = cmm.probe_angles
            nominal = q + station.probe_offset(a, b)
            e = np.zeros(3)
            if chains:
                station.set_positions(chain_ctx, [*q, a, b])
                for chain in chains:
                    chain.apply(station, chain_ctx, q)
                e += station.tip_center(chain_ctx) - nominal
            for inner, r in maps:
                one = ContactBatch(tip_center=[nominal], axes=[q], direction=[[0.0, 0.0, -1.0]], a_deg=a, b_deg=b,
                                   stylus_length=cmm.stylus.length, tip_diameter=cmm.stylus.tip_diameter,
                                   R_MH=station.info.R_MH)
                e += inner.evaluate(r, one)[i, 0]
            return e

        cmm.tip_error = tip_error if (chains or maps) else None
        # the trial's machine drives the engine: the session machine measures nothing meanwhile
        session_active, cmm.session_errors.active = cmm.session_errors.active, False
        try:
            contacts, _, _ = self._run()
        finally:
            cmm.tip_error = None
            cmm.session_errors.active = session_active
        batch = contact_batch(contacts, station)
        offsets = np.array([station.probe_offset(c.a_deg, c.b_deg) for c in contacts])
        reported = batch.axes + offsets
        for c, r in others:
            reported = reported + c.evaluate(r, batch)[i]
        return reported

    def batched(self):
        """The batched solver of this program (one nominal run through the engine; cached).

        Raises ValueError for a contact the batched solver does not know (on a hole's rim edge;
        :mod:`avcmm_drake.batched_repeat`).
        """
        if self._source is not None:
            return self._source.batched()
        if self._batched is None:
            import dataclasses

            from avcmm_drake.batched_repeat import batched_repeat
            from avcmm_drake.systems.contacts import contact_batch

            cmm = self.cmm
            saved, cmm.tip_error = cmm.tip_error, None
            session_active, cmm.session_errors.active = cmm.session_errors.active, False  # as in trial()
            start = len(cmm.trace) - 1
            try:
                reported, every, retract = self._run()
            finally:
                cmm.tip_error = saved
                cmm.session_errors.active = session_active
            full = batched_repeat(cmm.station, every, cmm.trace[start:], retract)
            ids = {id(c): k for k, c in enumerate(every)}
            report = np.array([ids[id(c)] for c in reported])
            self._batched = dataclasses.replace(full, report=report, batch=contact_batch(reported, cmm.station))
        return self._batched


def guf_uncertainty(contacts: ContactBatch, *, error_model: ErrorModel, measurand, p: float = 0.95,
                    samples: int = 20_000, seed=0):
    """GUM uncertainty framework for the same measurement (JCGM 100 5.2.2, law of propagation).

    The inputs are the 3n coordinates of the measured points: their estimates are the true
    contacts plus the mean displacement of the error model, their covariance that of the
    displacements (both estimated from ``samples`` draws, so correlated errors are propagated
    with their correlation); the sensitivity coefficients are central finite differences of
    the measurand there.  Returns a
    :class:`~avcmm_drake.metrology.uncertainty.GufResult` per measurand set.
    """
    from avcmm_drake.metrology.uncertainty import gum_uncertainty

    n = contacts.n
    x = contacts.tip_center.reshape(-1)
    if not error_model.contributors:
        cov = np.zeros((3 * n, 3 * n))
    else:
        rng = np.random.default_rng(seed)
        d = error_model.displacement(error_model.sample(rng, samples), contacts, samples).reshape(samples, 3 * n)
        cov = np.cov(d, rowvar=False)
        x = x + d.mean(axis=0)  # the input estimates carry the errors' systematic part
    meas = measurand.with_start(contacts.tip_center) if hasattr(measurand, "with_start") else measurand
    k = len(getattr(measurand, "names", ("value",)))

    def model(x):
        return np.asarray(meas(x.reshape(-1, n, 3)), dtype=float).reshape(x.shape[0], k)

    # steps of 1e-4 relative to ~0.1 m coordinates would be 10 µm; use 1 µm-scale steps
    return gum_uncertainty(model, x, covariance=cov, p=p, rel_step=1e-5)


def write_report(result: UncertaintyResult, folder, *, stem: str = "uncertainty", guf=None,
                 budget: UncertaintyBudget | None = None) -> dict:
    """Write ``<stem>.json`` (SI and mm/µm), ``<stem>_samples.csv`` (when the run kept its samples)
    and one histogram ``<stem>_<measurand>.png`` per measurand with the coverage intervals, the GUF
    normal (when ``guf`` is given) and the nominal value; with ``budget``, its table in the JSON
    (``budget``) and ``<stem>_budget.md/.png``.  Returns the paths written."""
    import json
    from pathlib import Path

    from avcmm_drake.metrology.uncertainty import report

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    data = result.to_dict()
    if guf is not None:
        u = np.atleast_1d(np.asarray(guf.u, dtype=float))
        y = np.atleast_1d(np.asarray(guf.y, dtype=float))
        for i, entry in enumerate(data["measurands"]):
            entry["guf"] = {"y": float(y[i]), "u": float(u[i])}
    paths = {"json": folder / f"{stem}.json"}
    if budget is not None:
        data["budget"] = budget.to_dict()
        paths.update(report.write_budget(folder, data["budget"], stem=f"{stem}_budget", write_json=False))
    paths["json"].write_text(json.dumps(data, indent=2))
    mc = result.monte_carlo
    if mc.samples is not None:
        paths["samples"] = report.write_samples_csv(folder / f"{stem}_samples.csv", mc, names=list(result.names),
                                                    length=all(u == "m" for u in result.units))
        for i, name in enumerate(result.names):
            if not result.u[i] > 0:
                continue  # a measurand the errors do not move (e.g. the height of a circle in its plane)
            path = folder / f"{stem}_{name}.png"
            guf_i = guf if guf is not None and np.atleast_1d(guf.u)[i] > 0 else None
            report.plot_histogram(path, mc, guf=guf_i, nominal=float(result.nominal[i]),
                                  index=i, length=result.units[i] == "m",
                                  title=f"{name}: {result.method} method, {result.trials} trials")
            paths[name] = path
    return paths


_ENGINES: dict = {}  # per process: RepeatTask key -> the repeat runner built from it


class RepeatTask:
    """A picklable repeat-method trial: builds the engine from the scenario once per process.

    ``RepeatTask(scenario, program, feature, qualification)(rng)`` returns what
    ``repeat_runner(VirtualCmm(scenario), program, build_error_model(scenario.errors, type),
    feature, qualification)(rng)`` returns (``qualification``: None, a ``Qualification`` or a
    sequence of them, carried as data: each worker re-touches their points).  A Drake
    diagram (and the scenario's Drake ``Transform`` poses) cannot be sent to another
    process, so the task carries the scenario and the program as their YAML text and each
    worker process builds its own station the first time it runs one (cached by ``key``,
    the task's identity).
    """

    def __init__(self, scenario, program, feature: str, qualification=None):
        from pydrake.common.yaml import yaml_dump_typed

        self.scenario_yaml = yaml_dump_typed(scenario)
        self.program_yaml = yaml_dump_typed(program)
        self.feature = feature
        # the qualifications are plain data (their touches' contacts); each worker re-touches them
        self.touched = _distinct_qualifications(qualification)
        self.key = uuid.uuid4().hex

    @property
    def sphere_qualifications(self) -> list:
        """As :attr:`RepeatRun.sphere_qualifications` (the distinct alternatives touched)."""
        return [q.monte_carlo for q in self.touched]

    def runner(self):
        """The repeat runner of this process (built on first use)."""
        run = _ENGINES.get(self.key)
        if run is None:
            from avcmm_drake.metrology.errors.model import build_error_model
            from avcmm_drake.program import InspectionProgram
            from avcmm_drake.scenario import load_scenario
            from avcmm_drake.vcmm import VirtualCmm

            scenario = load_scenario(self.scenario_yaml)
            cmm = VirtualCmm(scenario)
            model = build_error_model(scenario.errors, scenario.cmm.type)
            program = InspectionProgram.load(self.program_yaml)
            run = _ENGINES[self.key] = repeat_runner(cmm, program, model, self.feature, self.touched or None)
        return run

    def __call__(self, rng: np.random.Generator) -> np.ndarray:
        return self.runner()(rng)

    def trial(self, realizations: list, i: int = 0) -> np.ndarray:
        """Trial ``i`` of ``realizations`` through this process's engine (:meth:`RepeatRun.trial`)."""
        return self.runner().trial(realizations, i)

    def batched(self):
        """This process's batched solver of the program (:meth:`RepeatRun.batched`)."""
        return self.runner().batched()


#: Human names of the contributors in a budget (by ErrorContributor.name).
CONTRIBUTOR_LABELS = {
    "reported:parametric": "machine geometry", "parametric": "machine geometry",
    "reported:volumetric_map": "volumetric map", "volumetric_map": "volumetric map",
    "probe": "probe lobing", "random": "random", "thermal": "thermal",
}
SPHERE_CONTRIBUTOR = "qualification sphere"


@dataclass(frozen=True)
class BudgetEntry:
    """One contributor of an uncertainty budget (SI units, per measurand).

    ``mean_shift``: (k,) Monte Carlo mean with only this contributor on, minus the
    nominal value; ``u``: (k,) standard uncertainty with only this contributor on;
    ``share``: (k,) ``u**2`` over the sum of all entries' ``u**2`` (0 where that sum is 0).
    """

    contributor: str
    label: str
    mean_shift: np.ndarray
    u: np.ndarray
    share: np.ndarray


@dataclass(frozen=True)
class UncertaintyBudget:
    """Per-contributor budget of a measurement: one entry per contributor switched on alone.

    ``u_sum`` is the root sum of squares of the entries' ``u`` (equal to the full model's
    u when the contributors act independently and linearly); ``trials``, ``seed`` and
    ``method`` of each one-contributor run.  The qualification (when given) stays on in every run: it
    is part of the measurement, not a contributor; its sphere's calibration uncertainty
    is the ``qualification sphere`` entry.
    """

    names: tuple
    units: tuple
    nominal: np.ndarray
    entries: tuple
    u_sum: np.ndarray
    trials: int
    seed: object
    method: str = "reuse"

    def to_dict(self) -> dict:
        """Plain data: SI values and µm figures for lengths, per measurand."""
        out = {"trials": int(self.trials), "seed": self.seed, "method": self.method, "measurands": []}
        for i, name in enumerate(self.names):
            length = self.units[i] == "m"
            rows = []
            for e in self.entries:
                row = {"contributor": e.contributor, "label": e.label, "mean_shift": float(e.mean_shift[i]),
                       "u": float(e.u[i]), "variance_share": float(e.share[i])}
                if length:
                    row["mean_shift_um"] = float(e.mean_shift[i] * 1e6)
                    row["u_um"] = float(e.u[i] * 1e6)
                rows.append(row)
            entry = {"name": name, "unit": self.units[i], "u_sum": float(self.u_sum[i]), "contributors": rows}
            if length:
                entry["u_sum_um"] = float(self.u_sum[i] * 1e6)
            out["measurands"].append(entry)
        return out


def uncertainty_budget(contacts: ContactBatch, *, error_model: ErrorModel, measurand, trials: int = 10_000,
                       seed=None, qualification: SphereQualification | tuple | None = None, p: float = 0.95,
                       chunk: int | None = None, method: str = "reuse", repeat=None) -> UncertaintyBudget:
    """The uncertainty budget of a measurement (``trials`` a-priori trials per entry).

    One Monte Carlo run per contributor of ``error_model`` with only that contributor on,
    and, when the qualification's sphere has a calibration uncertainty, one with only
    that on.  Each run uses the seed ``[seed, j]`` for its j-th entry (reproducible).
    ``method``: as for :func:`estimate_uncertainty`; for the repeat methods ``repeat`` is the
    full model's :class:`RepeatRun`, whose ``with_error_model`` gives each entry's run (sharing
    the engine and the batched solver's nominal run).

    Examples
    --------
    >>> from avcmm_drake.metrology.errors.random_error import RandomErrors
    >>> batch = ContactBatch(tip_center=[[0.01, 0, 0], [0, 0.01, 0], [-0.01, 0, 0], [0, -0.01, 0]],
    ...                      axes=np.zeros((4, 3)), direction=[[1.0, 0, 0], [0, 1, 0], [-1, 0, 0], [0, -1, 0]],
    ...                      a_deg=0.0, b_deg=0.0, stylus_length=0.03, tip_diameter=0.002)
    >>> m = CircleMeasurand(normal=np.array([0, 0, 1.0]), plane_point=np.zeros(3), tip_radius=0.001)
    >>> b = uncertainty_budget(batch, error_model=ErrorModel((RandomErrors(1e-6),)), measurand=m, trials=20000,
    ...                        seed=1)
    >>> [e.label for e in b.entries], round(float(b.entries[0].u[0]) * 1e6, 1)  # 2 sigma / sqrt(4) = 1 um
    (['random'], 1.0)
    """
    runs = [(c.name, CONTRIBUTOR_LABELS.get(c.name, c.name), ErrorModel((c,)), _without_sphere(qualification))
            for c in error_model.contributors]
    if _sphere_u(qualification) > 0:
        runs.append((SPHERE_CONTRIBUTOR, SPHERE_CONTRIBUTOR, ErrorModel(()), qualification))
    _check_method(method)
    if method != "reuse" and not callable(getattr(repeat, "with_error_model", None)):
        raise ValueError(f"a budget by method={method!r} needs repeat=, the full model's repeat_runner(...): each "
                         f"entry re-runs it with one contributor; got {type(repeat).__name__}")
    entries, names, units, nominal = [], None, None, None
    for j, (name, label, model, qual) in enumerate(runs):
        r = estimate_uncertainty(contacts, error_model=model, measurand=measurand, trials=trials, p=p,
                                 seed=[*np.atleast_1d(seed if seed is not None else 0).tolist(), j], chunk=chunk,
                                 qualification=qual, method=method,
                                 repeat=None if method == "reuse" else repeat.with_error_model(model))
        names, units, nominal = r.names, r.units, r.nominal
        entries.append((name, label, r.y - r.nominal, r.u))
    if not entries:
        k = len(getattr(measurand, "names", ("value",)))
        names = tuple(getattr(measurand, "names", ("value",)))
        units = tuple(getattr(measurand, "units", ("",) * k))
        nominal = np.asarray(measurand(contacts.tip_center[None]), dtype=float).reshape(-1)
        return UncertaintyBudget(names, units, nominal, (), np.zeros(k), int(trials), seed, method)
    var = np.sum([u**2 for *_, u in entries], axis=0)
    safe = np.where(var > 0, var, 1.0)
    out = tuple(BudgetEntry(name, label, np.asarray(shift), np.asarray(u), np.where(var > 0, u**2 / safe, 0.0))
                for name, label, shift, u in entries)
    return UncertaintyBudget(names, units, nominal, out, np.sqrt(var), int(trials), seed, method)


def _without_sphere(qualification):
    import dataclasses

    if qualification is None:
        return None
    if isinstance(qualification, SphereQualification):
        return dataclasses.replace(qualification, u_sphere_diameter=0.0)
    return tuple(dataclasses.replace(q, u_sphere_diameter=0.0) for q in qualification)


def _sphere_u(qualification) -> float:
    if qualification is None:
        return 0.0
    first = qualification if isinstance(qualification, SphereQualification) else tuple(qualification)[0]
    return first.u_sphere_diameter
