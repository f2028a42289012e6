"""What a step's parts cost: the physics, the sensors and the codec, a loopback round
trip (UDP, TCP, pty) between two processes, and what a serial line carries."""
from __future__ import annotations

import os
import socket
import time
import timeit
import tty

from .peers import PX4_ARMED, free_udp_addr, sensor_msg


def _us(f, n: int) -> float:
    f()
    return min(timeit.repeat(f, number=n, repeat=3)) / n * 1e6


def sim_costs(n: int = 500, rounds: int = 40) -> dict:
    """Per call (us): the model's RK4 step alone (the reference: the same 13 states,
    plain floats), the sensors' sample, the whole `Simulator.step` (its truth built, the IMU
    left until read), a step whose IMU is read, as a bridge reads it, the step of
    `AERO_AIRFRAME` with every aerodynamic term on (`every_aero_term`), and the IMU-read step
    with a battery (paper-x-3s) and three active faults (a motor at 70 %, IMU vibration, a
    degraded GPS: every boundary of the step shaped, sim/injection.py); each timed over `n`
    steps of a fresh flight 5 km up, the rounds interleaved, the best round kept (the least
    disturbed by the rest of the machine). The ratios are figures to read, not bars."""
    from ..sim.airframe import load_airframe
    from ..sim.simulator import Simulator
    af = load_airframe()
    aero_af = every_aero_term(load_airframe(AERO_AIRFRAME))
    w = af.hover_speed_rad_s()
    cmd = [w * 1.001, w, w * 0.999, w]
    wind = (0.0, 0.0, 0.0)

    from ..sim.faults import parse_fault
    af_3s = load_airframe("paper-x-3s")
    faults = tuple(parse_fault(f) for f in ("motor rotor=1 efficiency=0.7 at=0", "imu vibration_m_s2=2 at=0",
                                            "gps degraded=3 at=0"))

    def fresh(a=af, faults=()) -> Simulator:
        sim = Simulator(a, seed=0)
        sim.schedule(faults)
        sim.reset(pos_ned_m=(0.0, 0.0, -5000.0), rotor_speed_rad_s=[w] * 4)
        return sim

    def rk4(sim):
        m, tr = sim.model, sim.truth
        x = [*tr.pos_ned_m, *tr.vel_ned_m_s, *tr.q_ned_frd, *tr.omega_frd_rad_s]
        ws = list(tr.rotor_speed_rad_s)
        for _ in range(n):
            x, ws, _wr = m.rk4(x, ws, cmd, 0.004, wind)

    def sensors(sim):
        imu, tr = sim.sensors.imu, sim.truth
        for _ in range(n):
            imu(tr, 0.004)

    def step(sim):
        st = sim.step
        for _ in range(n):
            st(0.004, cmd)

    def step_read(sim):                       # as a bridge steps: its IMU read each step
        st = sim.step
        for _ in range(n):
            st(0.004, cmd)
            _ = sim.imu

    def step_aero(sim):
        step(sim)

    def step_faults(sim):                     # the IMU-read step, with the battery and the faults
        step_read(sim)

    best = {f: float("inf") for f in (rk4, sensors, step, step_read, step_aero, step_faults)}
    clock = time.perf_counter
    for _ in range(rounds):
        for f in best:
            sim = fresh(af_3s, faults) if f is step_faults else fresh(aero_af if f is step_aero else af)
            t0 = clock()
            f(sim)
            best[f] = min(best[f], (clock() - t0) / n * 1e6)
    dyn, sens, whole = best[rk4], best[sensors], best[step]
    return {"dynamics_us": round(dyn, 2), "sensors_us": round(sens, 2), "sim_step_us": round(whole, 2),
            "sim_step_imu_read_us": round(best[step_read], 2),
            "sim_step_faults_us": round(best[step_faults], 2),
            "dyn_plus_sensors_us": round(dyn + sens, 2), "step_vs_rk4": round(whole / dyn, 3),
            "sim_step_aero_us": round(best[step_aero], 2), "aero_vs_plain": round(best[step_aero] / whole, 3)}


AERO_AIRFRAME = "paper-x-aero"


def every_aero_term(af):
    """The airframe with every [aero] term on: its own coefficients where it has them, RotorPy's
    Hummingbird's (k_z, k_h, c_D) and a flapping coefficient of the same order elsewhere; the
    ground effect on (the figure is a cost: which values only decide nothing)."""
    from dataclasses import replace
    a = af.aero
    return replace(af, aero=replace(
        a, h_force_inplane_n_s2_rad_m=a.h_force_inplane_n_s2_rad_m or 1.19e-4,
        h_force_axial_n_s2_rad_m=a.h_force_axial_n_s2_rad_m or 2.32e-4,
        flapping_n_m_s2_rad_m=a.flapping_n_m_s2_rad_m or 1e-5,
        translational_lift_n_s2_m2=a.translational_lift_n_s2_m2 or 3.39e-3,
        parasitic_drag_frd_n_s2_m2=tuple(c or d for c, d in zip(a.parasitic_drag_frd_n_s2_m2, (0.005, 0.005, 0.01))),
        rotor_radius_m=a.rotor_radius_m or 0.127, ground_effect=True))


