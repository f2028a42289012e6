"""JUnit XML reports of a flight, for CI systems (GitHub Actions, GitLab, Jenkins, ...).

One <testsuite> per flight, one <testcase> per expectation ("max_tilt_deg <= 15"; a flight
without expectations gets one, "flight completed"). A missed expectation is a <failure>; a
flight that did not finish (--timeout, Ctrl-C, SIGTERM, no controller answering) turns every
test case into an <error>. Each test case's <system-out> holds the flight's summary and its
log paths, as `fly` prints them. Attributes are those the common JUnit schema requires:
testsuite name, tests, failures, errors, skipped, time, timestamp, hostname, id, package;
testcase name, classname, time; failure and error message, type. Time: the flight's wall
time (s), shared evenly among its test cases. Written atomically.
"""
from __future__ import annotations

import socket
import time
import xml.etree.ElementTree as ET
from pathlib import Path

from ..errors import UserError
from ..runs import ensure_dir, write_atomic


def check_target(path: Path) -> None:
    """Before flying: the report's folder, created if need be, is writable (else one line, exit 2)."""
    path = Path(path)
    if path.is_dir():
        raise UserError(f"--junit {path}: is a directory")
    ensure_dir(path.parent, f"--junit {path}:")


def _suite(root: ET.Element, scenario: str, wall_s: float, props: dict) -> ET.Element:
    suite = ET.SubElement(root, "testsuite", name=f"xquad-hil fly {scenario}", package="xquad-hil", id="0",
                          hostname=socket.gethostname() or "localhost",
                          timestamp=time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime(time.time() - wall_s)),
                          time=f"{wall_s:.3f}")
    p = ET.SubElement(suite, "properties")
    for k, v in props.items():
        ET.SubElement(p, "property", name=k, value="" if v is None else str(v))
    return suite


def _case(suite, scenario: str, name: str, t_s: float, out: str, failure=None, error=None) -> None:
    c = ET.SubElement(suite, "testcase", name=name, classname=f"xquad-hil.{scenario}", time=f"{t_s:.3f}")
    if failure is not None:
        ET.SubElement(c, "failure", message=failure, type="ExpectationMissed").text = failure
    if error is not None:
        ET.SubElement(c, "error", message=error, type="FlightStopped").text = error
    ET.SubElement(c, "system-out").text = out


def _finish(path: Path, root: ET.Element, suite: ET.Element, errors: str = "") -> None:
    cases = suite.findall("testcase")
    suite.set("tests", str(len(cases)))
    suite.set("failures", str(sum(c.find("failure") is not None for c in cases)))
    suite.set("errors", str(sum(c.find("error") is not None for c in cases)))
    suite.set("skipped", "0")
    for k in ("tests", "failures", "errors", "time"):
        root.set(k, suite.get(k))
    ET.SubElement(suite, "system-out").text = ""
    ET.SubElement(suite, "system-err").text = errors
    ET.indent(root)
    write_atomic(path, ET.tostring(root, encoding="utf-8", xml_declaration=True) + b"\n")


def write_report(path: Path, s: dict, out: str) -> None:
    """The report of a flown flight: fly's summary `s`, and `out`, its text as fly prints it."""
    root = ET.Element("testsuites", name="xquad-hil")
    sc = s["scenario"]
    suite = _suite(root, sc, s["wall_s"], {k: s[k] for k in ("scenario", "controller", "link", "seed", "mode",
                                                             "run", "tlog", "rrd")})
    stop = s["stop_reason"]
    verdicts = s["expectations"] or [{"limit": "flight completed", "met": True, "line": ""}]
    for v in verdicts:
        _case(suite, sc, v["limit"], s["wall_s"] / len(verdicts), out,
              failure=None if v["met"] or stop else v["line"], error=stop)
    _finish(path, root, suite, "\n".join(v["line"] for v in verdicts if not v["met"]))


def write_error(path: Path, scenario: str, message: str) -> None:
    """The report of a flight that never started flying (no controller answered)."""
    root = ET.Element("testsuites", name="xquad-hil")
    suite = _suite(root, scenario, 0.0, {"scenario": scenario})
    _case(suite, scenario, "flight completed", 0.0, "", error=message)
    _finish(path, root, suite, message)
