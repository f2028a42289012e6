"""`xquad-hil perf`: can this machine and this link hold the rate?

Every figure is measured here, now; nothing is a constant. Each target (issues
7, 11 and 12) gets a verdict, met or missed and by how much, in the table and
in `--json`; `--strict` exits 1 when any target is missed.

Peers that stand for PX4 run in their own process (`python -m xquad_hil.perf
peer URL` answers one HIL_ACTUATOR_CONTROLS per HIL_SENSOR, as PX4 SITL does),
so the CPU figures are the bridge process's own.
"""
from __future__ import annotations

import os
import select
import socket
import statistics
import subprocess
import sys
import tempfile
import time
import timeit
import tty
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from .proc import stop_process

PX4_ARMED = 129           # MAV_MODE_FLAG_SAFETY_ARMED | MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
ECHO_THROTTLE = 0.52      # near hover for paper-x through PX4's output mapping: the physics flies
WARM_S = 2.0              # start-up left out of paced figures (the first steps: caches, peers settling)


# -- targets and verdicts -------------------------------------------------------------
@dataclass(frozen=True)
class Target:
    key: str
    what: str
    path: tuple               # where the figure sits in the results
    op: str                   # "<=" or ">="
    limit: float
    unit: str
    issue: int
    floor: tuple | None = None  # where this machine's floor for the figure sits: the same work
                                # with nothing but what cannot be left out (a bound, not a target)


TARGETS = (
    Target("sim_step", "dynamics + sensors per step", ("sim", "dyn_plus_sensors_us"), "<=", 30.0, "us", 7),
    Target("udp_loop", "UDP loop 400 Hz (median of runs)",
           ("closed_loop", "udp_400hz", "exchanges_per_s"), ">=", 6000.0, "/s", 12),
    Target("udp_vs_floor", "UDP loop / bare ping-pong floor",
           ("closed_loop", "udp_400hz", "ratio_to_floor"), ">=", 0.6, "", 12),
    Target("mem_loop", "mem loop 400 Hz (median)",
           ("closed_loop", "mem_400hz", "exchanges_per_s"), ">=", 12000.0, "/s", 11,
           ("closed_loop", "mem_400hz", "floor_exchanges_per_s")),
    Target("paced_cpu_lockstep", "paced lockstep 250 Hz, CPU/step",
           ("paced", "lockstep_250hz", "cpu_us_per_step"), "<=", 140.0, "us", 12,
           ("paced", "floor_250hz", "cpu_us_per_step")),
    Target("paced_cpu_realtime", "paced real time 250 Hz, CPU/step",
           ("paced", "realtime_250hz", "cpu_us_per_step"), "<=", 140.0, "us", 12,
           ("paced", "floor_250hz", "cpu_us_per_step")),
    Target("rt_250_p99", "250 Hz p99 |period error|", ("realtime", "250hz", "period_err_p99_us"),
           "<=", 200.0, "us", 7, ("realtime", "floor_250hz", "period_err_p99_us")),
    Target("rt_1k_p99", "1 kHz p99 |period error|", ("realtime", "1000hz", "period_err_p99_us"),
           "<=", 200.0, "us", 7, ("realtime", "floor_1000hz", "period_err_p99_us")),
    Target("rt_1k_overruns", "1 kHz steps late > 1 period",
           ("realtime", "1000hz", "overruns"), "<=", 0.0, "", 12, ("realtime", "floor_1000hz", "overruns")),
    Target("lockstep_own", "lockstep max: own work per step",
           ("lockstep", "own_work_us_per_step"), "<=", 45.0, "us", 12,
           ("lockstep", "floor", "own_work_us_per_step")),
    Target("log_cost", "recorder cost per step", ("logging", "us_per_step"), "<=", 10.0, "us", 7),
    Target("log_size", "recording per flight-minute", ("logging", "mb_per_flight_minute"),
           "<=", 5.0, "MB", 7),
    Target("help", "xquad-hil --help", ("startup", "help_s"), "<=", 0.2, "s", 7),
    Target("hil_start", "hil start to link answering", ("startup", "hil_answering_s"),
           "<=", 0.5, "s", 12),
    Target("idle_hil", "idle: hil waiting for controller", ("idle", "hil_cpu_pct"), "<", 1.0, "% core", 12),
    Target("idle_kk2", "idle: kk2 waiting for a bridge", ("idle", "kk2_cpu_pct"), "<", 1.0, "% core", 12),
    Target("memory", "peak memory, long flight", ("memory", "peak_rss_mb"), "<=", 300.0, "MB", 7),
    Target("direct_rtf", "direct flight KK-2 400 Hz, one core", ("direct", "real_time_factor"), ">=", 80.0,
           "x", 22, ("direct", "floor_real_time_factor")),
    Target("direct_own", "direct slot's own work per step", ("direct", "overhead_us_per_step"), "<=", 5.0,
           "us", 22),
)


def _get(r: dict, path: tuple):
    for k in path:
        if not isinstance(r, dict) or k not in r:
            return None
        r = r[k]
    return r


def _meets(t: Target, figure: float) -> tuple[float, bool]:
    margin = t.limit - figure if t.op in ("<=", "<") else figure - t.limit
    return margin, (margin > 0 if t.op in ("<", ">") else margin >= 0)


def verdict(t: Target, figure, floor=None) -> dict:
    """{key, what, figure, op, target, unit, met, margin}; margin > 0 is headroom,
    < 0 is by how much it missed (in the figure's unit); met None when not measured.
    With a floor: `floor` and `floor_met` (False: not even the floor meets the target
    on this machine, so no implementation of the figure could)."""
    v = {"key": t.key, "what": t.what, "figure": figure, "op": t.op, "target": t.limit, "unit": t.unit,
         "issue": t.issue, "met": None, "margin": None}
    if floor is not None:
        v["floor"] = floor
        v["floor_met"] = _meets(t, floor)[1]
    if figure is None:
        return v
    margin, v["met"] = _meets(t, figure)
    v["margin"] = round(margin, 3)
    return v


