"""This machine's floors: the same work as a figure with nothing but what cannot be left
out. A bound no implementation gets under here, now; never a target. The step's own
messages go through the bridge's framing (pymavlink, with `link.fastpath` for HIL_SENSOR,
HIL_STATE_QUATERNION and HIL_ACTUATOR_CONTROLS), so no bridge beats its floor by framing."""
from __future__ import annotations

import select
import socket
import time

from ..link.fastpath import take_actuators
from ..proc import stop_process
from .meters import WARM_S, period_stats, process_cpu_s
from .peers import child, pong_link, sensor_msg


def bare_sim():
    """The physics alone, airborne (5 km up: a 10 s fall stays clear of the ground)."""
    from ..sim.airframe import load_airframe
    from ..sim.simulator import Simulator
    af = load_airframe()
    sim = Simulator(af, seed=0)
    w = af.hover_speed_rad_s()
    sim.reset(pos_ned_m=(0.0, 0.0, -5000.0), rotor_speed_rad_s=[w] * 4)
    return sim, [w] * 4


def pingpong_floor(seconds: float = 1.5) -> dict:
    """Bare framing over UDP between two processes (the pong: pymavlink): HIL_SENSOR packed
    and sent, the answer received and parsed, nothing else. What no bridge can beat on this
    machine."""
    from pymavlink.dialects.v20 import common as mavlink
    with pong_link() as (s, mav):
        n, t_end = 0, None
        t0 = time.perf_counter()
        while True:
            s.send(sensor_msg(mavlink, n + 1).pack(mav))
            while not take_actuators(s.recv(65536), []):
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
    sim, cmd = bare_sim()
    with pong_link() as (s, mav):
        dt, warm = 1.0 / rate_hz, 50
        n = max(warm + 50, int(seconds * rate_hz))
        t_next = time.monotonic()
        cpu0 = 0.0
        for k in range(n):
            if k == warm:
                cpu0 = process_cpu_s()
            s.send(sensor_msg(mavlink, k + 1).pack(mav))
            t_next += dt
            time.sleep(max(0.0, t_next - time.monotonic()))
            while not take_actuators(s.recv(65536), []):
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
    physics through this framing gets under on this machine, now."""
    from pymavlink.dialects.v20 import common as mavlink
    from ..hil import codec
    sim, cmd = bare_sim()
    dt = 1.0 / rate_hz
    dt_us, state_every = int(round(dt * 1e6)), rate_hz / 200.0
    ls = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    ls.bind(("127.0.0.1", 0))
    ls.listen(1)
    p = child("peer", f"tcpout://127.0.0.1:{ls.getsockname()[1]}")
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
                got: list = []
                rest = data[take_actuators(data, got):]          # the peer's first reads: heartbeat too
                answered = answered or bool(got) or any(m.get_type() == "HIL_ACTUATOR_CONTROLS"
                                                        for m in (mav.parse_buffer(rest) or ()) if rest)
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


def wakeup_floor(rate_hz: float, seconds: float, margin_s: float = 200e-6) -> dict:
    """A loop that does nothing but keep deadlines: sleep to `margin_s` before each, spin the
    rest (the scheduler's longest spin). Its lateness is the OS's and the VM's alone: no
    loop that sleeps and spins at most that long keeps time better on this machine, now."""
    from ..clock import Clock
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
        if now - t > period:                   # as the scheduler: skip the missed periods
            t += int((now - t) / period) * period
    out = period_stats(errs, rate_hz, seconds, margin_s)
    out["longest_stall_ms"] = round(max(errs, default=0.0) * 1e3, 2)
    return out


def mem_floor(rate_hz: float = 400.0, seconds: float = 10.0) -> dict:
    """The in-process loop's unavoidable work and nothing else: a simulator step, HIL_SENSOR
    built, packed and parsed (the KK-2's side with pymavlink), the KK-2's control law (armed, flying),
    HIL_ACTUATOR_CONTROLS built, packed and parsed, rotor speeds from it. No router, link
    health, output map, sticks message, ground truth, telemetry or tlog: what no
    in-process loop through this framing can beat on this machine."""
    from pymavlink.dialects.v20 import common as mavlink
    from ..hil import codec
    from ..kk2.control import Kk2
    sim, cmd = bare_sim()
    speed = sim.airframe.throttle_to_speed

    class Frames(list):
        write = list.append

    to_fc, to_sim = Frames(), Frames()
    bridge, board = mavlink.MAVLink(to_fc, 1, 51), mavlink.MAVLink(to_sim, 1, 1)
    rx_fc = mavlink.MAVLink(None)
    rx_fc.robust_parsing = True
    kk = Kk2()
    dt_us = int(round(1e6 / rate_hz))
    dt, arm_steps = dt_us * 1e-6, int(rate_hz)        # rudder right for 1 s arms it (0.64 s hold)
    zeros = [0.0] * 12
    hil_sensor, actuators, parse_fc = codec.hil_sensor, mavlink.MAVLink_hil_actuator_controls_message, rx_fc.parse_char
    got: list = []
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
        take_actuators(to_sim.pop(), got)
        c = got.pop().controls
        cmd = [speed(c[0]), speed(c[1]), speed(c[2]), speed(c[3])]
    return {"exchanges_per_s": round(n / (clock() - t0), 1), "armed": kk.armed}
