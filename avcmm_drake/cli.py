"""The ``avcmm`` command.

Subcommands (``avcmm <command> --help`` for each):

- ``avcmm demo``: the FN503 with the ring gauge in Meshcat with the jog console;
  runs the thesis's 4-point ring program, prints the fitted diameter, its
  uncertainty and the Meshcat URL.
- ``avcmm run SCENARIO.yaml [--program P.yaml]``: build the station of a
  scenario; with a program, run it and print the fitted features.
- ``avcmm dmis run PROGRAM.dmi --scenario S.yaml [--output OUT.dmo]``: run a
  DMIS program on the virtual CMM and write the DMIS output.
- ``avcmm dmis export PROGRAM.yaml [-o OUT.dmi]``: write an inspection program
  as DMIS.
- ``avcmm ipp serve --scenario S.yaml [--host 127.0.0.1] [--port 1294] [--meshcat]``:
  the virtual CMM as an I++ DME server; ``avcmm ipp run FILE.prg [--host --port]
  [-o OUT.res]``: send a command file and write the responses.
- ``avcmm uncertainty SCENARIO.yaml --program P.yaml --feature NAME``: Monte Carlo
  uncertainty of a circle or sphere feature (reuse or repeat method), with a
  JSON report, samples and histograms under ``--output``.
- ``avcmm study ring-gauge --output DIR [--quick]`` and ``avcmm study
  sphere-timing --output DIR``: the thesis's validation and timing studies.

Every command takes ``--json`` (one JSON object on standard output, SI units)
and ``--debug`` (show the traceback of an error), and reports progress of long
work on standard error.  Exit status 0 on success, 2 for bad arguments, input
or output files (one line naming the problem, never a traceback), 1 for a
measurement that failed (crash, probe miss) or an internal error, 130 after
Ctrl-C (nothing half-written is left behind).

Adding a command: write ``def cmd_name(args) -> dict`` (return the JSON
result; print the human text with :func:`say`) and ``def add_name(parser)``
(its arguments), and list them in :data:`COMMANDS` (or in a group such as
:data:`DMIS_COMMANDS`).  Raise ``ValueError``/``TypeError``/``OSError`` for a
user's mistake: :func:`main` prints it as one line.  A command that writes
adds its output with :func:`add_output` (``--output`` and ``--force``) and
writes through :mod:`avcmm_drake.outputs`: ``check_output`` before the work,
``write_text`` / ``atomic_folder`` for the result, so nothing is overwritten
without ``--force`` and no half-written output is ever left.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import sys
import time
import traceback
from pathlib import Path

from avcmm_drake import outputs

__all__ = ["main", "build_parser", "add_output", "describe_error", "COMMANDS", "DMIS_COMMANDS", "IPP_COMMANDS",
           "STUDY_COMMANDS"]


class _Output:
    """Human text to stdout unless --json; progress lines to stderr."""

    json = False

    def say(self, text: str = "") -> None:
        if not self.json:
            print(text, flush=True)

    def progress(self, text: str) -> None:
        print(f"avcmm: {text}", file=sys.stderr, flush=True)


OUT = _Output()
say = OUT.say
progress = OUT.progress


def add_output(p: argparse.ArgumentParser, help_: str, *, required: bool = False, flag=("--output",)) -> None:
    """``--output`` (a file or folder, as ``help_`` says) and ``--force`` (replace an existing one)."""
    p.add_argument(*flag, type=Path, required=required, help=help_)
    outputs.add_force_argument(p)


def _feature_json(f) -> dict:
    d = {"kind": f.kind, "location_m": [float(v) for v in f.location]}
    if f.vector is not None:
        d["vector"] = [float(v) for v in f.vector]
    if f.radius is not None:
        d["diameter_m"] = 2.0 * float(f.radius)
    if f.half_angle is not None:
        d["half_angle_rad"] = float(f.half_angle)
    if f.form_error is not None:
        d["form_error_m"] = float(f.form_error)
    if len(f.contacts):
        d["points"] = len(f.contacts)
    return d


def _feature_text(name: str, f) -> str:
    loc = ", ".join(f"{v * 1000:.6f}" for v in f.location)
    text = f"{name}: {f.kind} at ({loc}) mm"
    if f.radius is not None:
        text += f", diameter {2000 * f.radius:.6f} mm"
    if f.half_angle is not None:
        text += f", included angle {math.degrees(2 * f.half_angle):.6f} deg"
    if f.form_error is not None and len(f.contacts):
        text += f", form {f.form_error * 1e6:.3f} um ({len(f.contacts)} points)"
    return text


def _fit_program_features(cmm, result) -> dict:
    from avcmm_drake.dmis.features import fit_feature, nominal_feature

    out = {}
    for name, contacts in result.features.items():
        step = result.feature_steps[name]
        nominal = None
        if step.nominal:
            nominal = nominal_feature(step.kind, step.nominal, step.inner)
        out[name] = fit_feature(
            step.kind, contacts, cmm.station.tip_radius, nominal=nominal, inner=step.inner
        )
    return out


# --------------------------------------------------------------------------- demo


def add_demo(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--setup",
        type=int,
        default=1,
        help="ring-gauge setup of thesis Table 6.3 (1..20; default 1: table centre, "
        "30 mm stylus, A = B = 0)",
    )
    p.add_argument(
        "--no-wait", action="store_true", help="exit at once instead of running the jog console until Ctrl-C"
    )
    p.add_argument("--seconds", type=float, default=None, help="run the jog console this long, then exit")
    add_host(p)


def add_host(p: argparse.ArgumentParser) -> None:
    """``--host`` / ``--port`` of a command that starts a server (Meshcat, I++ ...)."""
    from avcmm_drake.view import DEFAULT_HOST

    p.add_argument("--host", default=DEFAULT_HOST,
                   help=f"interface the server listens on (default {DEFAULT_HOST}: this machine only; "
                        "0.0.0.0 or '*' for every interface, i.e. anyone on the network)")  # fmt: skip
    p.add_argument("--port", type=int, default=None, help="TCP port (default: the first free one from 7000)")


def cmd_demo(args) -> dict:
    from avcmm_drake.console import VirtualConsole
    from avcmm_drake.estimate import CircleMeasurand, estimate_uncertainty
    from avcmm_drake.metrology.errors.model import build_error_model
    from avcmm_drake.metrology.uncertainty import ProgressBar
    from avcmm_drake.studies.ring_gauge import study_error_config
    from avcmm_drake.studies.ring_gauge_setups import RING_BORE, ring_program, ring_scenario
    from avcmm_drake.systems.contacts import contact_batch
    from avcmm_drake.vcmm import VirtualCmm
    from avcmm_drake.view import set_viewpoint, start_meshcat

    scenario = ring_scenario(args.setup)
    scenario.errors = study_error_config()
    progress(f"starting Meshcat on {args.host}")
    meshcat = start_meshcat(args.host, args.port)
    progress("building the FN503 station with the ring gauge")
    cmm = VirtualCmm(scenario, meshcat=meshcat)
    console = VirtualConsole(cmm, meshcat)
    set_viewpoint(cmm.station, meshcat, "iso", cmm.context)
    url = meshcat.web_url()
    say(f"Meshcat: {url}")
    program = ring_program(scenario)
    progress(f"running {program.name!r} ({program.hits} hits)")
    result = cmm.replay(program)
    bore = _fit_program_features(cmm, result)["bore"]
    contacts = result.features["bore"]
    batch = contact_batch(contacts, cmm.station)
    axis = scenario.workpieces[0].pose.GetDeterministicValue().rotation().matrix()[:, 2]
    measurand = CircleMeasurand(normal=axis, plane_point=batch.tip_center[0], tip_radius=cmm.station.tip_radius)
    progress("uncertainty: adaptive Monte Carlo (n_dig = 1, p = 0.95), FN503/TP2 error model")
    bar = None if OUT.json else ProgressBar(label="Monte Carlo")
    try:
        u = estimate_uncertainty(batch, error_model=build_error_model(scenario.errors, scenario.cmm.type),
                                 measurand=measurand, n_dig=1, p=0.95, seed=scenario.random_seed, progress=bar)
    finally:
        if bar is not None:
            bar.close()
    say(
        f"ring gauge setup {args.setup}: fitted bore diameter {bore.diameter * 1000:.6f} mm "
        f"(calibrated {RING_BORE * 1000:.5f} mm), {len(result)} points, "
        f"{result.time:.1f} s machine time"
    )
    say(f"uncertainty: D = {u.y[0] * 1000:.5f} mm, u(D) = {u.u[0] * 1e6:.2f} µm, 95 % interval "
        f"[{u.interval[0, 0] * 1000:.5f}, {u.interval[0, 1] * 1000:.5f}] mm, {u.trials} trials")
    out = {
        "command": "demo",
        "setup": args.setup,
        "meshcat_url": url,
        "diameter_m": bore.diameter,
        "calibrated_diameter_m": RING_BORE,
        "points": len(result),
        "machine_time_s": result.time,
        "uncertainty": u.to_dict(),
    }
    if not args.no_wait:
        _emit(out)
        out = None
        say("jog console running in the Meshcat page (Open Controls); Ctrl-C to quit")
        try:
            console.run(duration=args.seconds)
        finally:
            console.close()
    return out


# --------------------------------------------------------------------------- run


def add_run(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", type=Path, help="scenario YAML file")
    p.add_argument("--program", type=Path, help="inspection program YAML (InspectionProgram.save)")


def cmd_run(args) -> dict:
    from avcmm_drake.program import InspectionProgram
    from avcmm_drake.scenario import load_scenario
    from avcmm_drake.vcmm import VirtualCmm

    scenario = load_scenario(args.scenario)
    program = InspectionProgram.load(args.program) if args.program is not None else None
    progress(f"building the station of {args.scenario}")
    cmm = VirtualCmm(scenario)
    info = cmm.station.info
    out = {
        "command": "run",
        "scenario": str(args.scenario),
        "cmm_type": info.cmm_type,
        "travel_lower_m": info.lower.tolist(),
        "travel_upper_m": info.upper.tolist(),
        "parts": [p.name for p in cmm.station.parts],
    }
    say(
        f"{args.scenario}: {info.cmm_type}, travel {[round(v * 1000) for v in info.lower]} .. "
        f"{[round(v * 1000) for v in info.upper]} mm, parts {out['parts']}"
    )
    if program is None:
        say("no --program: the station was built and the scenario checked")
        return out
    from avcmm_drake.estimate import planned_contacts

    planned = planned_contacts(cmm, program)
    if planned is not None:  # error data that do not cover the program's hits fail before it runs
        cmm.station.error_model.check_coverage(planned)
    progress(
        f"running {program.name or args.program} ({len(program.steps)} steps, {program.hits} hits)"
    )
    result = cmm.replay(program)
    features = _fit_program_features(cmm, result)
    for name, f in features.items():
        say(_feature_text(name, f))
    say(f"{len(result)} points, {result.time:.1f} s machine time")
    out.update(
        program=str(args.program),
        points=len(result),
        machine_time_s=result.time,
        features={k: _feature_json(f) for k, f in features.items()},
    )
    return out


# --------------------------------------------------------------------------- dmis


def add_dmis_run(p: argparse.ArgumentParser) -> None:
    p.add_argument("program", type=Path, help="DMIS part program (.dmi)")
    p.add_argument(
        "--scenario", type=Path, required=True, help="scenario YAML with the machine and part"
    )
    add_output(p, "write the DMIS output here (default: standard output)")
    p.add_argument("--ipp", metavar="HOST:PORT",
                   help="run on this I++ DME server instead (the scenario describes that machine: head, stylus, tools)")


def cmd_dmis_run(args) -> dict:
    from avcmm_drake.dmis import run_dmis
    from avcmm_drake.exceptions import CrashError, ProbeMissError
    from avcmm_drake.scenario import load_scenario
    from avcmm_drake.vcmm import VirtualCmm

    if not args.program.is_file():
        raise FileNotFoundError(f"DMIS file {args.program} does not exist")
    if args.output is not None:
        outputs.check_output(args.output, force=args.force, inputs=[args.program, args.scenario])
    scenario = load_scenario(args.scenario)
    if args.ipp:
        from avcmm_drake.ipp.dmis_machine import IppDmisMachine, parse_address

        progress(f"connecting to the I++ DME server {args.ipp}")
        machine = IppDmisMachine(*parse_address(args.ipp), scenario)
    else:
        progress(f"building the station of {args.scenario}")
        machine = contextlib.nullcontext(VirtualCmm(scenario))
    last = [0.0]

    def report(line, total):
        now = time.monotonic()
        if now - last[0] > 0.5 or line == total:
            last[0] = now
            progress(f"{args.program}: line {line}/{total}")

    try:
        with machine as cmm:
            result = run_dmis(args.program, cmm, progress=report)
    except (OSError, RuntimeError) as e:  # connection failures; a refused command (IppRemoteError)
        if not args.ipp or isinstance(e, (CrashError, ProbeMissError)):
            raise
        raise ValueError(f"I++ server {args.ipp}: {e}") from None
    if args.output is not None:
        outputs.write_text(args.output, result.output, force=args.force, inputs=[args.program, args.scenario])
        say(f"wrote {args.output}")
    elif not OUT.json:
        sys.stdout.write(result.output)
    for note in result.notes:
        progress(f"note: {note}")
    bad = [t.label for t in result.tolerances if not t.in_tolerance]
    say(
        f"{len(result.actuals)} features, {len(result.tolerances)} tolerance results"
        + (f", out of tolerance: {', '.join(bad)}" if bad else ", all in tolerance")
        + f"; {result.time:.1f} s machine time"
    )
    return {
        "command": "dmis run",
        "program": str(args.program),
        "name": result.name,
        "output": str(args.output) if args.output else None,
        "features": {k: _feature_json(f) for k, f in result.actuals.items()},
        "tolerances": [
            {
                "label": t.label,
                "kind": t.kind,
                "features": list(t.features),
                "value": t.value,
                "lower": t.lower,
                "upper": t.upper,
                "in_tolerance": t.in_tolerance,
            }
            for t in result.tolerances
        ],
        "notes": list(result.notes),
        "machine_time_s": result.time,
        **({"dmis_output": result.output} if args.output is None else {}),
    }


def add_dmis_compare(p: argparse.ArgumentParser) -> None:
    p.add_argument("actual", type=Path, help="DMIS output file of a run")
    p.add_argument("expected", type=Path, help="the expected DMIS output file")
    p.add_argument("--length-tol", type=float, default=0.0, help="lengths equal within this [mm] (default 0)")
    p.add_argument("--angle-tol", type=float, default=0.0, help="angles equal within this [deg] (default 0)")


def cmd_dmis_compare(args) -> dict:
    import math

    from avcmm_drake.dmis import compare_outputs, read_output

    diffs = compare_outputs(
        read_output(args.actual),
        read_output(args.expected),
        length_tol=args.length_tol / 1000,
        angle_tol=math.radians(args.angle_tol),
    )
    result = {
        "command": "dmis compare",
        "actual": str(args.actual),
        "expected": str(args.expected),
        "equal": not diffs,
        "differences": [
            {"label": d.label, "quantity": d.quantity, "actual": d.actual, "expected": d.expected,
             "difference": d.difference}
            for d in diffs
        ],
    }
    if not OUT.json:
        for d in diffs:
            print(d)
    say(f"{len(diffs)} difference(s)" if diffs else "no differences")
    if diffs:  # differences are the answer, not an error: status 1, like diff(1)
        if OUT.json:
            print(json.dumps(result, indent=2), flush=True)
        raise SystemExit(1)
    return result


def add_dmis_export(p: argparse.ArgumentParser) -> None:
    p.add_argument("program", type=Path, help="inspection program YAML (InspectionProgram.save)")
    add_output(p, "write the DMIS program here (default: standard output)", flag=("-o", "--output"))


def cmd_dmis_export(args) -> dict:
    from avcmm_drake.dmis import write_dmis
    from avcmm_drake.program import InspectionProgram

    if not args.program.is_file():
        raise FileNotFoundError(f"program file {args.program} does not exist")
    if args.output is not None:
        outputs.check_output(args.output, force=args.force, inputs=[args.program])
    text = write_dmis(InspectionProgram.load(args.program))
    if args.output is not None:
        outputs.write_text(args.output, text, force=args.force, inputs=[args.program])
        say(f"wrote {args.output} ({len(text.splitlines())} lines)")
    elif not OUT.json:
        sys.stdout.write(text)
    return {
        "command": "dmis export",
        "program": str(args.program),
        "output": str(args.output) if args.output else None,
        "lines": len(text.splitlines()),
        **({"dmis": text} if args.output is None else {}),
    }


# --------------------------------------------------------------------------- uncertainty


def add_uncertainty(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", type=Path, help="scenario YAML file")
    p.add_argument("--program", type=Path, required=True, help="inspection program YAML (InspectionProgram)")
    p.add_argument("--feature", required=True, help="name of the program's feature (circle or sphere)")
    p.add_argument("--method", choices=("reuse", "repeat", "repeat-engine"), default="reuse",
                   help="reuse: the recorded contacts perturbed (thesis's non-repetition method); repeat: each "
                        "trial's contacts re-solved where its erroneous machine touches, a chunk of trials at once "
                        "(batched; a trial a certificate does not cover is re-run through the engine); "
                        "repeat-engine: the program re-run through the probing engine for every trial (the "
                        "reference, ~100x slower)")
    group = p.add_mutually_exclusive_group()
    group.add_argument("--trials", type=int, help="a-priori number of Monte Carlo trials")
    group.add_argument("--n-dig", type=int, default=None, help="adaptive mode: significant digits of u (default 1)")
    p.add_argument("--p", type=float, default=0.95, help="coverage probability (default 0.95)")
    p.add_argument("--errors", choices=("scenario", "fn503"), default="scenario",
                   help="error model: the scenario's `errors` section, or the FN503/TP2 model of the ring study")
    add_output(p, "folder for the JSON report, samples CSV and histograms")
    p.add_argument("--workers", type=int, default=1,
                   help="worker processes of a local Dask cluster (default 1: no cluster); same numbers for any N")
    p.add_argument("--scheduler", help="address of a running Dask scheduler (tcp://host:8786) instead")
    p.add_argument("--budget-trials", type=int, default=10_000,
                   help="a-priori trials per contributor of the uncertainty budget (default 10000)")


def cmd_uncertainty(args) -> dict:
    import numpy as np

    from avcmm_drake.distributed import open_executor
    from avcmm_drake.estimate import (
        CircleMeasurand,
        RepeatTask,
        SphereMeasurand,
        estimate_uncertainty,
        guf_uncertainty,
        planned_contacts,
        repeat_runner,
        uncertainty_budget,
        write_report,
    )
    from avcmm_drake.metrology.errors.model import build_error_model
    from avcmm_drake.metrology.uncertainty import ProgressBar
    from avcmm_drake.program import InspectionProgram
    from avcmm_drake.scenario import load_scenario
    from avcmm_drake.studies.ring_gauge import study_error_config
    from avcmm_drake.systems.contacts import contact_batch
    from avcmm_drake.vcmm import VirtualCmm

    if args.output is not None:
        outputs.check_output(args.output, force=args.force, inputs=[args.scenario, args.program], folder=True)
    scenario = load_scenario(args.scenario)
    if args.errors == "fn503":
        scenario.errors = study_error_config()
    program = InspectionProgram.load(args.program)
    spec_model = None
    if not scenario.errors.spec.is_off:  # machines sampled from the specification (errors.spec)
        from avcmm_drake.studies.iso10360 import nominal_scenario, spec_error_model

        spec_model, _ = spec_error_model(scenario, log=progress)
        cmm = VirtualCmm(nominal_scenario(scenario))
    else:
        cmm = VirtualCmm(scenario)
    model = spec_model if spec_model is not None else build_error_model(scenario.errors, scenario.cmm.type)
    planned = planned_contacts(cmm, program)
    if planned is not None:  # error data that do not cover the program's hits fail before it runs
        model.check_coverage(planned)
    progress(f"running {program.name or args.program} ({program.hits} hits)")
    result = cmm.replay(program)
    if args.feature not in result.features:
        raise ValueError(f"--feature {args.feature!r} is not in the program; it has {sorted(result.features)}")
    step = result.feature_steps[args.feature]
    contacts = result.features[args.feature]
    if not contacts:
        raise ValueError(f"feature {args.feature!r} has no contacts")
    batch = contact_batch(contacts, cmm.station)
    r_tip = cmm.station.tip_radius
    if step.kind == "circle":
        normal = np.asarray(step.nominal[3:6]) if len(step.nominal) >= 7 else None
        if normal is None:
            raise ValueError(f"circle {args.feature!r} needs a nominal [x, y, z, i, j, k, r] to give its plane")
        measurand = CircleMeasurand(normal=normal, plane_point=batch.tip_center[0], tip_radius=r_tip,
                                    inner=step.inner, outputs=("diameter", "center_x", "center_y", "center_z"))
    elif step.kind == "sphere":
        measurand = SphereMeasurand(tip_radius=r_tip, inner=step.inner,
                                    outputs=("diameter", "center_x", "center_y", "center_z"))
    else:
        raise ValueError(f"feature {args.feature!r} is a {step.kind}; the command evaluates circles and spheres "
                         "(use avcmm_drake.estimate.estimate_uncertainty with a measurand for others)")
    qual = None
    if scenario.qualification.tip == "qualified":  # as CMM software: qualify the feature's stylus/angle first
        cmm.set_probe_angles(contacts[0].a_deg, contacts[0].b_deg)
        qual = cmm.qualify()
        progress(f"qualified on the reference sphere ({qual.pattern}-point pattern): effective tip "
                 f"Ø{2 * qual.tip_radius * 1000:.6f} mm")
    n_dig = args.n_dig if args.trials is None else None
    if args.trials is None and n_dig is None:
        n_dig = 1
    progress(f"Monte Carlo, {args.method} method, " + (f"{args.trials} trials" if args.trials else
                                                       f"adaptive n_dig = {n_dig}"))
    distributed = args.workers != 1 or args.scheduler is not None
    repeat = None
    if args.method in ("repeat", "repeat-engine"):
        # On a cluster each worker builds its own engine from the scenario (Drake diagrams do not pickle)
        # and re-touches the qualification from the task's data.
        repeat = (RepeatTask(scenario, program, args.feature, qual) if distributed
                  else repeat_runner(cmm, program, model, args.feature, qual))
    bar = None if OUT.json else ProgressBar(label="Monte Carlo")
    try:
        if distributed:
            progress("starting Dask " + (f"client of {args.scheduler}" if args.scheduler
                                         else f"local cluster of {args.workers} worker processes"))
        with open_executor(args.workers, args.scheduler) as executor:
            u = estimate_uncertainty(batch, error_model=model, measurand=measurand, method=args.method, p=args.p,
                                     trials=args.trials, n_dig=n_dig, seed=scenario.random_seed, progress=bar,
                                     keep_samples=args.output is not None, repeat=repeat, executor=executor,
                                     qualification=None if qual is None else qual.monte_carlo)
    finally:
        if bar is not None:
            bar.close()
    budget = uncertainty_budget(batch, error_model=model, measurand=measurand, trials=args.budget_trials,
                                seed=scenario.random_seed, qualification=None if qual is None else qual.monte_carlo)
    for i, name in enumerate(u.names):
        say(f"{name}: y = {u.y[i] * 1000:.6f} mm, u = {u.u[i] * 1e6:.3f} µm, {100 * u.p:.0f} % interval "
            f"[{u.interval[i, 0] * 1000:.6f}, {u.interval[i, 1] * 1000:.6f}] mm (nominal {u.nominal[i] * 1000:.6f})")
    say(f"{u.trials} trials, {'stable' if u.stable else 'NOT stable'}, method {u.method}"
        + (f" (batched; {u.settings['engine_trials']} trials re-run through the engine)"
           if u.settings.get("engine_trials") is not None else ""))
    for e in budget.entries:
        say(f"  budget: {e.label:<20} mean shift {e.mean_shift[0] * 1e6:+.3f} µm, u alone {e.u[0] * 1e6:.3f} µm, "
            f"{100 * e.share[0]:.0f} % of the variance")
    out = {"command": "uncertainty", "scenario": str(args.scenario), "feature": args.feature, **u.to_dict(),
           "budget": budget.to_dict(),
           "qualification": None if qual is None else {"pattern": qual.pattern, "tip_radius": qual.tip_radius,
                                                        "offset": qual.offset.tolist()}}
    if args.output is not None:
        guf = guf_uncertainty(batch, error_model=model, measurand=measurand, p=args.p)
        with outputs.atomic_folder(args.output, force=args.force, inputs=[args.scenario, args.program]) as tmp:
            paths = write_report(u, tmp, stem=args.feature, guf=guf, budget=budget)
        out["files"] = {k: str(args.output / Path(v).relative_to(tmp)) for k, v in paths.items()}
        say(f"report in {args.output}")
    return out


# --------------------------------------------------------------------------- studies


def add_study_ring(p: argparse.ArgumentParser) -> None:
    add_output(p, "folder for tables, figures and the summary", required=True)
    p.add_argument("--quick", action="store_true", help="2000 a-priori trials per setup instead of adaptive MC")
    p.add_argument("--seed", type=int, default=2010)
    p.add_argument("--parametric", action="store_true", help="add the FN503 parametric error tables")
    p.add_argument("--correlation", choices=("per_machine", "independent"), default="per_machine",
                   help="one smooth error realization per trial (default) or independent draws per contact "
                        "(the thesis)")
    p.add_argument("--pattern", choices=("5", "9", "25", "211"), default=None,
                   help="one qualification pattern for the main run instead of the default alternatives (5 points: "
                        "side touches on the equator or 10/15° above it)")
    p.add_argument("--start-longitude", type=float, default=None,
                   help="start longitude of --pattern in the probe frame [deg] (default 0)")
    p.add_argument("--level", type=float, default=None,
                   help="latitude of the side touches of the 5-point --pattern above the probe equator [deg] "
                        "(default 0)")
    p.add_argument("--no-sensitivity", action="store_true",
                   help="skip the qualification sensitivity table (--quick skips it too)")
    p.add_argument("--setups", type=int, nargs="+", default=None, metavar="N",
                   help="run only these setup numbers (1-20; default all)")
    p.add_argument("--model", choices=("default", "spec"), default="default",
                   help="'spec': machines sampled from the FN503's MPE_E (3 + 3L/1000) µm instead of the error "
                        "maps; the default model's counts are reported beside")
    p.add_argument("--workers", type=int, default=1,
                   help="worker processes of a local Dask cluster, one task per setup (default 1: no cluster); "
                        "the same numbers for any N")
    p.add_argument("--scheduler", help="address of a running Dask scheduler (tcp://host:8786) instead")
    p.add_argument("--method", choices=("reuse", "repeat"), default="reuse",
                   help="Monte Carlo method of the prediction, budget and sensitivity rows: reuse (the recorded "
                        "contacts perturbed, default) or repeat (batched repeat method: every trial touches the "
                        "sphere and the bore with its own machine)")


def cmd_study_ring(args) -> dict:
    from avcmm_drake.studies.ring_gauge import run_ring_gauge_study

    kw = {}
    if args.pattern is not None or args.start_longitude is not None or args.level is not None:
        kw["qualification"] = ((args.pattern or "5", args.start_longitude or 0.0, args.level or 0.0),)
    if args.setups is not None:
        bad = sorted(set(args.setups) - set(range(1, 21)))
        if bad:
            raise ValueError(f"--setups {bad[0]} is not a setup of the study; expected numbers 1-20 (thesis Table 6.1)")
        kw["setups"] = args.setups
    with outputs.atomic_folder(args.output, force=args.force) as tmp:
        summary = run_ring_gauge_study(tmp, quick=args.quick, seed=args.seed, parametric=args.parametric,
                                       correlation=args.correlation, model=args.model,
                                       workers=args.workers, scheduler=args.scheduler, method=args.method,
                                       sensitivity=not (args.quick or args.no_sensitivity), log=progress, **kw)
    say((args.output / "summary.md").read_text())
    return {"command": "study ring-gauge", "output": str(args.output), **summary}


def add_study_sphere(p: argparse.ArgumentParser) -> None:
    add_output(p, "folder for the table and the plot", required=True)
    p.add_argument("--quick", action="store_true", help="few trials (times extrapolated)")
    p.add_argument("--points", type=int, nargs="+", default=[5, 9, 13, 17, 21, 25])


def cmd_study_sphere(args) -> dict:
    from avcmm_drake.studies.sphere_timing import run_sphere_timing_study

    with outputs.atomic_folder(args.output, force=args.force) as tmp:
        rows = run_sphere_timing_study(tmp, points=tuple(args.points), quick=args.quick, log=progress)
    say((args.output / "sphere_timing.md").read_text())
    return {"command": "study sphere-timing", "output": str(args.output), "rows": rows}


def add_iso10360(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", type=Path, required=True, help="scenario YAML: machine, head, stylus, errors")
    p.add_argument("--output", type=Path, required=True, help="folder for the values, summary and data-sheet plot")
    p.add_argument("--mpe-e", required=True, metavar="MPE",
                   help="stated MPE_E the ISO way, A in µm and L in mm, e.g. '3+3L/1000' or '3+L/333.3'")
    p.add_argument("--mpe-p", type=float, default=None, metavar="UM", help="stated MPE_P for P_FTU [µm]")
    p.add_argument("--trials", type=int, default=1000, help="Monte Carlo machines (error realizations)")
    p.add_argument("--seed", type=int, default=None, help="default: the scenario's random_seed")
    p.add_argument("--no-head-test", action="store_true", help="skip the 5-orientation articulating-head test")
    p.add_argument("--mpe-e150", default=None, metavar="MPE",
                   help="stated MPE_E150 the ISO way (A in µm, L in mm); default: E150 judged against --mpe-e")
    p.add_argument("--no-e150", action="store_true", help="skip E150 (length test with a 150 mm stylus offset)")
    p.add_argument("--nominal-tip", action="store_true",
                   help="do not qualify the probe first: the nominal tip radius, no offset correction")
    p.add_argument("--workers", type=int, default=1,
                   help="worker processes of a local Dask cluster (default 1: no cluster); same numbers for any N")
    p.add_argument("--scheduler", help="address of a running Dask scheduler (tcp://host:8786) instead")
    p.add_argument("--force", action="store_true", help="replace an existing output folder")


def cmd_iso10360(args) -> dict:
    from avcmm_drake.distributed import open_executor
    from avcmm_drake.metrology.acceptance import Mpe
    from avcmm_drake.scenario import load_scenario
    from avcmm_drake.studies.iso10360 import run_iso10360

    outputs.check_output(args.output, force=args.force, inputs=[args.scenario], folder=True)
    mpe_e = Mpe.parse(args.mpe_e)
    mpe_e150 = None if args.mpe_e150 is None else Mpe.parse(args.mpe_e150)
    if args.mpe_p is not None and not (math.isfinite(args.mpe_p) and 0 < args.mpe_p < 1000):
        raise ValueError(f"--mpe-p={args.mpe_p!r} must be a positive MPE_P in µm")
    if args.trials < 2:
        raise ValueError(f"--trials={args.trials} must be at least 2")
    scenario = load_scenario(args.scenario)
    if args.workers != 1 or args.scheduler is not None:
        progress("starting Dask " + (f"client of {args.scheduler}" if args.scheduler
                                     else f"local cluster of {args.workers} worker processes"))
    with open_executor(args.workers, args.scheduler) as executor:
        result = run_iso10360(scenario, args.output, mpe_e=mpe_e,
                              mpe_p=None if args.mpe_p is None else args.mpe_p * 1e-6, trials=args.trials,
                              seed=args.seed, force=args.force, head_test=not args.no_head_test,
                              qualify=not args.nominal_tip, e150=not args.no_e150, mpe_e150=mpe_e150,
                              executor=executor, log=progress)
    say((args.output / "summary.md").read_text())
    s = result.summary
    return {"command": "iso10360", "scenario": str(args.scenario), "output": str(args.output),
            "files": result.files, "e0_pass_fraction": s["e0"]["pass_fraction"],
            "e0_max_abs_mean": s["e0"]["max_abs_mean"],
            "e150_pass_fraction": None if s["e150"] is None else s["e150"]["pass_fraction"],
            "r0": s["r0"], "p_ftu": {k: s["p_ftu"][k] for k in ("y", "u", "low", "high")}}


def add_study_variants(p: argparse.ArgumentParser) -> None:
    from avcmm_drake.scenario import CMM_TYPES

    root = Path(__file__).resolve().parents[1]
    p.add_argument("--task", type=Path, required=True, help="inspection program YAML: the task to measure")
    p.add_argument("--output", type=Path, required=True, help="folder for the table and the plot")
    p.add_argument("--scenario", type=Path, default=root / "examples" / "scenarios" / "fn503_ring_gauge.yaml",
                   help="workpieces, stylus and seed of the task (default: the FN503 ring gauge)")
    p.add_argument("--feature", default=None, help="the program's feature (default: its first)")
    p.add_argument("--mpe-e", default=None, metavar="MPE",
                   help="MPE_E of every variant, A in µm and L in mm (default: the scenario's errors.spec, else "
                        "the FN503's 3+3L/1000, thesis 5.5.4.1)")
    p.add_argument("--mpe-p", type=float, default=None, metavar="UM", help="MPE_P of every variant [µm]")
    p.add_argument("--types", nargs="+", choices=CMM_TYPES, default=list(CMM_TYPES))
    p.add_argument("--travel", type=float, nargs=3, action="append", metavar=("X", "Y", "Z"),
                   help="measure on machines generated for this travel [m] (repeatable); default: the shipped "
                        "machines (0.5 0.3 0.3)")
    p.add_argument("--trials", type=int, default=5000, help="Monte Carlo trials per variant")
    p.add_argument("--candidates", type=int, default=None, help="candidate machines screened per variant")
    p.add_argument("--force", action="store_true", help="replace an existing output folder")
    p.add_argument("--workers", type=int, default=1,
                   help="worker processes of a local Dask cluster, one task per variant (default 1: no cluster)")
    p.add_argument("--scheduler", help="address of a running Dask scheduler (tcp://host:8786) instead")


def cmd_study_variants(args) -> dict:
    from avcmm_drake.metrology.acceptance import Mpe
    from avcmm_drake.program import InspectionProgram
    from avcmm_drake.scenario import load_scenario
    from avcmm_drake.studies.variants import run_variants_study

    outputs.check_output(args.output, force=args.force, inputs=[args.scenario, args.task], folder=True)
    if args.trials < 2:
        raise ValueError(f"--trials={args.trials} must be at least 2")
    scenario = load_scenario(args.scenario)
    spec = scenario.errors.spec
    if args.mpe_e is not None or spec.is_off:
        mpe = Mpe.parse(args.mpe_e or "3+3L/1000")
        spec.mpe_e.a, spec.mpe_e.k, spec.mpe_e.b = mpe.a, mpe.k, mpe.b
    if args.mpe_p is not None:
        spec.mpe_p = args.mpe_p * 1e-6
    if args.candidates is not None:
        spec.candidates = args.candidates
    for name in ("parametric", "volumetric_map", "probe_maps"):
        setattr(scenario.errors, name, "")  # the specification describes the machine
    scenario.errors.validate()
    program = InspectionProgram.load(args.task)
    travels = [tuple(t) for t in args.travel] if args.travel else [None]
    rows = run_variants_study(program, args.output, scenario=scenario, feature=args.feature, types=args.types,
                              travels=travels, trials=args.trials, force=args.force, workers=args.workers,
                              scheduler=args.scheduler, log=progress)
    say((args.output / "variants.md").read_text())
    return {"command": "study variants", "output": str(args.output), "rows": rows}


# --------------------------------------------------------------------------- wiring

#: (name, help, add_arguments, handler) of the top-level commands.
COMMANDS = [
    ("demo", "ring gauge on the FN503 in Meshcat: run the 4-point program", add_demo, cmd_demo),
    (
        "run",
        "build a scenario's station and optionally run an inspection program",
        add_run,
        cmd_run,
    ),
    ("uncertainty", "task-specific uncertainty of a program's feature by Monte Carlo", add_uncertainty,
     cmd_uncertainty),
    ("iso10360", "virtual ISO 10360-2 (E0, R0) and 10360-5 (P_FTU, head test) acceptance test of a scenario's "
     "machine", add_iso10360, cmd_iso10360),
]
# --------------------------------------------------------------------------- ipp


def add_ipp_serve(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", type=Path, required=True, help="scenario YAML file (its `tools` are the tool list)")
    p.add_argument("--host", default="127.0.0.1", help="interface to listen on (default 127.0.0.1: this machine only)")
    p.add_argument("--port", type=int, default=1294, help="TCP port (default 1294, the I++ DME port; 0 = any free)")
    p.add_argument("--meshcat", action="store_true", help="show the machine in Meshcat (localhost) as clients drive it")
    p.add_argument("--time-scale", type=float, default=1.0,
                   help="wall seconds per simulated second of motion (1 = real time, 0 = no waiting)")
    p.add_argument("--seconds", type=float, default=None, help="stop after this long (default: until Ctrl-C)")


def cmd_ipp_serve(args) -> dict:
    from avcmm_drake.ipp import IppMachine
    from avcmm_drake.ipp.server import CallerThreadExecutor, ServerThread
    from avcmm_drake.scenario import load_scenario
    from avcmm_drake.vcmm import VirtualCmm

    scenario = load_scenario(args.scenario)
    if not 0 <= args.port <= 65535:
        raise ValueError(f"--port={args.port} must be in 0..65535")
    if not (math.isfinite(args.time_scale) and args.time_scale >= 0):
        raise ValueError(f"--time-scale={args.time_scale} must be zero or positive")
    meshcat = None
    if args.meshcat:
        from pydrake.geometry import Meshcat, MeshcatParams

        meshcat = Meshcat(MeshcatParams(host="localhost"))
        say(f"Meshcat: {meshcat.web_url()}")
    progress("building the station")
    machine = IppMachine(VirtualCmm(scenario, meshcat=meshcat), time_scale=args.time_scale)
    # the engine (and Meshcat) run on this thread; the asyncio server in a background thread
    executor = CallerThreadExecutor()
    try:
        server = ServerThread(machine, host=args.host, port=args.port, executor=executor).start()
    except OSError as e:
        raise ValueError(f"cannot listen on {args.host}:{args.port}: {e.strerror or e}") from None
    say(f"I++ DME server on {args.host}:{server.port}; tools {list(machine.tools)}; Ctrl-C to stop")
    try:
        executor.serve(args.seconds)
    except KeyboardInterrupt:
        pass
    finally:
        server.stop()
    return {"command": "ipp serve", "host": args.host, "port": server.port, "connections": server.server.log}


def add_ipp_run(p: argparse.ArgumentParser) -> None:
    p.add_argument("commands", type=Path, help="command file in the NIST I++ test suite's .prg layout")
    p.add_argument("--host", default="127.0.0.1", help="server (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=1294, help="server port (default 1294)")
    add_output(p, "write the responses here in the suite's .res layout (default: standard output)",
               flag=("-o", "--output"))
    p.add_argument("--timeout", type=float, default=600.0, help="seconds to wait for any one response line")


def cmd_ipp_run(args) -> dict:
    from avcmm_drake.ipp import IppClient, IppClientError, format_res, parse_prg, parse_response, run_commands

    if not args.commands.is_file():
        raise FileNotFoundError(f"command file {args.commands} does not exist")
    if args.output is not None:
        outputs.check_output(args.output, force=args.force, inputs=[args.commands])
    try:
        commands = parse_prg(args.commands.read_text(encoding="ascii", errors="replace"))
    except ValueError as e:
        raise ValueError(f"{args.commands}: {e}") from None
    try:
        with IppClient(args.host, args.port, timeout=args.timeout) as client:
            lines = run_commands(client, commands)
    except (IppClientError, OSError) as e:
        raise ValueError(f"I++ server {args.host}:{args.port}: {e}") from None
    errors = [r for r in map(parse_response, lines) if r.kind == "!"]
    if args.output is not None:
        with outputs.atomic_file(args.output, force=args.force, inputs=[args.commands]) as tmp:
            tmp.write_bytes(format_res(lines).encode("ascii"))
    else:
        for line in lines:
            say(line)
    say(f"{len(commands)} commands, {len(lines)} response lines, {len(errors)} errors"
        + (f"; written to {args.output}" if args.output is not None else ""))
    return {"command": "ipp run", "commands": len(commands), "responses": lines if args.output is None else len(lines),
            "errors": [{"tag": r.tag, "code": r.code, "severity": r.severity} for r in errors],
            **({"output": str(args.output)} if args.output is not None else {})}


#: The ``avcmm ipp ...`` group.
IPP_COMMANDS = [
    ("serve", "serve the virtual CMM to I++ DME clients", add_ipp_serve, cmd_ipp_serve),
    ("run", "send an I++ command file (.prg) to a server and write its responses (.res)", add_ipp_run, cmd_ipp_run),
]
#: The ``avcmm dmis ...`` group.
DMIS_COMMANDS = [
    ("run", "run a DMIS program on the virtual CMM", add_dmis_run, cmd_dmis_run),
    ("export", "write an inspection program (YAML) as DMIS", add_dmis_export, cmd_dmis_export),
    ("compare", "compare a DMIS output file with an expected one, feature by feature", add_dmis_compare,
     cmd_dmis_compare),
]
#: The ``avcmm study ...`` group.
STUDY_COMMANDS = [
    ("ring-gauge", "thesis chapter 6: 20 ring-gauge setups, adaptive MC, plausibility tables and figures",
     add_study_ring, cmd_study_ring),
    ("sphere-timing", "thesis 5.6: run time of the reuse and repeat methods against the number of points",
     add_study_sphere, cmd_study_sphere),
    ("variants", "one task on the five CMM types (and generated sizes) with the same specification: U per variant",
     add_study_variants, cmd_study_variants),
]


def _add(sub, name, help_, add_args, handler) -> None:
    p = sub.add_parser(name, help=help_, description=help_)
    add_args(p)
    p.add_argument("--json", action="store_true", help="print one JSON object (SI units) on stdout")
    p.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                   help="show the traceback of an error")  # fmt: skip
    p.set_defaults(handler=handler)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``avcmm`` with every subcommand."""
    from avcmm_drake import __version__

    parser = argparse.ArgumentParser(
        prog="avcmm", description="avcmm-drake: the advanced virtual CMM"
    )
    parser.add_argument("--version", action="version", version=f"avcmm {__version__}")
    parser.add_argument("--debug", action="store_true", help="show the traceback of an error")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for entry in COMMANDS:
        _add(sub, *entry)
    dmis = sub.add_parser(
        "dmis",
        help="DMIS part programs: run, export",
        description="DMIS part programs: run, export",
    )
    dsub = dmis.add_subparsers(dest="dmis_command", required=True, metavar="COMMAND")
    for entry in DMIS_COMMANDS:
        _add(dsub, *entry)
    ipp = sub.add_parser("ipp", help="I++ DME: serve the virtual CMM, run command files",
                         description="I++ DME: serve the virtual CMM, run command files")
    isub = ipp.add_subparsers(dest="ipp_command", required=True, metavar="COMMAND")
    for entry in IPP_COMMANDS:
        _add(isub, *entry)
    study = sub.add_parser("study", help="scripted validation studies", description="scripted validation studies")
    ssub = study.add_subparsers(dest="study_command", required=True, metavar="STUDY")
    for entry in STUDY_COMMANDS:
        _add(ssub, *entry)
    return parser