def verdicts(r: dict) -> list[dict]:
    out = [verdict(t, _get(r, t.path), _get(r, t.floor) if t.floor else None) for t in TARGETS]
    by = {v["key"]: v for v in out}
    udp, ratio = by["udp_loop"], by["udp_vs_floor"]
    if udp["met"] is False and ratio["met"]:
        # issue 12: a loop held back by a floor it cannot pass is judged by its ratio to it
        udp["met"] = True
        udp["note"] = (f"below {udp['target']:.0f}/s, but {ratio['figure']:.2f} of the bare "
                       f"ping-pong floor on this machine")
    return out


def missed(r: dict) -> list[dict]:
    return [v for v in r.get("verdicts", verdicts(r)) if v["met"] is False]


# -- progress on a terminal ------------------------------------------------------------
class Progress:
    """One self-overwriting line on stderr (<= 79 columns); silent unless stderr is a terminal."""

    def __init__(self, enabled: bool | None = None, stream=None):
        self.stream = stream or sys.stderr
        self.on = self.stream.isatty() if enabled is None else enabled
        self.n, self.total = 0, 0

    def __call__(self, text: str) -> None:
        if self.on:
            line = f"perf [{self.n}/{self.total}] {text}"[:79]
            self.stream.write("\r" + line.ljust(79))
            self.stream.flush()

    def step(self, text: str) -> None:
        self.n += 1
        self(text)

    def done(self) -> None:
        if self.on:
            self.stream.write("\r" + " " * 79 + "\r")
            self.stream.flush()


# -- the measurements ------------------------------------------------------------------
def _us(f, n: int) -> float:
    f()
    return min(timeit.repeat(f, number=n, repeat=3)) / n * 1e6


def sim_costs(n: int = 5000) -> dict:
    from .sim.airframe import load_airframe
    from .sim.dynamics import state_vector
    from .sim.simulator import Simulator
    af = load_airframe()
    sim = Simulator(af, seed=0)
    w = af.hover_speed_rad_s()
    sim.reset(pos_ned_m=(0, 0, -50), rotor_speed_rad_s=[w] * 4)
    cmd = [w * 1.001, w, w * 0.999, w]
    tr = sim.truth
    m, x = sim.model, state_vector(tr.pos_ned_m, tr.vel_ned_m_s, tr.q_ned_frd, tr.omega_frd_rad_s)
    w0 = list(tr.rotor_speed_rad_s)
    dyn = _us(lambda: m.rk4(x, w0, cmd, 0.004, (0.0, 0.0, 0.0)), n)
    sens = _us(lambda: sim.sensors.imu(tr, 0.004), n)
    step = _us(lambda: sim.step(0.004, cmd), n)
    return {"dynamics_us": round(dyn, 2), "sensors_us": round(sens, 2), "sim_step_us": round(step, 2),
            "dyn_plus_sensors_us": round(dyn + sens, 2)}


def _sensor_msg(mavlink, time_usec: int = 1):
    return mavlink.MAVLink_hil_sensor_message(time_usec, 0.1, 0.2, -9.8, 0.01, 0.02, 0.03, 0.2, 0.01, 0.4,
                                              955.0, 0, 488.0, 12.0, 0x1BFF, 0)


def codec_costs(n: int = 5000) -> dict:
    from pymavlink.dialects.v20 import common as mavlink
    mav = mavlink.MAVLink(None, 1, 51)
    rx = mavlink.MAVLink(None)
    s = _sensor_msg(mavlink)
    a = mavlink.MAVLink_hil_actuator_controls_message(1, [0.5] * 4 + [0.0] * 12, PX4_ARMED, 1)
    bs, ba = s.pack(mav), a.pack(mav)
    return {"hil_sensor_pack_us": round(_us(lambda: s.pack(mav), n), 2),
            "hil_sensor_parse_us": round(_us(lambda: rx.parse_buffer(bs), n), 2),
            "hil_actuator_pack_us": round(_us(lambda: a.pack(mav), n), 2),
            "hil_actuator_parse_us": round(_us(lambda: rx.parse_buffer(ba), n), 2),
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


def _free_udp_addr() -> tuple[str, int]:
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind(("127.0.0.1", 0))
    addr = probe.getsockname()
    probe.close()
    return addr


def _free_tcp_port() -> int:
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def round_trips(n: int = 2000, size: int = 74) -> dict:
    """Loopback round trip of one HIL_SENSOR-sized frame between two processes (forked
    before anything in this process starts a thread)."""
    out = {}
    payload = b"\xfd" + b"x" * (size - 1)
    for kind in ("udp", "tcp", "pty"):
        closers = []
        if kind == "udp":
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            addr = _free_udp_addr()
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


# -- a PX4-like peer and the bare floor, each in its own process ---------------------------
def _pong(port_out) -> None:
    """Child of `pingpong_floor`: pymavlink only, blocking reads; parse every HIL_SENSOR and
    answer one HIL_ACTUATOR_CONTROLS."""
    from pymavlink.dialects.v20 import common as mavlink
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port_out.write(f"{s.getsockname()[1]}\n")
    port_out.flush()
    mav = mavlink.MAVLink(None, 1, 1)
    mav.robust_parsing = True
    controls = [ECHO_THROTTLE] * 4 + [0.0] * 12
    while True:
        d, a = s.recvfrom(65536)
        if d == b"q":
            return
        for m in mav.parse_buffer(d) or ():
            if m.get_type() == "HIL_SENSOR":
                s.sendto(mavlink.MAVLink_hil_actuator_controls_message(
                    m.time_usec, controls, PX4_ARMED, 1).pack(mav), a)


def _child(*args: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "xquad_hil.perf", *args], stdout=subprocess.PIPE,
                            stdin=subprocess.DEVNULL, text=True)


def _bare_sim():
    """The physics alone, airborne (5 km up: a 10 s fall stays clear of the ground)."""
    from .sim.airframe import load_airframe
    from .sim.simulator import Simulator
    af = load_airframe()
    sim = Simulator(af, seed=0)
    w = af.hover_speed_rad_s()
    sim.reset(pos_ned_m=(0.0, 0.0, -5000.0), rotor_speed_rad_s=[w] * 4)
    return sim, [w] * 4


@contextmanager
def _pong_link():
    """A bare pymavlink echo (`_pong`) in its own process: yields (connected UDP socket,
    MAVLink packer/parser); tells it to quit and waits for it afterwards."""
    from pymavlink.dialects.v20 import common as mavlink
    p = _child("pong")
    try:
        port = int(p.stdout.readline())
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.connect(("127.0.0.1", port))
        mav = mavlink.MAVLink(None, 1, 51)
        mav.robust_parsing = True
        try:
            yield s, mav
        finally:
            s.send(b"q")
            s.close()
    finally:
        p.wait(5)


