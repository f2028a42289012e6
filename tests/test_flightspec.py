"""The flight spec: strict TOML in, the same TOML out, and `fly --spec` flying what
`fly --print-spec` printed."""
import json
import tomllib

import pytest

from xquad_hil.cli import main
from xquad_hil.config import ConfigError
from xquad_hil.flightspec import FlightSpec, from_dict, load_spec, to_toml
from xquad_hil.sim.environment import WindConfig
from xquad_hil.sim.sensors import SensorConfig

EVERY_SECTION = FlightSpec.of(
    "step", "pid", link="mem", seed=7, duration_s=3.5, joystick="0,1,3,2", params={"kp_pos": 0.4, "hold": True},
    controller_params="gains.toml", realtime=True, speed=2.0, rate_hz=250, timeout_s=30.0,
    gcs="udpout://127.0.0.1:14550", flightgear="udpout://127.0.0.1:5502", log_dir="runs/a b",
    recorder=False, spawn=True, expect=["max_tilt_deg<15", "crashed=false"],
    wind=WindConfig(mean_ned_m_s=(1.0, -0.5, 0.0), gust_sigma_m_s=1e-3), sensors=SensorConfig(gyro_noise_rad_s=0.02),
).with_keys({"airframe.override": {"mass_kg": 1.15, "rotors": {"k_thrust": 1.3e-5}}})


def _round_trip(spec, tmp_path):
    p = tmp_path / "flight.toml"
    p.write_text(to_toml(spec))
    return load_spec(p)


def test_every_section_round_trips_through_toml_exactly(tmp_path):
    assert _round_trip(EVERY_SECTION, tmp_path) == EVERY_SECTION
    assert _round_trip(FlightSpec(), tmp_path) == FlightSpec()
    s = EVERY_SECTION
    assert (s.controller.name, s.link.kind, s.pacing.rate_hz, s.logging.dir, s.airframe.override) == \
        ("pid", "mem", 250.0, "runs/a b", (("mass_kg", 1.15), ("rotors.k_thrust", 1.3e-5)))
    assert dict(s.controller.params) == {"kp_pos": 0.4, "hold": True}
    assert to_toml(_round_trip(s, tmp_path)) == to_toml(s)


def test_none_means_the_default_and_no_log_dir_is_an_empty_one():
    s = EVERY_SECTION.with_keys({"pacing.speed": None, "controller.name": None})
    assert s.pacing.speed is None and s.controller.name is None
    assert FlightSpec.of("hover", log_dir=None).logging.dir == ""
    with pytest.raises(TypeError, match="unknown keyword 'linq'"):
        FlightSpec.of("hover", linq="mem")


@pytest.mark.parametrize("doc, where", [
    ({"seeed": 1}, "seeed: unknown key"),
    ({"link": {"kind": "pigeon"}}, "link.kind: must be one of udp, tcp, serial, mem, direct"),
    ({"pacing": {"speed": 0}}, "pacing.speed: must be > 0"),
    ({"pacing": {"realtime": 1}}, "pacing.realtime: expected true or false"),
    ({"expect": "max_tilt_deg<15"}, "expect: expected a list of strings"),
    ({"controller": {"params": {"kp": "high"}}}, "controller.params.kp: expected a number, true or false"),
    ({"airframe": {"override": {"mass": 1.0}}}, "airframe.override.mass: unknown key"),
    ({"sensors": {"gyro_noise_rad_s": -1.0}}, "sensors.gyro_noise_rad_s: must be >= 0"),
    ({"wind": {"mean_ned_m_s": [1.0, 2.0]}}, "wind.mean_ned_m_s: expected a list of 3 numbers"),
])
def test_a_bad_spec_names_the_file_and_the_key(doc, where):
    with pytest.raises(ConfigError, match="^f.toml: " + where.replace(".", r"\.")):
        from_dict(doc, "f.toml")


def _cli(capsys, *argv, code: int = 0) -> str:
    assert main(list(argv)) == code
    return capsys.readouterr().out


def test_print_spec_then_spec_flies_the_same_flight_and_options_beside_it_override(tmp_path, capsys):
    from xquad_hil.config import data_path
    short = tmp_path / "step.toml"                    # the shipped step, 3 s of it
    short.write_text(data_path("scenarios", "step").read_text().replace("duration_s = 10.0", "duration_s = 3.0"))
    argv = ["--scenario", str(short), "--controller", "pid", "--link", "direct", "--param", "kp_pos=0.4",
            "--seed", "3", "--no-rerun", "--log-dir", str(tmp_path / "logs")]
    text = _cli(capsys, "fly", *argv, "--print-spec")
    f = tmp_path / "step-pid.toml"
    f.write_text(text)
    assert _cli(capsys, "fly", "--spec", str(f), "--print-spec") == text
    spec = load_spec(f)
    assert (spec.scenario.file, spec.controller.name, spec.seed, dict(spec.controller.params)) == \
        (str(short), "pid", 3, {"kp_pos": 0.4})
    over = tomllib.loads(_cli(capsys, "fly", "--spec", str(f), "--seed", "4", "--param", "kd_pos=0.2",
                              "--expect", "crashed=false", "--print-spec"))
    assert over["seed"] == 4 and over["controller"]["params"] == {"kp_pos": 0.4, "kd_pos": 0.2}
    assert over["expect"] == ["crashed=false"] and over["scenario"] == {"file": str(short)}
    out = ["--expect", "max_tilt_deg<90", "--json", "--quiet"]       # pos_settling_s misses: exit 1
    a = json.loads(_cli(capsys, "fly", *argv, *out, code=1))
    b = json.loads(_cli(capsys, "fly", "--spec", str(f), *out, code=1))
    assert a["sim_duration_s"] == 3.0
    for k in ("sim_duration_s", "max_tilt_deg", "rms_pos_err_m", "energy_j", "events", "final_pos_ned_m",
              "expectations"):
        assert a[k] == b[k], k


def test_a_bad_spec_file_is_one_line_exit_2(tmp_path, capsys):
    f = tmp_path / "bad.toml"
    f.write_text('[link]\nkind = "direct"\nspeed = 2\n')
    assert main(["fly", "--spec", str(f)]) == 2
    assert capsys.readouterr().err.strip() == f"xquad-hil: error: {f}: link.speed: unknown key"


def test_the_docs_example_is_a_spec_that_round_trips(tmp_path):
    from pathlib import Path
    import re
    doc = (Path(__file__).resolve().parents[1] / "docs" / "flight-spec.md").read_text()
    (block,) = re.findall(r"```toml\n(.*?)```", doc, re.S)
    spec = from_dict(tomllib.loads(block), "flight-spec.md")
    assert spec.airframe.override == (("mass_kg", 1.15), ("rotors.k_thrust", 1.3e-5))
    assert spec.controller.name == "pid" and spec.pacing.speed == 2.0 and spec.sensors.gyro_noise_rad_s == 0.01
    assert _round_trip(spec, tmp_path) == spec


def test_a_list_of_tables_is_written_as_toml_arrays_of_tables():
    """Where the faults' section ([[faults]]) will go: a list of dicts written as [[name]]."""
    from xquad_hil.flightspec import _write_table
    lines = []
    doc = {"seed": 1, "faults": [{"kind": "motor", "t_s": 2.0}, {"kind": "gps", "t_s": 3.5}], "link": {"kind": "mem"}}
    _write_table(lines, "", doc)
    assert tomllib.loads("\n".join(lines)) == doc