def _emit(result) -> None:
    if OUT.json and result is not None:
        print(json.dumps(result, indent=2), flush=True)


def describe_error(e: BaseException) -> tuple[int, str]:
    """Exit status and one-line message for an exception that ends a command.

    A user's mistake (``ValueError``, ``TypeError``, ``OSError``: bad arguments, input or
    output files) gives 2 and its message; a crash or probe miss (also as the cause of
    another error) gives 1, "measurement failed"; anything else is an internal error: 1,
    its type and message and a hint to rerun with ``--debug``.

    Examples
    --------
    >>> describe_error(ValueError("scenario file s.yaml: cmm.type='x' is unknown"))
    (2, "scenario file s.yaml: cmm.type='x' is unknown")
    >>> describe_error(IsADirectoryError(21, "Is a directory", "out"))
    (2, 'out: Is a directory')
    """
    from avcmm_drake.exceptions import CrashError, ProbeMissError

    notes = "".join(f"; {n}" for n in getattr(e, "__notes__", ()))
    if isinstance(e, (CrashError, ProbeMissError)) or isinstance(e.__cause__, (CrashError, ProbeMissError)):
        return 1, f"measurement failed: {e}{notes}"
    if isinstance(e, OSError):
        if e.filename is not None and e.strerror:
            return 2, f"{e.filename}: {e.strerror}{notes}"
        return 2, f"{e}{notes}"
    if isinstance(e, (ValueError, TypeError)):
        return 2, f"{e}{notes}"
    first = str(e).strip().splitlines()[0] if str(e).strip() else ""
    return 1, f"internal error: {type(e).__name__}: {first}{notes} (rerun with --debug for the traceback)"


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``avcmm`` console script; returns the exit status.

    Every error becomes one line on standard error (:func:`describe_error`), the
    traceback only with ``--debug``; Ctrl-C ends any command with ``avcmm:
    interrupted`` and status 130.
    """
    argv = sys.argv[1:] if argv is None else list(map(str, argv))
    debug = "--debug" in argv
    try:
        args = build_parser().parse_args(argv)
        OUT.json = bool(args.json)
        result = args.handler(args)
        _emit(result)
        return 0
    except KeyboardInterrupt:
        print("avcmm: interrupted", file=sys.stderr, flush=True)
        return 130
    except Exception as e:  # noqa: BLE001 - the one place that turns errors into messages
        if debug:
            traceback.print_exc()
        status, message = describe_error(e)
        print(f"avcmm: {message}", file=sys.stderr, flush=True)
        return status


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
