"""The pytest plugin, loaded as a user's suite loads it: a test file that only names the
`xquad_fly` fixture, run by `pytest` in its own process (the plugin comes from the package's
pytest11 entry point; nothing imports it)."""
import json
import os
import subprocess
import sys

USER_TESTS = '''
import json, os

def test_roll_step_is_deterministic_and_typed(xquad_fly):
    a = xquad_fly("roll-step", seed=3, duration_s=6.0, expect=["settling_s<=3"])
    b = xquad_fly("roll-step", seed=3, duration_s=6.0, record=False)
    assert a.final_truth == b.final_truth and a.max_tilt_deg == b.max_tilt_deg   # bit for bit
    assert a.max_tilt_deg < 15 and not a.crashed and 0 < a.settling_s <= 3
    assert a.met, a.misses
    assert a.figures["energy_j"] == a.energy_j and a.rrd.exists() and a.tlog.exists()
    with open(os.environ["OUT"], "w") as f:
        json.dump({"tilt": a.max_tilt_deg, "limits": [v["limit"] for v in a.expectations],
                   "link": a.link, "controller": a.controller}, f)

def test_no_controller_crashes(xquad_fly):
    flight = xquad_fly("roll-step", controller="none", duration_s=6.0, record=False)
    assert flight.met, flight.misses
'''


def test_a_users_test_file_flies_through_the_fixture(tmp_path):
    (tmp_path / "test_mine.py").write_text(USER_TESTS)
    keep = tmp_path / "kept"
    env = dict(os.environ, OUT=str(tmp_path / "out.json"))
    env.pop("PYTHONPATH", None)
    p = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "test_mine.py",
                        "--xquad-logs", str(keep)], cwd=tmp_path, env=env, capture_output=True, text=True,
                       timeout=120)
    assert p.returncode == 1, p.stdout + p.stderr                 # one passes, one fails
    assert "1 failed, 1 passed" in p.stdout
    # the failing test says what was missed: figure, limit, value
    assert "crashed: expected crashed = false, got true" in p.stdout
    out = json.loads((tmp_path / "out.json").read_text())
    assert out["limits"][-1] == "settling_s <= 3" and "crashed = false" in out["limits"]
    assert out["link"] == "mem" and out["controller"] == "kk2" and out["tilt"] < 15
    kept = sorted(q.suffix for q in (keep / "test_roll_step_is_deterministic_and_typed").iterdir())
    assert kept == [".rrd", ".tlog", ".tlog"]                     # two flights, one recorded
    assert [q.suffix for q in (keep / "test_no_controller_crashes").iterdir()] == [".tlog"]
