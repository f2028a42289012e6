"""Bench-test procedure: Table 1, synthetic measurements with known truth, round trip, bad input."""
import json
import math

import numpy as np
import pytest

from xquad_hil import Simulator, load_airframe
from xquad_hil.bench.fits import motor_step, pendulum, thrust_stand
from xquad_hil.bench.guide import guide
from xquad_hil.bench.inertia import analyse, load_components
from xquad_hil.bench.tables import BenchError
from xquad_hil.cli import main
from xquad_hil.config import ConfigError, data_path

G = 9.80665


def test_paper_table1(capsys):
    r = analyse(load_components(data_path("examples", "paper-table1")))
    ixx, iyy, izz = (r["inertia_kg_m2"][k][k] for k in range(3))
    # Table 1 lacks shapes and 26 % of the mass: "near" 0.0104 means within 15 %
    assert ixx == pytest.approx(0.0104, rel=0.15) and iyy == pytest.approx(0.0104, rel=0.15)
    assert izz == pytest.approx(ixx + iyy, rel=0.05)           # not the paper's 0.008106
    assert r["unaccounted_mass_kg"] == pytest.approx(0.281, abs=1e-9)
    assert any("0.281 kg" in w for w in r["warnings"])
    assert any("Izz 0.008106" in w for w in r["warnings"])
    assert r["checks"]["positive_definite"] and r["checks"]["triangle_inequality"]
    # the shipped default airframe is this result
    af = load_airframe()
    assert [af.inertia_kg_m2[k][k] for k in range(3)] == pytest.approx([ixx, iyy, izz], rel=1e-3)
    assert main(["bench", "inertia", str(data_path("examples", "paper-table1")), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["mass_kg"] == 1.1


def _stand(path, rng, kt=1.4e-5, kd=2.3e-7, n=25, noise_n=0.05, noise_nm=0.001):
    u = np.linspace(0.1, 1.0, n)
    w = 760 * u
    rpm = w * 60 / (2 * math.pi)
    T = (kt * w * w + noise_n * rng.standard_normal(n)) / 9.80665e-3       # grams
    Q = kd * w * w + noise_nm * rng.standard_normal(n)
    lines = ["ESC signal (µs),Motor Optical Speed (RPM),Thrust (gf),Torque (N·m),Voltage (V)"]
    lines += [f"{1000 + 1000 * a:.1f},{b:.3f},{c:.4f},{d:.6f},11.1" for a, b, c, d in zip(u, rpm, T, Q)]
    path.write_text("\n".join(lines) + "\n")
    return kt, kd


def test_thrust_stand_intervals_cover_truth(tmp_path):
    rng = np.random.default_rng(0)
    hit_t = hit_d = 0
    runs = 200
    for k in range(runs):
        p = tmp_path / f"s{k}.csv"
        kt, kd = _stand(p, rng)
        r = thrust_stand(p)
        lo, hi = r["k_thrust_n_s2_rad2"]["ci95"]
        hit_t += lo <= kt <= hi
        lo, hi = r["k_torque_n_m_s2_rad2"]["ci95"]
        hit_d += lo <= kd <= hi
    # 95 % intervals: binomial(200, 0.95) lies in [180, 199] with > 99.9 % probability
    assert 180 <= hit_t <= 199 and 180 <= hit_d <= 199
    assert r["max_speed_rad_s"] == pytest.approx(760, rel=1e-3)
    curve = r["throttle_curve"]
    assert curve[0] == [0.0, 0.0] and curve[-1][0] == 1.0
    assert curve[len(curve) // 2][1] == pytest.approx(760 * curve[len(curve) // 2][0], rel=1e-3)


def test_pendulum_interval_covers_truth(tmp_path):
    rng = np.random.default_rng(1)
    m, L, d, I = 1.1, 1.0, 0.3, 0.0095
    T_true = math.sqrt(I * 16 * math.pi ** 2 * L / (m * G * d * d))
    hits, runs = 0, 200
    for k in range(runs):
        per = T_true + 0.01 * rng.standard_normal(8)
        p = tmp_path / f"p{k}.toml"
        p.write_text(f'kind = "bifilar"\naxis = "x"\nmass_kg = {m}\nwire_length_m = {L}\n'
                     f'wire_separation_m = {d}\nperiods_s = {[float(v) for v in per]}\n')
        lo, hi = pendulum(p)["inertia_kg_m2"]["ci95"]
        hits += lo <= I <= hi
    assert 180 <= hits <= 199
    # a time series instead of periods (trifilar)
    R = 0.2
    T3 = math.sqrt(I * 4 * math.pi ** 2 * L / (m * G * R * R))
    t = np.arange(0, 20, 0.01)
    (tmp_path / "swing.csv").write_text("time_s,angle_deg\n" + "\n".join(
        f"{a:.3f},{5 * math.sin(2 * math.pi * a / T3 + 0.3):.5f}" for a in t))
    p = tmp_path / "tri.toml"
    p.write_text(f'kind = "trifilar"\naxis = "z"\nmass_kg = {m}\nwire_length_m = {L}\n'
                 f'wire_radius_m = {R}\nseries_csv = "swing.csv"\n')
    assert pendulum(p)["inertia_kg_m2"]["value"] == pytest.approx(I, rel=1e-3)


def _step(path, rng, tau=0.05, noise=3.0):
    t = np.arange(0, 0.5, 0.002)
    cmd = np.where(t < 0.1, 0.3, 0.7)
    w = np.where(t < 0.1, 228.0, 532 + (228 - 532) * np.exp(-(t - 0.1) / tau)) + noise * rng.standard_normal(len(t))
    path.write_text("time_s,throttle,speed_rad_s\n" + "\n".join(f"{a:.4f},{b},{c:.4f}" for a, b, c in zip(t, cmd, w)))
    return tau


def test_motor_step_interval_covers_truth(tmp_path):
    rng = np.random.default_rng(2)
    hits, runs = 0, 100
    for k in range(runs):
        p = tmp_path / f"m{k}.csv"
        tau = _step(p, rng)
        lo, hi = motor_step(p)["time_constant_s"]["ci95"]
        hits += lo <= tau <= hi
    assert 88 <= hits <= 100        # binomial(100, 0.95): outside [88, 100] with < 0.2 %


def test_round_trip_bench_to_hover(tmp_path, capsys):
    rng = np.random.default_rng(3)
    kt, _ = _stand(tmp_path / "stand.csv", rng, noise_n=0.0, noise_nm=0.0)
    _step(tmp_path / "step.csv", rng)
    out = tmp_path / "mine.toml"
    assert main(["bench", "airframe", "--name", "mine", "--out", str(out),
                 "--inertia", str(data_path("examples", "paper-table1")),
                 "--thrust", str(tmp_path / "stand.csv"), "--motor-step", str(tmp_path / "step.csv"),
                 "--arm-length-m", "0.25", "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    af = load_airframe(out)
    assert af.rotors[0].k_thrust == pytest.approx(kt, rel=1e-5)
    assert math.hypot(*af.rotors[0].position_frd_m[:2]) == pytest.approx(0.25, abs=1e-6)
    assert "bench thrust stand.csv" in out.read_text()
    w = math.sqrt(af.mass_kg * G / (4 * kt))
    assert res["hover_speed_rad_s"] == pytest.approx(w, rel=1e-5)
    sim = Simulator(af, noise=False)
    w_exact = af.hover_speed_rad_s()
    sim.reset(pos_ned_m=(0, 0, -5), rotor_speed_rad_s=[w_exact] * 4)
    for _ in range(500):
        sim.step(0.004, [w_exact] * 4)
    assert max(abs(a - b) for a, b in zip(sim.state.pos_ned_m, (0, 0, -5))) < 1e-6


def _examples(tmp_path):
    """The shipped example of every step, copied under the names the guide expects."""
    import shutil
    d = tmp_path / "bench"
    d.mkdir()
    for src, dst in (("paper-table1.toml", "components.toml"), ("bifilar-roll.toml", "pendulum-x.toml"),
                     ("tyto-thrust.csv", "thrust.csv"), ("motor-step.csv", "motor-step.csv")):
        p = data_path("examples", src.rsplit(".", 1)[0], suffix="." + src.rsplit(".", 1)[1])
        shutil.copy(p, d / dst)
    return d


def test_guide_walks_every_step_and_writes(tmp_path):
    d = _examples(tmp_path)
    (d / "thrust.csv").rename(d / "stand.csv")
    answers = iter(["", "", "n", "", str(d / "stand.csv"), "", "s"])   # Enter, Enter, no 2nd axis, missing,
    # path, Enter, skip the drag (tests/bench/test_drag.py)
    said, errs = [], []
    out = tmp_path / "g.toml"
    assert guide(out, d, inp=lambda _: next(answers), out=said.append, err=errs.append) == 0
    assert errs == [f"  {d / 'thrust.csv'}: not there yet"]              # what went wrong: stderr
    text = "\n".join(said + errs)
    for word in ("1. Mass", "2. Check the inertia", "3. Thrust", "4. Motor time constant", "scale", "stopwatch",
                 "5 samples", str(d / "components.toml"), "tyto-thrust.csv", "thrust.csv: not there yet"):
        assert word in text, word
    assert "K_T (1.4189 ± 0.0029)e-05" in text and "time constant 50.01 ± 0.58 ms" in text
    assert "Ixx 0.00904 ± 0.00016" in text
    af = load_airframe(out)
    assert af.mass_kg == 1.1 and af.rotors[0].k_thrust == pytest.approx(1.42e-5, rel=0.01)
    assert af.inertia_kg_m2[0][0] == pytest.approx(0.009042, rel=0.03)
    assert "--thrust " + str(d / "stand.csv") in said[-1]
    assert all(len(line) <= 79 for s in said[:12] if str(d) not in s for line in s.splitlines())


@pytest.mark.parametrize("exc", [EOFError, KeyboardInterrupt])
def test_guide_stops_on_eof_and_ctrl_c(tmp_path, exc):
    said = []
    out = tmp_path / "g.toml"

    def inp(_):
        raise exc
    errs = []
    assert guide(out, tmp_path, inp=inp, out=said.append, err=errs.append) == 2
    assert errs == ["xquad-hil: bench guide: stopped; nothing written"] and not out.exists()
    assert all("stopped" not in s for s in said)


def test_guide_cli_eof_no_traceback(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr("builtins.input", lambda _: (_ for _ in ()).throw(EOFError))
    assert main(["bench", "guide", "--out", str(tmp_path / "g.toml"), "--dir", str(tmp_path)]) == 2
    cap = capsys.readouterr()
    assert cap.err == "xquad-hil: bench guide: stopped; nothing written\n" and "stopped" not in cap.out
    assert "Traceback" not in cap.out + cap.err


def test_every_shipped_example_runs(tmp_path, capsys):
    for step, name, suffix in (("inertia", "paper-table1", ".toml"), ("pendulum", "bifilar-roll", ".toml"),
                               ("thrust", "tyto-thrust", ".csv"), ("motor-step", "motor-step", ".csv")):
        assert main(["bench", step, str(data_path("examples", name, suffix=suffix))]) == 0, step
        out = capsys.readouterr().out
        assert "000000" not in out and "999999" not in out, out      # no raw float noise
        if step != "inertia":
            assert "±" in out


def test_full_tyto_export(capsys):
    p = data_path("examples", "tyto-thrust", suffix=".csv")
    r = thrust_stand(p)
    lo, hi = r["k_thrust_n_s2_rad2"]["ci95"]
    assert lo <= 1.42e-5 <= hi and hi - lo < 0.01 * 1.42e-5
    lo, hi = r["k_torque_n_m_s2_rad2"]["ci95"]
    assert lo <= 2.35e-7 <= hi
    assert r["columns_used"]["speed"] == "Motor Optical Speed (RPM)"
    assert r["columns_used"]["thrust"] == "Thrust (kgf)" and r["columns_used"]["pwm"] == "ESC signal (µs)"
    for col in ("Servo 1 (µs)", "Electrical Power (W)", "Propeller Mech. Efficiency (gf/W)", "Vibration (g)",
                "Motor Electrical Speed (RPM)", "AccX (g)"):
        assert col in r["ignored_columns"]
    assert len(r["ignored_columns"]) == len(set(r["ignored_columns"])) == 16
    assert not r["warnings"]
    assert main(["bench", "thrust", str(p)]) == 0
    out = capsys.readouterr().out
    assert out.count("ignored (not needed):") == 1 and out.count("Servo 1") == 1
    assert "(1.4189 ± 0.0029)e-05" in out


def _two_speeds(path, electrical_factor, optical=True, n=12, kt=1.4e-5):
    w = np.linspace(100, 760, n)
    hdr = "ESC signal (µs),Thrust (N),Motor Electrical Speed (RPM)" + (",Motor Optical Speed (RPM)" if optical else "")
    rows = [f"{1000 + 1000 * x / 760:.1f},{kt * x * x:.6f},{x * 60 / (2 * math.pi) * electrical_factor:.3f}"
            + (f",{x * 60 / (2 * math.pi):.3f}" if optical else "") for x in w]
    path.write_text(hdr + "\n" + "\n".join(rows) + "\n", encoding="utf-8")
    return kt


def test_electrical_speed_and_motor_poles(tmp_path, capsys):
    p = tmp_path / "e.csv"
    kt = _two_speeds(p, 7.0, optical=False)            # raw electrical RPM of a 14-pole motor
    assert thrust_stand(p, motor_poles=14)["k_thrust_n_s2_rad2"]["value"] == pytest.approx(kt, rel=1e-4)
    r = thrust_stand(p)                                # taken as mechanical: off by 7^2, and said so
    assert r["k_thrust_n_s2_rad2"]["value"] == pytest.approx(kt / 49, rel=1e-4)
    assert any("--motor-poles" in n for n in r["notes"])
    assert main(["bench", "thrust", str(p), "--motor-poles", "7"]) == 2
    err = capsys.readouterr().err
    assert "--motor-poles 7" in err and len(err.strip().splitlines()) == 1


def test_electrical_optical_near_integer_factor_warns(tmp_path):
    p = tmp_path / "two.csv"
    kt = _two_speeds(p, 7.0)
    r = thrust_stand(p)
    assert r["k_thrust_n_s2_rad2"]["value"] == pytest.approx(kt, rel=1e-4)      # optical used
    assert any("near 7" in w and "--motor-poles 14" in w for w in r["warnings"])
    agree = lambda r: not any("optical" in w for w in r["warnings"])
    assert agree(thrust_stand(p, motor_poles=14))                                # now they agree
    _two_speeds(p, 1.0)
    assert agree(thrust_stand(p))


def test_uncertainty_format():
    from xquad_hil.bench.report import fmt_num, fmt_pm
    assert fmt_pm(1.421e-5, 1.421e-5 - 2.6e-8, 1.421e-5 + 2.6e-8) == "(1.4210 ± 0.0026)e-05"
    assert fmt_pm(0.0502, 0.049, 0.0514) == "0.0502 ± 0.0012"
    assert fmt_pm(760.3, 755.0, 765.6) == "760.3 ± 5.3"
    assert fmt_num(0.8190000000000002) == "0.819"


@pytest.mark.parametrize("text, where", [
    ("speed_rpm,thrust_n\n1000,1\n2000,2\n", "need at least 3"),                       # too few
    ("speed_rpm,thrust\n1000,1\n2000,2\n3000,3\n", "line 1, column 2 ('thrust'): no unit"),
    ("speed_rpm\n1\n2\n3\n", "missing column for thrust"),
    ("speed_rpm,thrust_n\n1000,1\n2000,nan\n3000,3\n", "line 3, column 2"),
    ("speed_rpm,thrust_n\n1000,1\n2000,x\n3000,3\n", "line 3, column 2 ('thrust_n'): not a number"),
    ("speed_furlong,thrust_n\n1000,1\n2000,2\n3000,3\n", "unknown unit"),
])
def test_bad_stand_files(tmp_path, text, where):
    p = tmp_path / "bad.csv"
    p.write_text(text)
    with pytest.raises(BenchError) as e:
        thrust_stand(p)
    assert where in str(e.value) and str(p) in str(e.value) and "\n" not in str(e.value)


def test_unknown_columns_are_ignored_not_refused(tmp_path):
    p = tmp_path / "c.csv"
    p.write_text("speed_rpm,thrust_n,colour\n1000,1,red\n2000,4,green\n3000,9,blue\n")
    r = thrust_stand(p)
    assert r["ignored_columns"] == ["colour"] and r["k_thrust_n_s2_rad2"]["value"] > 0


def test_bad_inputs_write_nothing(tmp_path, capsys):
    comp = data_path("examples", "paper-table1").read_text().replace("mass_kg = 0.066", "mass_kg = -0.066", 1)
    p = tmp_path / "c.toml"
    p.write_text(comp)
    with pytest.raises(ConfigError, match=r"c.toml: component\[0\].mass_kg: must be > 0"):
        load_components(p)
    out = tmp_path / "never.toml"
    assert main(["bench", "airframe", "--name", "x", "--out", str(out), "--inertia", str(p)]) == 2
    assert "component[0].mass_kg" in capsys.readouterr().err
    flat = tmp_path / "flat.csv"
    flat.write_text("time_s,speed_rad_s\n" + "\n".join(f"{0.01 * k},100" for k in range(20)))
    assert main(["bench", "airframe", "--name", "x", "--out", str(out), "--motor-step", str(flat)]) == 2
    assert "did not converge" in capsys.readouterr().err
    assert not out.exists() and not list(tmp_path.glob(".never*"))


def test_guide_with_standard_input_closed_stops_on_stderr(tmp_path):
    import os
    import subprocess
    import sys
    p = subprocess.run([sys.executable, "-m", "xquad_hil", "bench", "guide", "--out", str(tmp_path / "g.toml"),
                        "--dir", str(tmp_path)], preexec_fn=lambda: os.close(0), capture_output=True, text=True,
                       timeout=60)
    assert p.returncode == 2 and p.stderr == "xquad-hil: bench guide: stopped; nothing written\n"
    assert "1. Mass" in p.stdout and "stopped" not in p.stdout and not (tmp_path / "g.toml").exists()
