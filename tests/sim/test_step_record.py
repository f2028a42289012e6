"""The simulator's samples, bit for bit: a fixed-seed flight through every branch of a step
(air, wind gusts, touch-down on the landing gear, rest, lift-off, a crash, GPS fixes) gives
the same Truth, IMU and GPS floats, step by step, as the simulator before its step was made
leaner (the digest below was recorded from that code)."""
import hashlib
import math
import struct

from xquad_hil.sim.airframe import load_airframe
from xquad_hil.sim.environment import WindConfig
from xquad_hil.sim.simulator import Simulator

DT_S = 0.004
# sha256 of the flight below, recorded from the simulator that built every sample each step
# (re-recorded from that code once a crash came to end the flight: the wreck stays down).
RECORDED = "1d9671796cb39d8e80c213de12401931ec7e1a55559f9544b63f34bd7d661cf8"


def _floats(obj) -> list[float]:
    """Every number of a sample, in field order (bools as 0/1, None as NaN)."""
    if obj is None:
        return [float("nan")]
    if isinstance(obj, (tuple, list)):
        return [v for o in obj for v in _floats(o)]
    return [float(obj)]


def _imu(s) -> tuple:
    return (s.t_s, s.accel_frd_m_s2, s.gyro_frd_rad_s, s.mag_frd_ga, s.abs_pressure_hpa, s.temperature_c,
            s.pressure_alt_m)


def _gps(g) -> tuple | None:
    if g is None:
        return None
    return (g.t_s, g.lat_deg, g.lon_deg, g.alt_m, g.vel_ned_m_s, g.eph_m, g.epv_m, g.fix_type, g.satellites)


def _commands(k: int, hover: float) -> list[float]:
    """Sink onto the gear, rest, lift off and roll a little, then cut the rotors high up."""
    if k < 400:
        return [hover * 0.97] * 4                      # sink 1 m onto the landing gear
    if k < 600:
        return [hover * 0.5] * 4                       # rest on the ground
    if k < 1100:
        return [hover * 1.08, hover * 1.06, hover * 1.08, hover * 1.06]   # lift off, roll
    return [0.0] * 4                                   # fall: a crash


def _steps(sim: Simulator, n: int, h) -> None:
    hover = sim.airframe.hover_speed_rad_s()
    for k in range(n):
        tr = sim.step(DT_S, _commands(k, hover))
        assert tr is sim.truth
        v = _floats([tuple(tr), _imu(sim.imu), _gps(sim.gps)])
        h.update(struct.pack(f"<{len(v)}d", *v))


def fly() -> str:
    """sha256 of every sample of every step: with wind, noise, drag and ground; then
    without noise, drag or ground."""
    af = load_airframe("paper-x")
    h = hashlib.sha256()
    sim = Simulator(af, seed=11, wind=WindConfig(mean_ned_m_s=(1.0, -0.5, 0.0), gust_sigma_m_s=0.8))
    sim.reset(pos_ned_m=(0.0, 0.0, -1.0), rotor_speed_rad_s=[af.hover_speed_rad_s()] * 4)
    _steps(sim, 2000, h)
    # the lift-off presses the gear as the rotors spin up (the samples as before): no touch-down
    assert [e.kind for e in sim.events] == ["touchdown", "liftoff", "crash"], sim.events
    bare = Simulator(af, seed=11, drag=False, ground=False, noise=False)
    bare.reset(pos_ned_m=(0.0, 0.0, -1.0), q_ned_frd=(0.9, 0.1, -0.2, 0.3), omega_frd_rad_s=(0.2, -0.1, 0.5))
    _steps(bare, 500, h)
    return h.hexdigest()


def test_a_flight_gives_the_recorded_samples_bit_for_bit():
    assert fly() == RECORDED


# sha256 of the flight below, recorded from the simulator before the IMU was built when read and
# a pose at rest converted once (commit 62456b4)
RECORDED_AT_REST = "c1bea32c7fe21cf021a6749c3dbe59c865086590367d3445aee0e19e5588561b"


def fly_at_rest() -> str:
    """sha256 of every sample of a wreck that may fly again (crash_ends_flight=False) and of an
    exact (noise-free) vehicle resting, lifting off and settling again."""
    af = load_airframe("paper-x")
    h = hashlib.sha256()
    wreck = Simulator(af, seed=4, crash_ends_flight=False, wind=WindConfig(mean_ned_m_s=(0.5, 0.0, 0.0)))
    wreck.reset(pos_ned_m=(0.0, 0.0, -1.0), rotor_speed_rad_s=[af.hover_speed_rad_s()] * 4)
    _steps(wreck, 1400, h)
    assert "crash" in [e.kind for e in wreck.events], wreck.events
    exact = Simulator(af, seed=4, noise=False)
    _steps(exact, 1400, h)
    return h.hexdigest()


def test_a_wreck_and_an_exact_vehicle_at_rest_give_the_recorded_samples():
    assert fly_at_rest() == RECORDED_AT_REST


def test_an_imu_read_late_or_not_at_all_is_the_same_sample():
    """The IMU is built when first read: reading it on some steps only, or after the GPS,
    gives the samples of a flight that read it every step (its noise is drawn each step)."""
    af = load_airframe("paper-x")
    hover = af.hover_speed_rad_s()

    def flight(read_every: int) -> list:
        sim = Simulator(af, seed=5, wind=WindConfig(gust_sigma_m_s=0.5))
        sim.reset(pos_ned_m=(0.0, 0.0, -1.0), rotor_speed_rad_s=[hover] * 4)
        out = []
        for k in range(700):
            sim.step(DT_S, _commands(k, hover))
            if k % read_every == 0:
                gps = _gps(sim.gps)
                out.append((k, _imu(sim.imu), gps))
        return out

    every = flight(1)
    some = flight(7)
    assert some == every[::7] and len(some) == 100


def test_a_reset_on_the_ground_forgets_the_last_pose_at_rest():
    """A vehicle resting, reset to rest elsewhere with another heading, samples what a new
    simulator reset there samples."""
    af = load_airframe("paper-x")
    q_east = (math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4))    # yaw 90 deg
    used = Simulator(af, seed=2)
    for _ in range(5):
        used.step(DT_S, [0.0] * 4)
    used.reset(pos_ned_m=(3.0, -4.0, 0.0), q_ned_frd=q_east)
    new = Simulator(af, seed=2)
    new.reset(pos_ned_m=(3.0, -4.0, 0.0), q_ned_frd=q_east)
    for sim in (used, new):
        sim.step(DT_S, [0.0] * 4)
    assert used.truth[1:] == new.truth[1:]          # all but the time (the used one's is 5 steps on)