def pingpong_floor(seconds: float = 1.5) -> dict:
    """Bare pymavlink over UDP between two processes: HIL_SENSOR packed and sent, the
    answer received and parsed, nothing else. What no bridge can beat on this machine."""
    from pymavlink.dialects.v20 import common as mavlink
    with _pong_link() as (s, mav):
        n, t_end = 0, None
        t0 = time.perf_counter()
        while True:
            s.send(_sensor_msg(mavlink, n + 1).pack(mav))
            while not mav.parse_buffer(s.recv(65536)):
                pass
            n += 1
            if t_end is None:
                if n == 200:                    # warmed up: start counting
                    t0, n = time.perf_counter(), 0
                    t_end = t0 + seconds
            elif n % 100 == 0 and time.perf_counter() >= t_end:
                break
        rate = n / (time.perf_counter() - t0)
    return {"exchanges_per_s": round(rate, 1)}


def paced_floor(rate_hz: float = 250.0, seconds: float = 8.0) -> dict:
    """The least a paced bridge does per step, against the bare pong over UDP: pack and
    send HIL_SENSOR, one timed sleep to the next deadline (the answer arrives meanwhile),
    read and parse the answer, one simulator step. No logging, ground truth or GPS.
    CPU of this process per step: a bound no paced bridge on this machine gets under."""
    from pymavlink.dialects.v20 import common as mavlink
    sim, cmd = _bare_sim()
    with _pong_link() as (s, mav):
        dt, warm = 1.0 / rate_hz, 50
        n = max(warm + 50, int(seconds * rate_hz))
        t_next = time.monotonic()
        cpu0 = 0.0
        for k in range(n):
            if k == warm:
                cpu0 = process_cpu_s()
            s.send(_sensor_msg(mavlink, k + 1).pack(mav))
            t_next += dt
            time.sleep(max(0.0, t_next - time.monotonic()))
            while not mav.parse_buffer(s.recv(65536)):
                pass
            sim.step(dt, cmd)
        cpu = (process_cpu_s() - cpu0) / (n - warm)
    return {"cpu_us_per_step": round(cpu * 1e6, 1), "rate_hz": rate_hz, "steps": n - warm}


def lockstep_floor(seconds: float = 10.0, rate_hz: float = 250.0) -> dict:
    """The least a lockstep bridge does per step outside the wait, against the same
    PX4-like `peer` over TCP: HIL_SENSOR (and ground truth at the 200 Hz the peer asks
    for) built from the simulator's samples, packed and sent in one write; after the
    answer (polled as the scheduler polls, parsed), one simulator step. No routing, link
    health, output map, tlog, recording or housekeeping: what no bridge that steps this
    physics through pymavlink's framing gets under on this machine, now."""
    from pymavlink.dialects.v20 import common as mavlink
    from .hil import codec
    sim, cmd = _bare_sim()
    dt = 1.0 / rate_hz
    dt_us, state_every = int(round(dt * 1e6)), rate_hz / 200.0
    ls = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    ls.bind(("127.0.0.1", 0))
    ls.listen(1)
    p = _child("peer", f"tcpout://127.0.0.1:{ls.getsockname()[1]}")
    try:
        ls.settimeout(20.0)
        s, _ = ls.accept()
        s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        s.setblocking(False)
        mav = mavlink.MAVLink(None, 1, 51)
        mav.robust_parsing = True
        pc, warm = time.perf_counter, int(WARM_S * rate_hz)
        n = warm + int(seconds * rate_hz)
        wait = t0 = 0.0
        next_state = 0.0
        for k in range(n):
            if k == warm:
                wait, t0 = 0.0, pc()
            t_us = 1_000_000 + k * dt_us
            buf = codec.hil_sensor(t_us, sim.imu).pack(mav)
            if k >= next_state:
                next_state += state_every
                buf += codec.hil_state_quaternion(t_us, sim.truth).pack(mav)
            s.send(buf)
            tw = pc()
            answered = False
            while not answered:
                try:
                    data = s.recv(65536)
                except BlockingIOError:
                    if pc() - tw > 5.0:
                        raise RuntimeError(f"lockstep floor: the peer did not answer step {k} in 5 s")
                    if pc() - tw > 0.001:                # as the scheduler: poll 1 ms, then block
                        select.select([s], [], [], 1.0)
                    continue
                if not data:
                    raise RuntimeError(f"lockstep floor: the peer left at step {k}")
                for m in mav.parse_buffer(data) or ():
                    answered = answered or m.get_type() == "HIL_ACTUATOR_CONTROLS"
            wait += pc() - tw
            sim.step(dt, cmd)
        steps = n - warm
        wall = pc() - t0
        s.close()
    finally:
        ls.close()
        stop_process(p, 5.0)
    return {"own_work_us_per_step": round((wall - wait) / steps * 1e6, 1),
            "exchanges_per_s": round(steps / wall, 1), "steps": steps}


