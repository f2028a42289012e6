"""docs/output.md's contract: results on stdout, every other line on stderr with the tool's
prefix; a controller's fault whole and the same lines after it direct, over mem and over udp;
a timed-out flight said so and not judged (exit 3); states that do not contradict; figures
to their precision."""
import json

import pytest

from xquad_hil.cli import main
from xquad_hil.fly import rounded, states_text
from xquad_hil.record.metrics import FIGURES, PRECISION

BAD = '''from xquad_hil.control.api import Command, Controller


class Bad(Controller):
    observes = "truth"

    def update(self, inp):
        if inp.t_s > 0.2:
            raise RuntimeError("boom after 0.2 s, a text longer than a STATUSTEXT's fifty bytes")
        return Command([0.3] * 4)
'''
SCENARIO = '''name = "fault"
duration_s = 0.6
controller = "none"
self_level = true

[[step]]
t_s = 0.0
gesture = "arm"

[expect]
crashed = false
max_altitude_m = { min = 1.0 }
'''
LINK_LINES = ("  simulated ", "  link: ", "  logs: ", "  event 0.00 handshake: ")   # what a link changes


def _prefixed(err: str) -> list[str]:
    """stderr lines without the tool's prefix, a controller's traceback below its error excepted."""
    out, in_tb = [], False
    for ln in err.splitlines():
        if ln.startswith("xquad-hil"):
            in_tb = False
        elif ln == "Traceback (most recent call last):" or in_tb:
            in_tb = True
        else:
            out.append(ln)
    return out


def _fly_fault(tmp_path, capfd, link: str) -> tuple[list[str], str]:
    """(stdout lines but those a link changes, stderr) of the faulty controller's flight."""
    code = main(["fly", "--controller", f"{tmp_path / 'bad.py'}:Bad", "--scenario", str(tmp_path / "fault.toml"),
                 "--link", link, "--no-rerun", "--quiet", "--log-dir", str(tmp_path / "logs")])
    out, err = capfd.readouterr()
    assert code == 1 and _prefixed(err) == [], err
    return [ln.replace(f", {link}, ", ", LINK, ") for ln in out.splitlines() if not ln.startswith(LINK_LINES)], err


def test_a_controller_fault_gives_the_same_lines_on_every_link(tmp_path, capfd):
    (tmp_path / "bad.py").write_text(BAD)
    (tmp_path / "fault.toml").write_text(SCENARIO)
    lines, err = _fly_fault(tmp_path, capfd, "direct")
    assert err.startswith(f"xquad-hil: error: controller {tmp_path / 'bad.py'}:9: RuntimeError: boom after 0.2 s")
    assert "Traceback (most recent call last):" in err
    assert err.splitlines()[-1] == "xquad-hil: missed: max_altitude_m: expected max_altitude_m >= 1, got 0"
    assert "  event 0.20 controller: controller fault: controller " \
           f"{tmp_path / 'bad.py'}:9: RuntimeError: boom after 0.2 s, a text longer than a STATUSTEXT's " \
           "fifty bytes" in lines                                   # whole, 50 bytes and more
    assert "  event 0.20 disarm: controller disarmed at t=0.20 s" in lines
    assert _fly_fault(tmp_path, capfd, "mem") == (lines, err)
    assert _fly_fault(tmp_path, capfd, "udp") == (lines, err)     # the controller in its own process


def test_a_timed_out_flight_says_so_and_is_not_judged(tmp_path, capsys):
    code = main(["fly", "--link", "direct", "--timeout", "0.05", "--no-rerun", "--json"])
    out, err = capsys.readouterr()
    s = json.loads(out)
    assert code == 3 and s["verdict"] == "timed out" and s["met"] is False and s["interrupted"] == "FlightTimeout"
    assert err == f"xquad-hil: {s['stop_reason']}; logs closed; the flight so far, not judged:\n"
    assert s["stop_reason"].startswith("timed out: wall limit 0.05 s passed at t=")
    assert "missed" not in err
    figures = {k: s[k] for k in FIGURES}                               # to their precision
    assert figures == rounded(figures) and any(isinstance(v, float) for v in figures.values())
    from xquad_hil.fly import summary_text
    text = summary_text({**s, "final_truth": None})
    assert "  not judged (timed out): 5 expectations" in text and "MISSED" not in text and " met " not in text


def test_the_states_never_contradict():
    for crashed in (False, True):
        for landed in (False, True):
            for armed in (False, True):
                words = states_text(crashed, landed, armed)
                assert ("CRASHED" in words) == crashed
                assert not (crashed and "landed" in words)          # a wreck is not landed
                assert ("armed" in words.replace("disarmed", "")) == armed


def test_figures_are_rounded_to_their_precision():
    raw = {"settling_s": 0.6950000000001904, "max_tilt_deg": 10.02415079527654, "crashed": False,
           "energy_j": 734.4444, "pos_settling_s": None}
    assert rounded(raw) == {"settling_s": 0.695, "max_tilt_deg": 10.02, "crashed": False, "energy_j": 734.4,
                            "pos_settling_s": None}
    assert set(PRECISION) <= set(FIGURES)
