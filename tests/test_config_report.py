"""The strict TOML reader names every missing and every unknown key of a file at once, a
misspelt key with its near miss, in one line (exit 2 from the command line): scenarios,
airframes, profiles, sweep specs and controller parameters alike."""
import re

import pytest

from xquad_hil.config import ConfigError, data_path
from xquad_hil.control.examples.pid import Pid
from xquad_hil.control.params import load_file
from xquad_hil.hil.profiles import load_profile
from xquad_hil.pilot import load_scenario
from xquad_hil.sim.airframe import load_airframe
from xquad_hil.sweep.spec import load_spec


def _problems(e: pytest.ExceptionInfo) -> list[str]:
    """The problems of a one-line ConfigError, after the file's name."""
    text = str(e.value)
    assert "\n" not in text
    body = text.split(": ", 1)[1]
    return re.sub(r"^\d+ problems: ", "", body).split("; ")


def test_a_minimal_scenario_gets_every_problem_at_once_and_the_typo_named(tmp_path):
    f = tmp_path / "mini.toml"
    f.write_text('name = "mini"\nduration_s = 2.0\nself_levl = true\n')
    with pytest.raises(ConfigError) as e:
        load_scenario(f)
    assert str(e.value).startswith(f"{f}: 3 problems: ")
    assert sorted(_problems(e)) == ["controller: missing key",
                                    "self_levl: unknown key (did you mean self_level?)",
                                    "step: missing key"]


def test_a_scenario_s_problems_in_its_tables_are_named_with_their_place(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text('name = "s"\nduration_s = 2.0\ncontroller = "kk3"\nself_level = true\n'
                 '[[step]]\nt_s = 0.0\ngestur = "arm"\n[[step]]\nthrottle = 2.0\n')
    with pytest.raises(ConfigError) as e:
        load_scenario(f)
    assert sorted(_problems(e)) == sorted([
        "step[0].gestur: unknown key (did you mean step[0].gesture?)", "step[1].t_s: missing key",
        "step[1].throttle: must be <= 1.0, got 2.0",
        "controller: must be one of kk2, none, pid, lqr, se3 or FILE.py:Class, got 'kk3'"])


def test_an_airframe_gets_every_missing_and_unknown_key(tmp_path):
    text = data_path("airframes", "paper-x").read_text()
    text = text.replace("mass_kg = 1.1", "mass_k = 1.1").replace("crash_speed_m_s", "# crash")
    text = text.replace("rotational_n_m_s", "rotational_n_ms")
    f = tmp_path / "af.toml"
    f.write_text(text)
    with pytest.raises(ConfigError) as e:
        load_airframe(f)
    assert sorted(_problems(e)) == ["crash_speed_m_s: missing key",
                                    "drag.rotational_n_ms: unknown key (did you mean drag.rotational_n_m_s?)",
                                    "mass_k: unknown key (did you mean mass_kg?)"]


def test_a_profile_gets_every_problem(tmp_path):
    text = data_path("firmware_profiles", "kk2").read_text()
    f = tmp_path / "p.toml"
    f.write_text("spare = 1\n" + text.replace("lockstep =", "lockstep_ =").replace("gps_hz", "gps_hzz"))
    with pytest.raises(ConfigError) as e:
        load_profile(f)
    assert sorted(_problems(e)) == ["lockstep_: unknown key (did you mean lockstep?)",
                                    "rates.gps_hzz: unknown key (did you mean rates.gps_hz?)", "spare: unknown key"]


def test_a_sweep_spec_gets_every_problem(tmp_path):
    f = tmp_path / "spec.toml"
    f.write_text('scenario = "roll-step"\nsedes = [0, 1]\n[grid]\nROLL_P = [40, 60]\n[limits]\nwal_s = 6\n')
    with pytest.raises(ConfigError) as e:
        load_spec(f)
    assert sorted(_problems(e)) == ["limits.wal_s: unknown key (did you mean limits.wall_s?)",
                                    "sedes: unknown key (did you mean seeds?)"]


def test_a_controller_s_parameters_get_every_problem(tmp_path):
    f = tmp_path / "gains.toml"
    f.write_text('kp_po = 3\nkp_vel = "x"\nzz = 1\n')
    with pytest.raises(ConfigError) as e:
        load_file(Pid.Params, f)
    assert _problems(e)[:2] == ["kp_po: unknown parameter of PidParams (did you mean kp_pos?)",
                                "kp_vel: expected a number, got str 'x'"]
    assert _problems(e)[2].startswith("zz: unknown parameter of PidParams (PidParams has kp_pos, kp_vel")