def codec_costs(n: int = 5000) -> dict:
    """Each side's framing: the bridge packs HIL_SENSOR and parses HIL_ACTUATOR_CONTROLS
    (`link.fastpath`; pymavlink's own beside it), a controller the other way (pymavlink)."""
    from pymavlink.dialects.v20 import common as mavlink
    from ..link.fastpath import HilSensor, take_actuators
    mav = mavlink.MAVLink(None, 1, 51)
    rx = mavlink.MAVLink(None)
    s = sensor_msg(mavlink)
    fast = HilSensor(*(getattr(s, f) for f in s.fieldnames))
    a = mavlink.MAVLink_hil_actuator_controls_message(1, [0.5] * 4 + [0.0] * 12, PX4_ARMED, 1)
    bs, ba = s.pack(mav), a.pack(mav)
    return {"hil_sensor_pack_us": round(_us(lambda: fast.pack(mav), n), 2),
            "hil_sensor_pack_pymavlink_us": round(_us(lambda: s.pack(mav), n), 2),
            "hil_sensor_parse_us": round(_us(lambda: rx.parse_buffer(bs), n), 2),
            "hil_actuator_pack_us": round(_us(lambda: a.pack(mav), n), 2),
            "hil_actuator_parse_us": round(_us(lambda: take_actuators(ba, []), n), 2),
            "hil_actuator_parse_pymavlink_us": round(_us(lambda: rx.parse_buffer(ba), n), 2),
            "hil_sensor_bytes": len(bs), "hil_actuator_bytes": len(ba)}


def _echo(kind: str, addr) -> None:
    """Child: echo every read back (blocking reads, as a controller would wait)."""
    if kind == "udp":
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(addr)
        while True:
            d, a = s.recvfrom(65536)
            if d == b"q":
                return
            s.sendto(d, a)
    elif kind == "tcp":
        s = socket.create_connection(addr)
        s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        while True:
            d = s.recv(65536)
            if not d or d == b"q":
                return
            s.sendall(d)
    else:
        fd = os.open(addr, os.O_RDWR | os.O_NOCTTY)
        tty.setraw(fd)
        while True:
            d = os.read(fd, 65536)
            if d.endswith(b"q"):
                return
            os.write(fd, d)


def round_trips(n: int = 2000, size: int = 74) -> dict:
    """Loopback round trip of one HIL_SENSOR-sized frame between two processes (forked
    before anything in this process starts a thread)."""
    out = {}
    payload = b"\xfd" + b"x" * (size - 1)
    for kind in ("udp", "tcp", "pty"):
        closers = []
        if kind == "udp":
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            addr = free_udp_addr()
            pid = os.fork()
            if pid == 0:
                _echo("udp", addr)
                os._exit(0)
            time.sleep(0.2)
            closers.append(s.close)

            def send(d, s=s, addr=addr):
                s.sendto(d, addr)

            def read(s=s):
                return s.recv(65536)
        elif kind == "tcp":
            ls = socket.socket()
            ls.bind(("127.0.0.1", 0))
            ls.listen(1)
            pid = os.fork()
            if pid == 0:
                _echo("tcp", ls.getsockname())
                os._exit(0)
            s, _ = ls.accept()
            s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            closers += [s.close, ls.close]
            send = s.sendall

            def read(s=s):
                return s.recv(65536)
        else:
            master, slave = os.openpty()
            tty.setraw(slave)
            tty.setraw(master)
            name = os.ttyname(slave)
            pid = os.fork()
            if pid == 0:
                _echo("pty", name)
                os._exit(0)
            time.sleep(0.2)
            closers += [lambda: os.close(master), lambda: os.close(slave)]

            def send(d, fd=master):
                os.write(fd, d)

            def read(fd=master):
                return os.read(fd, 65536)
        ts = []
        for k in range(n + 50):
            t0 = time.perf_counter()
            send(payload)
            got = len(read())
            while got < size:
                got += len(read())
            if k >= 50:
                ts.append(time.perf_counter() - t0)
        send(b"q")
        os.waitpid(pid, 0)
        for c in closers:
            c()
        ts.sort()
        out[kind] = {"median_us": round(ts[len(ts) // 2] * 1e6, 1),
                     "p99_us": round(ts[int(0.99 * len(ts))] * 1e6, 1)}
    return out


def serial_capacity(baud: int, codec: dict, gps_hz: float = 10.0, rate_hz: float = 250.0) -> dict:
    """Highest sensor rate a serial line can carry: bytes each way per step against baud/10."""
    cap = baud / 10.0
    up = codec["hil_sensor_bytes"] + 49 * gps_hz / rate_hz + 20 / rate_hz   # + HIL_GPS, heartbeats
    down = codec["hil_actuator_bytes"]
    worst = max(up, down)
    return {"baud": baud, "line_bytes_s": cap, "bytes_per_step_to_fc": round(up, 1),
            "bytes_per_step_from_fc": down, "max_sensor_rate_hz": int(cap / worst)}
