"""Airframe files: shipped ones load; every kind of bad file gives a one-line error."""
import re
from pathlib import Path

import pytest

from xquad_hil import load_airframe
from xquad_hil.config import ConfigError, data_path

PAPER_X = data_path("airframes", "paper-x").read_text()


def test_shipped_airframes():
    af = load_airframe()
    assert af.name == "paper-x" and af.mass_kg == 1.1
    by_index = {r.index: r for r in af.rotors}
    # paper numbering: M1 rear-right, M2 rear-left, M3 front-left, M4 front-right
    assert [by_index[i].azimuth_deg for i in (1, 2, 3, 4)] == pytest.approx([135, -135, -45, 45])
    # KK-2 Quad-X spins: front-left and rear-right clockwise
    assert by_index[3].spin_dir == 1 and by_index[1].spin_dir == 1
    assert by_index[2].spin_dir == -1 and by_index[4].spin_dir == -1
    t2 = load_airframe("paper-table2")
    assert [t2.inertia_kg_m2[k][k] for k in range(3)] == [0.0104, 0.0104, 0.008106]
    assert af.inertia_kg_m2[2][2] == pytest.approx(af.inertia_kg_m2[0][0] + af.inertia_kg_m2[1][1], rel=0.05)
    assert af.throttle_to_speed(0.5) == pytest.approx(380.0)


def _bad(tmp_path, text):
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(ConfigError) as e:
        load_airframe(p)
    msg = str(e.value)
    assert "\n" not in msg and str(p) in msg
    return msg


@pytest.mark.parametrize("edit, key", [
    (lambda s: s.replace("mass_kg = 1.1", "mass_kg = 1.1\nmass_g = 1100"), "mass_g"),          # unknown
    (lambda s: s.replace("crash_speed_m_s = 3.0", ""), "crash_speed_m_s"),                        # missing
    (lambda s: s.replace("mass_kg = 1.1", 'mass_kg = "heavy"'), "mass_kg"),                       # type
    (lambda s: s.replace("mass_kg = 1.1", "mass_kg = -1.1"), "mass_kg"),                          # negative
    (lambda s: s.replace("[0.0, 0.0, 0.018070]", "[0.0, 0.0, -0.018070]"), "inertia_kg_m2"),       # not PD
    (lambda s: s.replace("[0.0, 0.0, 0.018070]", "[0.0, 0.0, 0.030000]"), "inertia_kg_m2"),       # triangle
    (lambda s: s.replace('spin = "ccw"', 'spin = "left"', 1), "rotor[1].spin"),                   # choice
    (lambda s: s.replace("time_constant_s = 0.05", "time_constant_s = 0.0"), "propulsion.time_constant_s"),
    (lambda s: s.replace("[[0.0, 0.0], [1.0, 760.0]]", "[[0.0, 0.0], [0.8, 760.0]]"), "propulsion.throttle_curve"),
    (lambda s: s.replace("index = 2", "index = 1"), "rotor"),                                     # duplicate
    (lambda s: s.replace("[drag]", "[drag]\nfoo = 1"), "drag.foo"),
])
def test_bad_airframe_names_file_and_key(tmp_path, edit, key):
    msg = _bad(tmp_path, edit(PAPER_X))
    assert re.search(rf": {re.escape(key)}: ", msg), msg


def test_missing_file_and_unknown_name(tmp_path):
    with pytest.raises(ConfigError, match="file not found"):
        load_airframe(tmp_path / "nope.toml")
    with pytest.raises(ConfigError, match="shipped: ardupilot-quad, crazyflie, .*paper-table2, paper-x, "):
        load_airframe("nope")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_airframe(Path(_write(tmp_path, "x = [")))


def _write(tmp_path, s):
    p = tmp_path / "t.toml"
    p.write_text(s)
    return p


def test_a_folder_named_like_a_shipped_file_is_not_taken_for_it(tmp_path, monkeypatch):
    from xquad_hil.config import data_path
    monkeypatch.chdir(tmp_path)
    (tmp_path / "px4").mkdir()                     # e.g. a PX4 checkout beside the user's runs
    (tmp_path / "paper-x").mkdir()
    assert data_path("firmware_profiles", "px4").name == "px4.toml"
    assert data_path("airframes", "paper-x").name == "paper-x.toml"
