"""`xquad-hil perf` runs and reports every figure (no timing assertions: figures are benchmarks)."""
import json

from xquad_hil.cli import main

FIGURES = {
    "sim": ["dynamics_us", "sensors_us", "sim_step_us"],
    "codec": ["hil_sensor_pack_us", "hil_sensor_parse_us", "hil_actuator_pack_us", "hil_actuator_parse_us"],
    "round_trip": ["udp", "tcp", "pty"],
    "closed_loop": ["250hz", "400hz"],
    "realtime": ["250hz", "1000hz"],
    "logging": ["us_per_step", "mb_per_flight_minute"],
    "startup": ["help_s"],
    "memory": ["peak_rss_mb", "rss_first_fifth_mb", "rss_last_fifth_mb"],
    "serial": ["max_sensor_rate_hz", "bytes_per_step_to_fc", "bytes_per_step_from_fc"],
}


def test_perf_reports_every_figure(capsys):
    args = ["perf", "--loop-seconds", "1", "--rt-seconds", "0.5", "--log-steps", "800",
            "--memory-minutes", "0.05", "--round-trips", "100", "--baud", "57600"]
    assert main(args + ["--json"]) == 0
    r = json.loads(capsys.readouterr().out)
    for group, keys in FIGURES.items():
        for k in keys:
            assert r[group][k] is not None, (group, k)
    assert r["closed_loop"]["400hz"]["exchanges"] == 400
    assert r["realtime"]["1000hz"]["steps"] >= 400
    # 57600 baud: 5760 B/s over ~76 B per step: well under 100 Hz
    assert 50 < r["serial"]["max_sensor_rate_hz"] < 100
    assert main(args) == 0
    text = capsys.readouterr().out
    for word in ("dynamics step", "round trip udp", "closed loop 400hz", "real time 1000hz", "logging",
                 "--help", "memory", "serial 57600"):
        assert word in text
