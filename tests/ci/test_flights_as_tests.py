"""Flights as CI tests, through the front door: `xquad-hil fly` in its own process, its exit
codes (0 met, 1 missed, 2 bad input, 3 timeout, 143 SIGTERM, 130 Ctrl-C) from real flights,
its JUnit report read back with the standard library's XML parser, and a crash that ends
the flight."""
import json
import os
import signal
import subprocess
import sys
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from xquad_hil.ci.expect import check, combine, parse
from xquad_hil.cli import main
from xquad_hil.config import data_path
from xquad_hil.errors import UserError
from xquad_hil.flightspec import FlightSpec
from xquad_hil.fly import fly
from xquad_hil.record.recording import read_series
from xquad_hil.record.metrics import FIGURES

ENV = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[2]))
FLY = [sys.executable, "-m", "xquad_hil", "fly", "--link", "mem"]


def _fly(tmp_path, *args, timeout=60):
    return subprocess.run(FLY + ["--log-dir", str(tmp_path / "logs"), *args], env=ENV, capture_output=True,
                          text=True, timeout=timeout)


def _junit(path: Path) -> tuple[ET.Element, list[ET.Element]]:
    """The report, checked against what the common JUnit schema requires."""
    root = ET.parse(path).getroot()
    assert root.tag == "testsuites"
    suite, = root.findall("testsuite")
    for a in ("name", "tests", "failures", "errors", "time", "timestamp", "hostname", "id", "package"):
        assert suite.get(a), a
    assert time.strptime(suite.get("timestamp"), "%Y-%m-%dT%H:%M:%S")     # ISO 8601, no time zone
    assert suite.find("properties") is not None and suite.find("system-out") is not None \
        and suite.find("system-err") is not None
    cases = suite.findall("testcase")
    for c in cases:
        for a in ("name", "classname", "time"):
            assert c.get(a), a
        float(c.get("time"))
        for bad in c.findall("failure") + c.findall("error"):
            assert bad.get("message") and bad.get("type")
    assert int(suite.get("tests")) == len(cases)
    assert int(suite.get("failures")) == sum(c.find("failure") is not None for c in cases)
    assert int(suite.get("errors")) == sum(c.find("error") is not None for c in cases)
    return suite, cases


def test_met_exits_0_with_a_junit_case_per_expectation_and_the_crash_ends_the_flight(tmp_path):
    """open-loop expects the crash it demonstrates. After the crash the wreck stays where it
    fell: no lift-off event, no motion, though the rotors are still commanded."""
    p = _fly(tmp_path, "--scenario", "open-loop", "--json", "--junit", str(tmp_path / "new" / "r.xml"))
    assert p.returncode == 0, p.stderr
    s = json.loads(p.stdout)
    assert s["met"] and [(v["limit"], v["met"], v["source"]) for v in s["expectations"]] == [
        ("crashed = true", True, "scenario"), ("max_tilt_deg >= 45", True, "scenario")]
    suite, cases = _junit(tmp_path / "new" / "r.xml")                  # its folder made, like --log-dir
    assert [c.get("name") for c in cases] == ["crashed = true", "max_tilt_deg >= 45"]
    assert suite.get("failures") == "0" and suite.get("errors") == "0"
    out = cases[0].find("system-out").text
    assert "max tilt 91.6 deg" in out and s["tlog"] in out and s["rrd"] in out
    kinds = [e.split()[1] for e in s["events"]]
    assert kinds[-1] == "crash:" and kinds.count("liftoff:") == 1            # the take-off only
    t_crash = float(s["events"][-1].split()[0])
    t, pos = read_series(s["rrd"], "plots/pos_ned_m")
    after = pos[t > t_crash + 0.01]
    assert len(after) > 200 and np.all(after == after[0]) and after[0, 2] == 0.0
    assert s["final_truth"]["rotor_speed_rad_s"] == [0.0] * 4 and s["armed_at_end"]


def test_a_scenario_may_ask_to_fly_on_after_a_crash(tmp_path):
    text = data_path("scenarios", "open-loop").read_text()
    p = tmp_path / "on.toml"
    p.write_text(text.replace('self_level = false', 'self_level = false\nafter_crash = "continue"'))
    s = fly(FlightSpec.of(str(p), link="mem", log_dir=None, recorder=False))
    kinds = [e.split()[1] for e in s["events"]]
    assert kinds.index("crash:") < len(kinds) - 1 and kinds[kinds.index("crash:") + 1] == "liftoff:"
    assert s["final_truth"].pos_ned_m[2] < 0                                  # back in the air