def _period_stats(errs_s: list, rate_hz: float, seconds: float, spin_margin_s: float) -> dict:
    """p50/p99/max |period error|, steps later than a period and the longest (periods)."""
    e = sorted(abs(x) for x in errs_s)
    if not e:
        return {"rate_hz": rate_hz, "seconds": seconds, "steps": 0}
    period = 1.0 / rate_hz
    late = [x for x in e if x > period]
    return {"rate_hz": rate_hz, "seconds": seconds, "steps": len(e),
            "period_err_p50_us": round(e[len(e) // 2] * 1e6, 1),
            "period_err_p99_us": round(e[int(0.99 * (len(e) - 1))] * 1e6, 1),
            "period_err_max_us": round(e[-1] * 1e6, 1), "overruns": len(late),
            "longest_overrun_periods": round(late[-1] / period, 2) if late else 0.0,
            "spin_margin_us": round(spin_margin_s * 1e6, 1)}


def wakeup_floor(rate_hz: float, seconds: float, margin_s: float = 200e-6) -> dict:
    """A loop that does nothing but keep deadlines: sleep to `margin_s` before each, spin the
    rest (the scheduler's longest spin). Its lateness is the OS's and the VM's alone: no
    loop that sleeps and spins at most that long keeps time better on this machine, now."""
    from .clock import Clock
    Clock.precise_wakeups()                    # as the scheduler does
    sleep, mono = time.sleep, time.monotonic
    period = 1.0 / rate_hz
    n = int(seconds * rate_hz)
    errs = []
    t = mono()
    for _ in range(n):
        t += period
        d = t - margin_s - mono()
        if d > 20e-6:
            sleep(d)
        now = mono()
        while now < t:
            now = mono()
        errs.append(now - t)
        if now - t > 10 * period:              # fell far behind: do not try to catch up
            t = now
    return _period_stats(errs, rate_hz, seconds, margin_s)


def mem_floor(rate_hz: float = 400.0, seconds: float = 10.0) -> dict:
    """The in-process loop's unavoidable work and nothing else: a simulator step, HIL_SENSOR
    built, packed and parsed with pymavlink, the KK-2's control law (armed, flying),
    HIL_ACTUATOR_CONTROLS built, packed and parsed, rotor speeds from it. No router, link
    health, output map, sticks message, ground truth, telemetry or tlog: what no
    in-process loop through pymavlink's framing can beat on this machine."""
    from pymavlink.dialects.v20 import common as mavlink
    from .hil import codec
    from .kk2.control import Kk2
    sim, cmd = _bare_sim()
    speed = sim.airframe.throttle_to_speed

    class Frames(list):
        write = list.append

    to_fc, to_sim = Frames(), Frames()
    bridge, board = mavlink.MAVLink(to_fc, 1, 51), mavlink.MAVLink(to_sim, 1, 1)
    rx_fc, rx_sim = mavlink.MAVLink(None), mavlink.MAVLink(None)
    rx_fc.robust_parsing = rx_sim.robust_parsing = True
    kk = Kk2()
    dt_us = int(round(1e6 / rate_hz))
    dt, arm_steps = dt_us * 1e-6, int(rate_hz)        # rudder right for 1 s arms it (0.64 s hold)
    zeros = [0.0] * 12
    hil_sensor, actuators, parse_fc, parse_sim = (codec.hil_sensor, mavlink.MAVLink_hil_actuator_controls_message,
                                                  rx_fc.parse_char, rx_sim.parse_char)
    n = int(seconds * rate_hz)
    clock = time.perf_counter
    t0 = clock()
    for k in range(arm_steps + n):
        if k % 8 == 0:                                 # the receiver's 50 Hz frames
            kk.receive(k * dt, [1500, 1500, 1000, 2000, 0] if k < arm_steps else [1500, 1500, 1500, 1500, 0])
        if k == arm_steps:
            t0 = clock()
        sim.step(dt, cmd)
        bridge.send(hil_sensor(k * dt_us, sim.imu))
        m = parse_fc(to_fc.pop())
        outs = kk.loop(m.time_usec * 1e-6, (m.xgyro, m.ygyro, m.zgyro), (m.xacc, m.yacc, m.zacc))
        board.send(actuators(m.time_usec, outs + zeros, 129, 1))
        c = parse_sim(to_sim.pop()).controls
        cmd = [speed(c[0]), speed(c[1]), speed(c[2]), speed(c[3])]
    return {"exchanges_per_s": round(n / (clock() - t0), 1), "armed": kk.armed}


def peer(url: str, throttle: float = ECHO_THROTTLE) -> None:
    """A PX4-like controller (own process): heartbeat, SET_MESSAGE_INTERVAL for ground
    truth at 200 Hz as PX4 SITL asks, then one armed HIL_ACTUATOR_CONTROLS per HIL_SENSOR
    with its time_usec. Blocks in select between messages; ends when the link closes."""
    import select
    from pymavlink.dialects.v20 import common as mavlink
    from .link import Link, open_port
    for _ in range(500):
        port = open_port(url)
        if port.connected:
            break
        port.close()
        time.sleep(0.01)
    link = Link(port, system_id=1, component_id=1)
    link.send(mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4,
                                                PX4_ARMED, 0, mavlink.MAV_STATE_ACTIVE, 3))
    link.send(mavlink.MAVLink_command_long_message(0, 0, 511, 0, 115, 5000, 0, 0, 0, 0, 0))
    controls = [throttle] * 4 + [0.0] * 12
    while True:
        msgs = link.poll()
        if not msgs:
            fd = port.fileno()
            if fd < 0:                       # the bridge closed the link: done
                return
            select.select([fd], [], [], 0.5)
            continue
        for m in msgs:
            if m.get_type() == "HIL_SENSOR":
                link.send(mavlink.MAVLink_hil_actuator_controls_message(m.time_usec, controls, PX4_ARMED, 1))


def process_cpu_s() -> float:
    """CPU time of this process, all threads (s). Linux: the scheduler's exact run time
    (/proc/self/task/*/schedstat, ns); the tick-sampled process_time() misjudges a
    loop that wakes on the timer tick. Elsewhere: process_time()."""
    try:
        tot = 0
        for t in os.listdir("/proc/self/task"):
            with open(f"/proc/self/task/{t}/schedstat") as f:
                tot += int(f.read().split()[0])
        return tot * 1e-9
    except (OSError, ValueError, IndexError):
        return time.process_time()


class _CpuMeter:
    """An observer: CPU of this process and of `pids` (the recorder's process), wall time
    and the scheduler's wait for answers (`timing`), from the first step after the warm-up
    to the last. CPU is read at those two points only (`finish` after the run), so
    measuring costs the loop nothing per step."""

    def __init__(self, warmup_steps: int = 0):
        self.steps = 0
        self.warmup = warmup_steps           # not counted: start-up (the recorder's Rerun import)
        self.pids: list[int] = []
        self.timing = None                   # the scheduler's Timing: wait for answers (lockstep)
        self.cpu0 = self.cpu1 = self.wall0 = self.wall1 = self.wait0 = self.wait1 = 0.0
        self.own0 = self.own1 = 0.0
        self._cpu_steps = 0

    def _read(self) -> tuple[float, float]:
        own = process_cpu_s()
        return own, own + sum(_cpu_s(p) for p in self.pids)

    def step(self, sample) -> None:
        if self.warmup:
            self.warmup -= 1
            return
        wait = self.timing.wait_s if self.timing is not None else 0.0
        if not self.steps:
            (self.own0, self.cpu0), self.wall0, self.wait0 = self._read(), time.perf_counter(), wait
        self.steps += 1
        self.wall1, self.wait1 = time.perf_counter(), wait

    def finish(self) -> None:
        """The CPU read at the end of the run (the steps up to the last one seen)."""
        if self.steps:
            (self.own1, self.cpu1), self._cpu_steps = self._read(), self.steps

    def _per_step(self, c0: float, c1: float) -> float | None:
        n = self._cpu_steps - 1
        return round((c1 - c0) / n * 1e6, 1) if n > 0 else None

    @property
    def cpu_us_per_step(self) -> float | None:
        """The bridge's CPU per step: its process and its recorder's."""
        return self._per_step(self.cpu0, self.cpu1)

    @property
    def loop_cpu_us_per_step(self) -> float | None:
        """The loop's process alone."""
        return self._per_step(self.own0, self.own1)

    @property
    def own_work_us_per_step(self) -> float | None:
        """Wall time per step outside the wait for the controller's answer (us)."""
        n = self.steps - 1
        return round(((self.wall1 - self.wall0) - (self.wait1 - self.wait0)) / n * 1e6, 1) if n > 0 else None


def bridge_vs_peer(rate_hz: float, seconds: float, *, lockstep: bool, speed, log_dir: Path | None,
                   logging: bool = True) -> tuple:
    """A px4-sitl bridge in this process against `peer` in another, over TCP. Runs for
    `seconds` of simulated time plus WARM_S of start-up that the CPU and timing figures
    leave out (the recorder's process importing Rerun); returns (session, cpu meter)."""
    from .session import SessionConfig, build_session
    port = _free_tcp_port()
    rec = None
    if logging and log_dir is not None:        # the recorder as `hil` runs it: its own process
        from .record.process import process_factory
        rec = process_factory(scenario="perf")
    meter = _CpuMeter(warmup_steps=int(WARM_S * rate_hz))
    cfg = SessionConfig("px4-sitl", link_url=f"tcpin://127.0.0.1:{port}", rate_hz=rate_hz, lockstep=lockstep,
                        speed=speed, log_dir=log_dir if logging else None, tag="perf",
                        connect_timeout_s=20.0)
    sess = build_session(cfg, recorder_factory=rec, observers=[meter])
    meter.timing = sess.scheduler.timing
    pid = getattr(sess.recorder, "pid", None)      # paced: the recorder's own process
    if pid is not None:
        meter.pids.append(pid)
    p = _child("peer", f"tcpout://127.0.0.1:{port}")
    try:
        sess.scheduler.run(duration_s=seconds + WARM_S)
        meter.finish()
    finally:
        sess.close()
        try:
            p.wait(5)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()
    return sess, meter


def _timing(sess, rate_hz: float, seconds: float) -> dict:
    """Period errors of the steps after the start-up the CPU meter also leaves out."""
    tm = sess.scheduler.timing
    return _period_stats(tm.period_err_s[int(WARM_S * rate_hz):], rate_hz, seconds, tm.spin_margin_s)


def paced(rate_hz: float, seconds: float, lockstep: bool, log_dir: Path) -> dict:
    """Paced at 1x against the peer, full logging (tlog + recording): CPU per step and timing."""
    sess, meter = bridge_vs_peer(rate_hz, seconds, lockstep=lockstep, speed=1.0, log_dir=log_dir)
    out = {"cpu_us_per_step": meter.cpu_us_per_step, "loop_cpu_us_per_step": meter.loop_cpu_us_per_step,
           "steps": meter.steps,
           "cpu_pct_core": round(meter.cpu_us_per_step * rate_hz / 1e4, 2) if meter.steps > 1 else None}
    if not lockstep:
        out.update(_timing(sess, rate_hz, seconds))
    return out


def realtime(rate_hz: float, seconds: float, log_dir: Path) -> dict:
    """Real-time pacing quality against the peer in another process, logging on."""
    sess, meter = bridge_vs_peer(rate_hz, seconds, lockstep=False, speed=1.0, log_dir=log_dir)
    return {**_timing(sess, rate_hz, seconds), "cpu_us_per_step": meter.cpu_us_per_step}


def lockstep_max(seconds: float, log_dir: Path, runs: int = 3) -> dict:
    """Lockstep as fast as it goes against the peer: the bridge's own work per step (wall
    time outside the wait for the answer, after the warm-up), median of `runs`."""
    own, cpu, rate = [], [], []
    for _ in range(runs):
        sess, meter = bridge_vs_peer(250.0, max(seconds, 0.5), lockstep=True, speed=None, log_dir=log_dir)
        own.append(meter.own_work_us_per_step)
        cpu.append(meter.cpu_us_per_step)
        rate.append((meter.steps - 1) / (meter.wall1 - meter.wall0))
    return {"own_work_us_per_step": round(statistics.median(own), 1),
            "own_work_min_us": round(min(own), 1),
            "cpu_us_per_step": round(statistics.median(cpu), 1),
            "exchanges_per_s": round(statistics.median(rate), 1), "runs": runs, "logging": True}


def closed_loop(rate_hz: float, seconds: float, log_dir: Path, runs: int = 3, progress=None) -> dict:
    """`fly` in lockstep: UDP (KK-2 in its own process) with a bare ping-pong floor beside
    each run, and mem (one process) with its bare-work floor beside, `runs` of each, medians."""
    from .fly import fly
    udp, floor, mem, mem_fl = [], [], [], []
    for k in range(runs):
        if progress:
            progress(f"closed loop {int(rate_hz)} Hz, run {k + 1}/{runs}: ping-pong floor")
        floor.append(pingpong_floor()["exchanges_per_s"])
        if progress:
            progress(f"closed loop {int(rate_hz)} Hz, run {k + 1}/{runs}: UDP")
        udp.append(fly("hover", link="udp", log_dir=log_dir, recorder=False, rate_hz=rate_hz,
                       duration_s=seconds)["exchanges_per_s"])
        if progress:
            progress(f"closed loop {int(rate_hz)} Hz, run {k + 1}/{runs}: mem")
        mem.append(fly("hover", link="mem", log_dir=log_dir, recorder=False, rate_hz=rate_hz,
                       duration_s=seconds)["exchanges_per_s"])
        mem_fl.append(mem_floor(rate_hz, seconds)["exchanges_per_s"])
    u, f = statistics.median(udp), statistics.median(floor)
    m, mf = statistics.median(mem), statistics.median(mem_fl)
    return {f"udp_{int(rate_hz)}hz": {"exchanges_per_s": u, "runs": udp, "floor_exchanges_per_s": f,
                                      "floor_runs": floor, "ratio_to_floor": round(u / f, 3) if f else None},
            f"mem_{int(rate_hz)}hz": {"exchanges_per_s": m, "runs": mem, "floor_exchanges_per_s": mf,
                                      "floor_runs": mem_fl, "ratio_to_floor": round(m / mf, 3) if mf else None}}


class _Timed:
    """An observer that times another one (and, for a recorder's process, reads its CPU from
    the first step, after its start-up)."""

    def __init__(self, inner):
        self.inner, self.spent_s, self.steps = inner, 0.0, 0
        self.child_cpu0 = None

    def wait_ready(self) -> None:
        self.inner.wait_ready()

    def step(self, sample) -> None:
        if self.child_cpu0 is None:
            self.child_cpu0 = _cpu_s(self.inner.pid)
        t0 = time.perf_counter()
        self.inner.step(sample)
        self.spent_s += time.perf_counter() - t0
        self.steps += 1


def logging_cost(steps: int, log_dir: Path) -> dict:
    """On a real closed-loop flight in this process, recording as `hil` does it: what it costs
    the loop per step (each step's row, batches handed to the recorder's process, and the
    close, which waits for the file), the recorder process's CPU per step after its start-up,
    and the size per flight-minute."""
    import resource
    from .fly import fly
    from .record.process import RecorderProcess
    from .sim.airframe import load_airframe
    path = log_dir / "perf.rrd"
    ru0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    rec = _Timed(RecorderProcess(path, load_airframe(), meta={"perf": True}))
    s = fly("sticks-3d", link="mem", log_dir=None, recorder=False, rate_hz=400.0,
            duration_s=steps / 400.0, observers=[rec])
    t0 = time.perf_counter()
    rec.inner.close()                     # waits for the recorder's process to finish the file
    spent = rec.spent_s + time.perf_counter() - t0
    ru1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    child_s = ru1.ru_utime + ru1.ru_stime - ru0.ru_utime - ru0.ru_stime - (rec.child_cpu0 or 0.0)
    minutes = s["sim_duration_s"] / 60.0
    n = max(1, rec.steps)
    return {"us_per_step": round(spent / n * 1e6, 2), "steps": rec.steps,
            "loop_only_us_per_step": round(rec.spent_s / n * 1e6, 2),
            "recorder_process_cpu_us_per_step": round(child_s / n * 1e6, 2),
            "mb_per_flight_minute": round(path.stat().st_size / 1e6 / minutes, 2)}


def _cpu_s(pid: int) -> float:
    """CPU time of a process, all threads (s): the scheduler's run time in ns (exact),
    else utime + stime in clock ticks."""
    try:
        tot = 0
        for t in os.listdir(f"/proc/{pid}/task"):
            with open(f"/proc/{pid}/task/{t}/schedstat") as f:
                tot += int(f.read().split()[0])
        return tot * 1e-9
    except (OSError, ValueError, IndexError):
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _children(pid: int) -> list[int]:
    """Direct children of a process (its recorder, its KK-2)."""
    out = []
    try:
        for t in os.listdir(f"/proc/{pid}/task"):
            with open(f"/proc/{pid}/task/{t}/children") as f:
                out += [int(c) for c in f.read().split()]
    except OSError:
        pass
    return out


def _recorder_of(pid: int) -> list[int]:
    """The recorder process among a bridge's children."""
    out = []
    for c in _children(pid):
        try:
            with open(f"/proc/{c}/cmdline", "rb") as f:
                if b"xquad_hil.record.process" in f.read():
                    out.append(c)
        except OSError:
            pass
    return out


def _idle_pct(pid: int, seconds: float) -> float | None:
    """CPU of a process and its recorder (% of one core) over `seconds`."""
    pids = [pid, *_recorder_of(pid)]
    try:
        c0, t0 = sum(_cpu_s(p) for p in pids), time.perf_counter()
        time.sleep(seconds)
        return round((sum(_cpu_s(p) for p in pids) - c0) / (time.perf_counter() - t0) * 100, 3)
    except OSError:
        return None


def hil_startup(log_dir: Path, runs: int = 3, idle_s: float = 3.0) -> tuple[dict, float | None]:
    """Time from starting `xquad-hil hil --profile px4-sitl` (recording on) until its TCP
    link accepts and sends the first heartbeat; then its CPU while it waits for PX4."""
    ts, idle = [], None
    for k in range(runs):
        port = _free_tcp_port()
        t0 = time.perf_counter()
        p = subprocess.Popen([sys.executable, "-m", "xquad_hil", "hil", "--profile", "px4-sitl", "--link",
                              f"tcpin://127.0.0.1:{port}", "--log-dir", str(log_dir)],
                             stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            got = None
            while got is None and time.perf_counter() - t0 < 10 and p.poll() is None:
                try:
                    c = socket.create_connection(("127.0.0.1", port), timeout=1.0)
                except OSError:
                    time.sleep(0.002)
                    continue
                c.settimeout(5.0)
                try:
                    if c.recv(1):
                        got = time.perf_counter() - t0
                except OSError:
                    pass
                c.close()
            if got is not None:
                ts.append(got)
            if k == runs - 1:
                time.sleep(1.0)              # the recorder finishes starting in the background
                idle = _idle_pct(p.pid, idle_s)
        finally:
            stop_process(p)
    return {"hil_answering_s": round(statistics.median(ts), 3) if ts else None,
            "hil_runs_s": [round(t, 3) for t in ts]}, idle


def kk2_idle(idle_s: float = 3.0) -> float | None:
    """CPU of `xquad-hil kk2` waiting for a bridge that never comes (% of one core)."""
    host, port = _free_udp_addr()
    p = subprocess.Popen([sys.executable, "-m", "xquad_hil", "kk2", "--link", f"udpout://{host}:{port}"],
                         stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        time.sleep(1.0)
        return _idle_pct(p.pid, idle_s)
    finally:
        stop_process(p)


def help_time() -> float:
    ts = []
    for _ in range(5):
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "xquad_hil", "--help"], stdout=subprocess.DEVNULL, check=True)
        ts.append(time.perf_counter() - t0)
    return round(statistics.median(ts), 3)


def memory(minutes: float, log_dir: Path) -> dict:
    """Peak and early/late RSS of a `fly` of that many simulated minutes (its process and its
    recorder's, summed)."""
    sc = log_dir / "perf-long.toml"
    sc.write_text(f'name = "perf-long"\nduration_s = {minutes * 60.0}\ncontroller = "kk2"\nself_level = true\n'
                  '[altitude_hold]\nkp_1_s = 1.0\nmax_rate_m_s = 1.0\nkv = 0.15\nki = 0.05\n'
                  '[[step]]\nt_s = 0.0\ngesture = "arm"\n[[step]]\nt_s = 1.5\nthrottle = "hold"\n'
                  'target_down_m = -2.0\n')
    p = subprocess.Popen([sys.executable, "-m", "xquad_hil", "fly", "--scenario", str(sc), "--log-dir",
                          str(log_dir), "--json"], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
    samples = []
    peaks: dict[int, float] = {}          # the bridge's and its recorder's own peaks
    while p.poll() is None:
        rss = 0.0
        for pid in (p.pid, *_recorder_of(p.pid)):
            try:
                with open(f"/proc/{pid}/status") as f:
                    for line in f:
                        if line.startswith("VmRSS:"):
                            rss += int(line.split()[1]) / 1024
                        elif line.startswith("VmHWM:"):
                            peaks[pid] = max(peaks.get(pid, 0.0), int(line.split()[1]) / 1024)
            except OSError:
                pass
        samples.append(rss)
        time.sleep(0.25)
    peak = sum(peaks.values())
    p.communicate()
    k = max(1, len(samples) // 5)
    return {"flight_minutes": minutes, "peak_rss_mb": round(peak, 1) if peak else None,
            "rss_first_fifth_mb": round(max(samples[:k]), 1) if samples else None,
            "rss_last_fifth_mb": round(max(samples[-k:]), 1) if samples else None}


def serial_capacity(baud: int, codec: dict, gps_hz: float = 10.0, rate_hz: float = 250.0) -> dict:
    """Highest sensor rate a serial line can carry: bytes each way per step against baud/10."""
    cap = baud / 10.0
    up = codec["hil_sensor_bytes"] + 49 * gps_hz / rate_hz + 20 / rate_hz   # + HIL_GPS, heartbeats
    down = codec["hil_actuator_bytes"]
    worst = max(up, down)
    return {"baud": baud, "line_bytes_s": cap, "bytes_per_step_to_fc": round(up, 1),
            "bytes_per_step_from_fc": down, "max_sensor_rate_hz": int(cap / worst)}


def machine() -> dict:
    try:
        load = [round(x, 2) for x in os.getloadavg()]
    except OSError:
        load = None
    return {"cpus": os.cpu_count(), "load_avg_1_5_15": load, "python": sys.version.split()[0]}


def run(args, progress: Progress | None = None) -> dict:
    progress = progress or Progress(False)
    progress.total = 13
    tmp = Path(tempfile.mkdtemp(prefix="xquad-perf-"))
    res = {"machine_before": machine()}
    progress.step("dynamics, sensors and codec costs")
    res["sim"], res["codec"] = sim_costs(), codec_costs()
    progress.step("loopback round trips (udp, tcp, pty)")
    res["round_trip"] = round_trips(args.round_trips)     # forks: before any thread starts
    progress.step("closed loop 400 Hz: floor, UDP, mem")
    res["closed_loop"] = closed_loop(400.0, args.loop_seconds, tmp, args.loop_runs, progress)
    progress.step("lockstep as fast as it goes, against a PX4-like peer, and its floor")
    res["lockstep"] = lockstep_max(args.loop_seconds / 2, tmp, args.loop_runs)
    res["lockstep"]["floor"] = lockstep_floor(args.loop_seconds / 2)
    progress.step(f"paced 1x, 250 Hz, logging on: lockstep ({args.rt_seconds:g} s)")
    res["paced"] = {"lockstep_250hz": paced(250.0, args.rt_seconds, True, tmp)}
    progress.step(f"paced 1x, 250 Hz, logging on: real time ({args.rt_seconds:g} s)")
    res["paced"]["realtime_250hz"] = rt250 = paced(250.0, args.rt_seconds, False, tmp)
    res["paced"]["floor_250hz"] = paced_floor(250.0, min(args.rt_seconds, 10.0))
    res["realtime"] = {"250hz": {k: v for k, v in rt250.items() if k not in ("cpu_pct_core",)}}
    progress.step(f"real time 1 kHz ({args.rt_long_seconds:g} s)")
    res["realtime"]["1000hz"] = realtime(1000.0, args.rt_long_seconds, tmp)
    progress.step("real-time floors: a loop that only keeps deadlines (250 Hz, 1 kHz)")
    res["realtime"]["floor_250hz"] = wakeup_floor(250.0, args.rt_seconds)
    res["realtime"]["floor_1000hz"] = wakeup_floor(1000.0, args.rt_long_seconds)
    progress.step("recorder cost and size")
    res["logging"] = logging_cost(args.log_steps, tmp)
    progress.step("start-up and idle CPU (hil, kk2)")
    res["startup"], hil_idle = hil_startup(tmp, idle_s=args.idle_seconds)
    res["startup"]["help_s"] = help_time()
    res["idle"] = {"hil_cpu_pct": hil_idle, "kk2_cpu_pct": kk2_idle(args.idle_seconds),
                   "seconds": args.idle_seconds}
    progress.step("direct flight (fly --link direct, KK-2, 400 Hz) and its floor")
    from .perf_direct import direct_flight
    res["direct"] = direct_flight(args.loop_runs)
    progress.step(f"memory of a {args.memory_minutes:g}-minute flight")
    res["memory"] = memory(args.memory_minutes, tmp)
    progress.step("done")
    res["serial"] = serial_capacity(args.baud, res["codec"])
    res["machine_after"] = machine()
    res["verdicts"] = verdicts(res)
    progress.done()
    return res


# -- the report -------------------------------------------------------------------------
def _fmt(x) -> str:
    if x is None:
        return "-"
    if isinstance(x, float) and (abs(x) >= 100 or x == int(x)):
        return f"{x:,.0f}"
    if isinstance(x, float):
        return f"{x:.3g}" if abs(x) < 10 else f"{x:.1f}"
    return str(x)


def verdict_line(v: dict) -> str:
    u = v["unit"]
    unit = "" if not u else u if u.startswith("/") else f" {u}"
    if v["met"] is None:
        word = "not measured"
    elif v["met"]:
        word = "met" if "note" not in v else "met by floor"
    elif v.get("floor_met") is False:
        word = f"MISSED; floor {_fmt(v['floor'])} too"
    else:
        word = f"MISSED by {_fmt(abs(v['margin']))}{unit.strip() if unit.startswith('/') else unit}"
    return f"  {v['what'][:34]:34s} {_fmt(v['figure']):>7s} {v['op']:>2s} {_fmt(v['target']):>6s}{unit:6s} {word}"


def table(r: dict) -> str:
    s, c, L = r["sim"], r["codec"], []
    L.append(f"dynamics step                 {s['dynamics_us']:8.2f} us   (sensors {s['sensors_us']:.2f} us, "
             f"whole sim.step {s['sim_step_us']:.2f} us)")
    L.append(f"HIL_SENSOR pack / parse       {c['hil_sensor_pack_us']:8.2f} / {c['hil_sensor_parse_us']:.2f} us")
    L.append(f"HIL_ACTUATOR pack / parse     {c['hil_actuator_pack_us']:8.2f} / {c['hil_actuator_parse_us']:.2f} us")
    for k, v in r["round_trip"].items():
        L.append(f"round trip {k:4s}               {v['median_us']:8.1f} us median, {v['p99_us']:.1f} us p99")
    for k, v in r["closed_loop"].items():
        runs = ", ".join(f"{x:.0f}" for x in v["runs"])
        L.append(f"closed loop {k:9s}         {v['exchanges_per_s']:8.0f} exchanges/s (runs {runs})")
        if "floor_exchanges_per_s" in v:
            what = "bare pymavlink ping-pong " if k.startswith("udp") else "bare work (see mem_floor)"
            L.append(f"  {what}    {v['floor_exchanges_per_s']:8.0f} exchanges/s: "
                     f"loop at {v['ratio_to_floor']} of it")
    ls = r["lockstep"]
    L.append(f"lockstep max, PX4-like peer   {ls['own_work_us_per_step']:8.1f} us/step own work outside the wait "
             f"(CPU {ls['cpu_us_per_step']} us/step, {ls['exchanges_per_s']:.0f}/s)")
    if "floor" in ls:
        L.append(f"  floor: bare pymavlink + physics {ls['floor']['own_work_us_per_step']:5.1f} us/step own work "
                 f"(HIL_SENSOR and ground truth packed and sent, one physics step)")
    for k, v in r["paced"].items():
        if k.startswith("floor"):
            L.append(f"  floor: bare pymavlink + physics {_fmt(v['cpu_us_per_step']):>5s} us CPU/step "
                     f"(one sleep, send, read per step)")
            continue
        L.append(f"paced 1x {k:15s}      {_fmt(v['cpu_us_per_step']):>8s} us CPU/step "
                 f"({_fmt(v['cpu_pct_core'])} % of a core, logging on)")
    for k, v in r["realtime"].items():
        if not v.get("steps"):
            L.append(f"real time {k:6s}  no steps")
            continue
        if k.startswith("floor"):
            L.append(f"  floor {k[6:]:6s} (a loop that only keeps deadlines): p99 {v['period_err_p99_us']} us, "
                     f"{v['overruns']} overruns, max {v['period_err_max_us']} us")
            continue
        L.append(f"real time {k:6s}  |period error| p50 {v['period_err_p50_us']} us, p99 {v['period_err_p99_us']} "
                 f"us, max {v['period_err_max_us']} us, {v['overruns']} overruns (longest "
                 f"{v['longest_overrun_periods']} periods), spin {v['spin_margin_us']} us, over {v['seconds']} s")
    g = r["logging"]
    L.append(f"logging                       {g['us_per_step']:8.2f} us/step in the loop (close included), recorder process "
             f"{_fmt(g.get('recorder_process_cpu_us_per_step'))} us/step, {g['mb_per_flight_minute']} MB "
             f"per flight-minute at 400 Hz")
    st = r["startup"]
    L.append(f"hil start to answering        {_fmt(st['hil_answering_s']):>8s} s   (--help {st['help_s']} s)")
    i = r["idle"]
    L.append(f"idle CPU                      hil {_fmt(i['hil_cpu_pct'])} %, kk2 {_fmt(i['kk2_cpu_pct'])} % "
             f"of a core over {i['seconds']} s")
    m = r["memory"]
    L.append(f"memory, {m['flight_minutes']} min flight      peak {m['peak_rss_mb']} MB, "
             f"RSS first/last fifth {m['rss_first_fifth_mb']} / {m['rss_last_fifth_mb']} MB")
    if "direct" in r:
        from .perf_direct import table_lines
        L += table_lines(r["direct"])
    sc = r["serial"]
    L.append(f"serial {sc['baud']} baud          {sc['bytes_per_step_to_fc']} B/step to FC, "
             f"{sc['bytes_per_step_from_fc']} B/step back: max {sc['max_sensor_rate_hz']} Hz sensor rate")
    mb, ma = r.get("machine_before", {}), r.get("machine_after", {})
    if mb:
        L.append(f"machine                       {mb.get('cpus')} CPUs, load average {mb.get('load_avg_1_5_15')} "
                 f"before, {ma.get('load_avg_1_5_15')} after")
    vs = r.get("verdicts") or verdicts(r)
    n_missed = sum(1 for v in vs if v["met"] is False)
    L.append("")
    L.append(f"targets: {len(vs) - n_missed} of {len(vs)} met" + (f", {n_missed} missed" if n_missed else ""))
    L += [verdict_line(v) for v in vs]
    return "\n".join(L)


def main(argv: list[str]) -> int:
    """Children: `python -m xquad_hil.perf peer URL` and `python -m xquad_hil.perf pong`."""
    if argv[:1] == ["peer"]:
        peer(argv[1])
        return 0
    if argv[:1] == ["pong"]:
        _pong(sys.stdout)
        return 0
    print("usage: python -m xquad_hil.perf peer URL | pong (helpers of `xquad-hil perf`)", file=sys.stderr)
    return 2


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
