"""The ``avcmm`` command, every subcommand in a subprocess on tiny settings."""

import json
import subprocess
import sys
from pathlib import Path

import pytest
from _numeric_text import assert_numerically_equal
from conftest import default_sigint

from avcmm_drake.studies.ring_gauge_setups import RING_BORE, ring_program, ring_scenario

ROOT = Path(__file__).resolve().parents[1]
RING_YAML = ROOT / "examples" / "scenarios" / "fn503_ring_gauge.yaml"  # = ring set-up 1
PART_YAML = ROOT / "examples" / "scenarios" / "prismatic_part.yaml"
PART_DMI = ROOT / "examples" / "dmis" / "prismatic_part.dmi"
NM = 1e-9  # errors off: exact contacts and fits (errors off, the nominal feature is found to 1 nm)


def avcmm(*args, check=True):
    r = subprocess.run(
        [sys.executable, "-m", "avcmm_drake.cli", *map(str, args)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    if check and r.returncode != 0:
        raise AssertionError(f"avcmm {' '.join(map(str, args))} exited {r.returncode}:\n{r.stderr}")
    return r


@pytest.mark.parametrize(
    "args, words",
    [
        ((), ("demo", "run", "dmis", "uncertainty", "study")),
        (("demo",), ("--no-wait", "--setup", "--json")),
        (("run",), ("scenario", "--program", "--json")),
        (("dmis",), ("run", "export")),
        (("dmis", "run"), ("--scenario", "--output", "--json")),
        (("dmis", "export"), ("--output", "--json")),
    ],
)
def test_help(args, words):
    r = avcmm(*args, "--help")
    assert r.stdout.startswith("usage: avcmm")
    for w in words:
        assert w in r.stdout


@pytest.fixture(scope="module")
def demo_run():
    """One `avcmm demo --no-wait --json` shared by the demo tests (its measurement and Monte Carlo take a while);
    the human text is checked on the run of test_demo_waits_until_ctrl_c."""
    r = avcmm("demo", "--no-wait", "--json")
    return json.loads(r.stdout), r.stderr


def test_demo_no_wait_prints_the_diameter_and_the_url(demo_run):
    out, err = demo_run
    assert out["meshcat_url"].startswith("http://")
    assert abs(out["diameter_m"] - RING_BORE) <= NM and out["points"] == 4
    assert "avcmm: running" in err  # progress on stderr


def test_run_scenario_and_program(tmp_path):
    out = json.loads(avcmm("run", RING_YAML, "--json").stdout)
    assert out["cmm_type"] == "moving_bridge" and out["parts"] == ["ring_gauge", "reference_sphere"]
    assert "program" not in out
    prog = ring_program(ring_scenario(1)).save(tmp_path / "ring.yaml")
    out = json.loads(avcmm("run", RING_YAML, "--program", prog, "--json").stdout)
    assert out["points"] == 4
    assert abs(out["features"]["bore"]["diameter_m"] - RING_BORE) <= NM


def test_dmis_export_then_run(tmp_path):
    prog = ring_program(ring_scenario(1)).save(tmp_path / "ring.yaml")
    dmi = tmp_path / "ring.dmi"
    out = json.loads(avcmm("dmis", "export", prog, "-o", dmi, "--json").stdout)
    assert out["output"] == str(dmi)
    # numbers, not text: the hits' normals come from cos/sin (a few ulp from CPU to CPU)
    assert_numerically_equal(dmi.read_text(), (ROOT / "examples" / "dmis" / "ring_gauge.dmi").read_text(),
                             floor=1e-12)  # fmt: skip
    assert avcmm("dmis", "export", prog).stdout == dmi.read_text()
    dmo = tmp_path / "ring.dmo"
    out = json.loads(
        avcmm("dmis", "run", dmi, "--scenario", RING_YAML, "--output", dmo, "--json").stdout
    )
    assert abs(out["features"]["bore"]["diameter_m"] - RING_BORE) <= NM
    assert dmo.read_text().startswith("DMISMN/'ring gauge 4 points")


def test_dmis_run_prismatic_part_json_and_text():
    r = avcmm("dmis", "run", PART_DMI, "--scenario", PART_YAML, "--json")
    out = json.loads(r.stdout)
    assert len(out["tolerances"]) == 12 and all(t["in_tolerance"] for t in out["tolerances"])
    assert abs(out["features"]["CYL_BOSS"]["diameter_m"] - 0.024) <= NM
    assert out["dmis_output"].count("INTOL") == 12
    assert "line 145/145" in r.stderr  # progress reached the last line


def test_bad_dmis_gives_the_line_and_status_2(tmp_path):
    bad = tmp_path / "bad.dmi"
    bad.write_text("DMISMN/'bad',05.2\nUNITS/MM,ANGDEC\nWIBBLE/1\nENDFIL\n")
    r = avcmm("dmis", "run", bad, "--scenario", RING_YAML, check=False)
    assert r.returncode == 2
    assert "DMIS line 3: 'WIBBLE/1': unknown or unsupported DMIS statement WIBBLE" in r.stderr
    r = avcmm("dmis", "run", tmp_path / "missing.dmi", "--scenario", RING_YAML, check=False)
    assert r.returncode == 2 and "does not exist" in r.stderr


def test_crash_in_a_dmis_program_gives_status_1(tmp_path):
    text = (ROOT / "examples" / "dmis" / "ring_gauge.dmi").read_text()
    crash = tmp_path / "crash.dmi"
    crash.write_text(
        text.replace("GOTO/250,150,14.5\n", "GOTO/250,150,14.5\nGOTO/280,150,14.5\n", 1)
    )
    r = avcmm("dmis", "run", crash, "--scenario", RING_YAML, check=False)
    assert r.returncode == 1
    assert "measurement failed: DMIS line 11: 'GOTO/280,150,14.5': CrashError" in r.stderr


def test_demo_waits_until_ctrl_c():
    import signal

    p = subprocess.Popen(
        [sys.executable, "-m", "avcmm_drake.cli", "demo"],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=default_sigint,  # Ctrl-C as at a terminal, also when the suite runs in the background
    )
    try:
        lines = []
        for line in p.stdout:
            lines.append(line)
            if "Ctrl-C to quit" in line:
                break
        text = "".join(lines)
        assert "Meshcat: http://" in text and "fitted bore diameter 38.137350 mm" in text, text
        assert p.poll() is None  # still running, waiting
        p.send_signal(signal.SIGINT)
        assert p.wait(timeout=30) == 130  # Ctrl-C ends every command the same way
        err = p.stderr.read()
        assert err.rstrip().splitlines()[-1] == "avcmm: interrupted" and "Traceback" not in err
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()


def test_demo_reports_the_uncertainty(demo_run):
    out, _ = demo_run
    (d,) = out["uncertainty"]["measurands"]
    assert d["name"] == "diameter" and 0.8 < d["human"]["u_um"] < 1.5  # 0.9 µm random error dominates
    assert out["uncertainty"]["stable"] and out["uncertainty"]["trials"] >= 20_000


def test_uncertainty_command_writes_a_report(tmp_path):
    program = ROOT / "examples" / "programs" / "fn503_ring_gauge.yaml"
    r = avcmm("uncertainty", RING_YAML, "--program", program, "--feature", "bore", "--errors", "fn503",
              "--trials", "3000", "--output", tmp_path, "--json")
    out = json.loads(r.stdout)
    names = [m["name"] for m in out["measurands"]]
    assert names == ["diameter", "center_x", "center_y", "center_z"] and out["trials"] == 3000
    assert abs(out["measurands"][0]["nominal"] - RING_BORE) <= NM
    for key in ("json", "samples", "diameter", "budget_md", "budget_png"):
        assert Path(out["files"][key]).stat().st_size > 100
    # an unknown --feature: tests/test_cli_errors.py ("unknown feature"), in-process


def test_uncertainty_repeat_method_and_without_errors():
    program = ROOT / "examples" / "programs" / "fn503_ring_gauge.yaml"
    out = json.loads(avcmm("uncertainty", RING_YAML, "--program", program, "--feature", "bore", "--method",
                           "repeat", "--errors", "fn503", "--trials", "12", "--json").stdout)
    assert out["method"] == "repeat" and out["trials"] == 12
    off = json.loads(avcmm("uncertainty", RING_YAML, "--program", program, "--feature", "bore", "--trials", "100",
                           "--json").stdout)
    # errors off: only the qualification sphere's calibration, u(D) = 0.25 µm, is left (first order: u = u(D);
    # 100 trials estimate it within 5 / sqrt(200) = 35 %)
    d = off["measurands"][0]
    assert abs(d["u"] - 0.25e-6) < 0.35 * 0.25e-6 and abs(d["y"] - RING_BORE) <= 5 * 0.25e-6 / 10
    assert [c["label"] for c in off["budget"]["measurands"][0]["contributors"]] == ["qualification sphere"]


def test_study_commands(tmp_path):
    # the command's wiring on two setups; all 20 (the pinned headline) run in tests/studies/test_ring_gauge_study.py
    r = avcmm("study", "ring-gauge", "--output", tmp_path / "ring", "--quick", "--correlation", "independent",
              "--setups", "1", "16", "--method", "repeat", "--json")
    out = json.loads(r.stdout)
    assert out["ours"]["setups"] == 2 and (tmp_path / "ring" / "table_6_6.md").exists()
    assert out["settings"]["errors"]["correlation"] == "independent"
    assert out["settings"]["method"] == "repeat" and [s["engine_trials"] for s in out["setups"]] == [0, 0]
    assert "independent errors" in (tmp_path / "ring" / "summary.md").read_text()
    r = avcmm("study", "sphere-timing", "--output", tmp_path / "sphere", "--quick", "--points", "5", "--json")
    assert json.loads(r.stdout)["rows"][0]["points"] == 5