def test_missed_exits_1_one_line_per_miss_and_the_command_line_replaces_the_scenarios_limit(tmp_path):
    p = _fly(tmp_path, "--scenario", "open-loop", "--no-rerun", "--json", "--expect", "max_tilt_deg<15",
             "--expect", "crashed=false", "--expect", "energy_j>1", "--junit", str(tmp_path / "r.xml"))
    assert p.returncode == 1, p.stderr
    assert p.stderr.splitlines() == ["xquad-hil: missed: max_tilt_deg: expected max_tilt_deg < 15, got 91.62",
                                     "xquad-hil: missed: crashed: expected crashed = false, got true"]
    s = json.loads(p.stdout)
    assert not s["met"] and [(v["limit"], v["met"], v["source"]) for v in s["expectations"]] == [
        ("max_tilt_deg < 15", False, "--expect"), ("crashed = false", False, "--expect"),
        ("energy_j > 1", True, "--expect")]
    suite, cases = _junit(tmp_path / "r.xml")
    assert suite.get("failures") == "2" and suite.get("tests") == "3"
    assert cases[0].find("failure").get("message") == "max_tilt_deg: expected max_tilt_deg < 15, got 91.62"
    assert cases[2].find("failure") is None


@pytest.mark.parametrize("args, names", [
    (["--expect", "max_tilt<15"], ["max_tilt", "max_tilt_deg"]),                 # unknown, and what there is
    (["--expect", "max_tilt_deg<<15"], ["max_tilt_deg<<15", "'<15' is not a number"]),  # malformed
    (["--expect", "max tilt"], ["FIGURE<OP>VALUE"]),
    (["--expect", "max_tilt_deg<fifteen"], ["fifteen"]),
    (["--expect", "crashed<true"], ["true and false go with '='"]),
    (["--junit", "FILE/r.xml"], ["--junit", "FILE/r.xml", "cannot create the directory"]),
    (["--scenario", "BAD"], ["BAD.toml", "expect.max_tilt", "no figure"]),
])
def test_bad_input_exits_2_with_one_line(tmp_path, capsys, args, names):
    bad = tmp_path / "BAD.toml"
    bad.write_text(data_path("scenarios", "open-loop").read_text().replace("max_tilt_deg", "max_tilt"))
    (tmp_path / "FILE").write_text("a file, not a folder")
    args = [str(bad) if a == "BAD" else a.replace("FILE", str(tmp_path / "FILE")) for a in args]
    assert main(["fly", "--link", "mem", "--log-dir", str(tmp_path / "logs"), *args]) == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and all(n in err for n in names), err
    assert not (tmp_path / "logs").exists()                                   # nothing flew


def test_timeout_exits_3_and_reports_errors(tmp_path):
    p = _fly(tmp_path, "--scenario", "hover", "--timeout", "0.2", "--junit", str(tmp_path / "r.xml"))
    assert p.returncode == 3, p.stderr
    assert p.stderr.startswith("xquad-hil: timed out: wall limit 0.2 s passed at t=")
    suite, cases = _junit(tmp_path / "r.xml")
    assert suite.get("errors") == str(len(cases)) == "5" and suite.get("failures") == "0"
    assert cases[0].find("error").get("message").startswith("timed out: wall limit 0.2 s")


@pytest.mark.parametrize("sig, code, why", [(signal.SIGTERM, 143, "stopped by SIGTERM"),
                                             (signal.SIGINT, 130, "stopped by Ctrl-C")])
def test_signals_exit_143_and_130_with_the_report_written(tmp_path, sig, code, why):
    logs = tmp_path / "logs"
    p = subprocess.Popen(FLY + ["--log-dir", str(logs), "--speed", "1", "--no-rerun", "--junit",
                                str(tmp_path / "r.xml")], env=ENV, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)
    try:
        t0 = time.monotonic()
        while time.monotonic() - t0 < 30:          # flying once the tlog grows
            tl = list(logs.glob("*.tlog")) if logs.exists() else []
            if tl and tl[0].stat().st_size > 5000:
                break
            time.sleep(0.05)
        p.send_signal(sig)
        _, err = p.communicate(timeout=30)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == code, err
    assert err.startswith(f"xquad-hil: {why}")
    suite, cases = _junit(tmp_path / "r.xml")
    assert suite.get("errors") == str(len(cases)) and cases[0].find("error").get("message") == why


def test_expectations_parse_combine_and_judge():
    e = parse("settling_s <= 3", FIGURES)
    assert e.text == "settling_s <= 3" and e.source == "--expect"
    both = combine([e, parse("crashed=false", FIGURES)], [parse("settling_s>0.1", FIGURES),
                                                         parse("settling_s<2", FIGURES)])
    assert [x.text for x in both] == ["crashed = false", "settling_s > 0.1 and settling_s < 2"]
    v = check(both, {"crashed": False, "settling_s": 2.0})
    assert [x.met for x in v] == [True, False] and v[1].line.endswith("got 2")
    assert [x.met for x in check(both, {"crashed": 0, "settling_s": 1.0})] == [True, True]
    assert [x.met for x in check(both, {"crashed": "1", "settling_s": float("nan")})] == [False, False]
    assert check(both, {"settling_s": ""})[1].line.endswith("got no value")
    with pytest.raises(UserError, match="no figure 'tilt'"):
        parse("tilt<3", FIGURES)
