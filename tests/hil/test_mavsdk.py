"""A real ground-station library against the emulated vehicle: MAVSDK (the `mavsdk`
package, v4: the native MAVSDK library inside the wheel, no separate server) as a
ground station on UDP, against `xquad-hil kk2` alone and against a `fly --gcs` run.
Skipped when MAVSDK is not installed or its library cannot load."""
import json
import socket
import struct
import subprocess
import sys
import threading
import time

import pytest

try:
    from mavsdk import Autopilot, ComponentType, Configuration, Mavsdk, Vehicle
    from mavsdk.plugins.param import Param
    from mavsdk.plugins.telemetry import Telemetry
except (ImportError, OSError) as e:          # not installed, the old gRPC API, or no native library
    pytest.skip(f"MAVSDK v4 not usable: {e}", allow_module_level=True)

from xquad_hil.proc import stop_process
from xquad_hil.kk2.node import Kk2Node, make_board


def _free_udp_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


@pytest.fixture
def ground_station():
    try:
        gs = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    except Exception as e:                    # the native library would not start
        pytest.skip(f"MAVSDK cannot start: {e}")
    yield gs
    gs.destroy()


@pytest.fixture
def procs():
    started = []
    yield started
    for p in started:
        stop_process(p)


def _f32(v: float) -> float:
    """As PARAM_VALUE carries it (MAV_PARAM_TYPE_REAL32)."""
    return struct.unpack("<f", struct.pack("<f", v))[0]


def _connect(gs, url: str, timeout_s: float):
    t0 = time.monotonic()
    assert int(gs.add_any_connection(url)) == 0, url
    system = gs.first_autopilot(timeout_s)
    return system, time.monotonic() - t0


def test_mavsdk_finds_the_kk2_alone_within_2_s_and_tunes_it(ground_station, procs):
    port = _free_udp_port()
    kk = subprocess.Popen([sys.executable, "-m", "xquad_hil", "kk2", "--link", f"udpin://127.0.0.1:{port}"],
                          stdin=subprocess.DEVNULL)
    procs.append(kk)
    time.sleep(1.0)                            # the KK-2 is up (Python start-up) before the GCS looks
    assert kk.poll() is None
    system, found_s = _connect(ground_station, f"udpout://127.0.0.1:{port}", 2.0)
    assert system is not None, "no autopilot within 2 s"
    print(f"MAVSDK found the KK-2 in {found_s:.2f} s")
    assert system.autopilot_type() == Autopilot.GENERIC and system.vehicle_type() == Vehicle.MULTICOPTER
    param = Param(system)
    listed = {p.name: p.value for p in param.get_all_params().float_params}
    stock = {n: _f32(v) for n, v in Kk2Node(make_board()).params()}
    assert listed == stock                                       # every parameter, stock values
    param.set_param_float("YAW_P", 65.0)
    assert param.get_param_float("YAW_P") == 65.0
    assert param.get_param_float("YAW_I") == 50.0                # nothing else moved
    assert kk.poll() is None


ROLL_STEP = """name = "short-roll-step"
duration_s = 5.5
controller = "kk2"
self_level = true
[altitude_hold]
kp_1_s = 1.0
max_rate_m_s = 1.0
kv = 0.15
ki = 0.05
[[step]]
t_s = 0.0
gesture = "arm"
[[step]]
t_s = 1.0
throttle = "hold"
target_down_m = -2.0
[[step]]
t_s = 3.0
roll = 0.2222
"""


def test_mavsdk_on_a_fly_gcs_run_tunes_and_sees_it_move(ground_station, procs, logdir, tmp_path):
    port = _free_udp_port()
    scenario = tmp_path / "roll.toml"
    scenario.write_text(ROLL_STEP)
    t0 = time.monotonic()
    fly = subprocess.Popen([sys.executable, "-m", "xquad_hil", "fly", "--scenario", str(scenario),
                            "--speed", "4", "--no-rerun", "--json", "--log-dir", str(logdir),
                            "--gcs", f"udpout://127.0.0.1:{port}"],
                           stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, text=True)
    procs.append(fly)
    system, found_s = _connect(ground_station, f"udpin://127.0.0.1:{port}", 5.0)
    assert system is not None
    print(f"MAVSDK found the flight in {found_s:.2f} s")
    seen = {"pos": [], "att": []}
    lock = threading.Lock()
    tel = Telemetry(system)

    def keep(key):
        def cb(v, _user_data=None):
            with lock:
                seen[key].append(v)
        return cb
    tel.subscribe_position(keep("pos"))
    tel.subscribe_attitude_euler(keep("att"))
    param = Param(system)                      # the KK-2 in its own process, through the bridge
    assert len(param.get_all_params().float_params) == len(Kk2Node(make_board()).params())
    param.set_param_float("SL_P_LIM", 25.0)
    assert param.get_param_float("SL_P_LIM") == 25.0
    t_params = time.monotonic()
    out, _ = fly.communicate(timeout=30)
    print(f"parameters listed and set {t_params - t0:.2f} s, flight over {time.monotonic() - t0:.2f} s "
          f"after the start")
    summary = json.loads(out)
    assert summary["sim_duration_s"] == pytest.approx(5.5) and not summary["crashed"]
    with lock:
        pos = [(p.relative_altitude_m, p.longitude_deg) for p in seen["pos"]]
        roll = [a.roll_deg for a in seen["att"]]
    # GLOBAL_POSITION_INT at 10 Hz and ATTITUDE at 20 Hz of simulated time: most of 5.5 s
    assert len(pos) > 35 and len(roll) > 70, (len(pos), len(roll))
    alt = [a for a, _ in pos]
    assert 1.5 < max(alt) < 2.5                            # the scenario holds 2 m
    assert 9.0 < max(roll) < 11.0 and min(roll) > -2.0     # the 10 deg roll step
    east_m = (pos[-1][1] - pos[0][1]) * 111_320 * 0.677   # lon deg -> m at 47.4 deg N
    assert east_m > 1.0                                    # rolled right, drifted east
