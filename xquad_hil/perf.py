"""`xquad-hil perf`: can this machine and this link hold the rate?

Every figure is measured here, now; nothing is a constant. Targets (issue 7):
dynamics + sensors <= 30 us per step; closed loop over UDP >= 6000 exchanges/s;
real time at 1 kHz p99 period error <= 200 us; logging <= 10 us per step and
<= 5 MB per flight-minute; `--help` <= 0.2 s; a 10-minute flight <= 300 MB.
"""
from __future__ import annotations

import os
import socket
import statistics
import subprocess
import sys
import tempfile
import time
import timeit
import tty
from pathlib import Path


def _us(f, n: int) -> float:
    f()
    return min(timeit.repeat(f, number=n, repeat=3)) / n * 1e6


def sim_costs(n: int = 5000) -> dict:
    from .sim.airframe import load_airframe
    from .sim.simulator import Simulator
    af = load_airframe()
    sim = Simulator(af, seed=0)
    w = af.hover_speed_rad_s()
    sim.reset(pos_ned_m=(0, 0, -50), rotor_speed_rad_s=[w] * 4)
    cmd = [w * 1.001, w, w * 0.999, w]
    from .sim.dynamics import state_vector
    tr = sim.truth
    m, x = sim.model, state_vector(tr.pos_ned_m, tr.vel_ned_m_s, tr.q_ned_frd, tr.omega_frd_rad_s)
    w0 = list(tr.rotor_speed_rad_s)
    dyn = _us(lambda: m.rk4(x, w0, cmd, 0.004, (0.0, 0.0, 0.0)), n)
    sens = _us(lambda: sim.sensors.imu(tr, 0.004), n)
    step = _us(lambda: sim.step(0.004, cmd), n)
    return {"dynamics_us": round(dyn, 2), "sensors_us": round(sens, 2), "sim_step_us": round(step, 2)}


def codec_costs(n: int = 5000) -> dict:
    from pymavlink.dialects.v20 import common as mavlink
    mav = mavlink.MAVLink(None, 1, 51)
    rx = mavlink.MAVLink(None)
    s = mavlink.MAVLink_hil_sensor_message(1, 0.1, 0.2, -9.8, 0.01, 0.02, 0.03, 0.2, 0.01, 0.4, 955.0, 0,
                                           488.0, 12.0, 0x1BFF, 0)
    a = mavlink.MAVLink_hil_actuator_controls_message(1, [0.5] * 4 + [0.0] * 12, 129, 1)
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


def round_trips(n: int = 2000, size: int = 74) -> dict:
    """Loopback round trip of one HIL_SENSOR-sized frame between two processes."""
    out = {}
    payload = b"\xfd" + b"x" * (size - 1)
    for kind in ("udp", "tcp", "pty"):
        if kind == "udp":
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            probe.bind(("127.0.0.1", 0))
            addr = probe.getsockname()
            probe.close()
            pid = os.fork()
            if pid == 0:
                _echo("udp", addr)
                os._exit(0)
            time.sleep(0.2)
            send, recv = (lambda d: s.sendto(d, addr)), (lambda: s.recv(65536))
        elif kind == "tcp":
            ls = socket.socket()
            ls.bind(("127.0.0.1", 0))
            ls.listen(1)
            addr = ls.getsockname()
            pid = os.fork()
            if pid == 0:
                _echo("tcp", addr)
                os._exit(0)
            s, _ = ls.accept()
            s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            send, recv = s.sendall, (lambda: s.recv(65536))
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
            send = lambda d: os.write(master, d)

            def recv():
                buf = b""
                while len(buf) < size:
                    buf += os.read(master, 65536)
                return buf
        ts = []
        for k in range(n + 50):
            t0 = time.perf_counter()
            send(payload)
            d = recv()
            while len(d) < size:
                d += recv()
            if k >= 50:
                ts.append(time.perf_counter() - t0)
        send(b"q")
        os.waitpid(pid, 0)
        ts.sort()
        out[kind] = {"median_us": round(ts[len(ts) // 2] * 1e6, 1), "p99_us": round(ts[int(0.99 * len(ts))] * 1e6, 1)}
        if kind == "pty":
            os.close(master)
            os.close(slave)
        else:
            s.close()
    return out


def closed_loop(rate_hz: float, seconds: float, log_dir: Path) -> dict:
    from .fly import fly
    s = fly("hover", link="udp", log_dir=log_dir, recorder=False, rate_hz=rate_hz, duration_s=seconds)
    return {"exchanges_per_s": s["exchanges_per_s"], "real_time_factor": s["real_time_factor"],
            "exchanges": s["exchanges"]}


class EchoController:
    """A PX4-like peer in this process: one HIL_ACTUATOR_CONTROLS per HIL_SENSOR, armed."""

    def __init__(self, throttle: float = 0.0):
        from pymavlink.dialects.v20 import common as mavlink
        self.mavlink = mavlink
        self.controls = [throttle] * 4 + [0.0] * 12
        self.sent_hb = False

    def handle(self, msg, link=None) -> list:
        mv = self.mavlink
        if msg.get_type() != "HIL_SENSOR":
            return []
        out = [] if self.sent_hb else [mv.MAVLink_heartbeat_message(2, 12, 129, 0, 4, 3)]
        self.sent_hb = True
        out.append(mv.MAVLink_hil_actuator_controls_message(msg.time_usec, self.controls, 129, 1))
        return out


def _echo_session(rate_hz: float, lockstep: bool, speed, log_dir: Path | None, recorder=None):
    from .link import Link, mem_pair
    from .session import SessionConfig, build_session
    a, b = mem_pair()
    cfg = SessionConfig("px4", lockstep=lockstep, speed=speed, rate_hz=rate_hz, log_dir=log_dir)
    sess = build_session(cfg, port=a, recorder_factory=recorder)
    peer = Link(b, system_id=1, component_id=1)
    sess.router.attach(peer, EchoController())
    peer.send(peer.mav.heartbeat_encode(2, 12, 129, 0, 4, 3))
    return sess


def realtime(rate_hz: float, seconds: float) -> dict:
    """The real-time scheduler against an in-process echo peer: pacing quality."""
    sess = _echo_session(rate_hz, lockstep=False, speed=1.0, log_dir=None)
    try:
        sess.scheduler.run(duration_s=seconds)
    finally:
        sess.close()
    tm = sess.scheduler.timing
    e = sorted(tm.period_err_s)
    period = 1.0 / rate_hz
    return {"rate_hz": rate_hz, "seconds": seconds, "steps": len(e),
            "period_err_p50_us": round(e[len(e) // 2] * 1e6, 1),
            "period_err_p99_us": round(e[int(0.99 * (len(e) - 1))] * 1e6, 1),
            "period_err_max_us": round(e[-1] * 1e6, 1), "overruns": tm.overruns,
            "longest_overrun_periods": round(tm.max_overrun_s / period, 2)}


class _Timed:
    """An observer that times another one."""

    def __init__(self, inner):
        self.inner, self.spent_s, self.steps = inner, 0.0, 0

    def step(self, sample) -> None:
        t0 = time.perf_counter()
        self.inner.step(sample)
        self.spent_s += time.perf_counter() - t0
        self.steps += 1


def logging_cost(steps: int, log_dir: Path) -> dict:
    """Recorder cost per step and size per flight-minute on a real closed-loop flight (in process)."""
    from .fly import fly
    from .record.recording import Recorder
    from .sim.airframe import load_airframe
    path = log_dir / "perf.rrd"
    rec = _Timed(Recorder(path, load_airframe(), meta={"perf": True}))
    s = fly("sticks-3d", link="mem", log_dir=None, recorder=False, rate_hz=400.0,
            duration_s=steps / 400.0, observers=[rec])
    t0 = time.perf_counter()
    rec.inner.close()
    spent = rec.spent_s + time.perf_counter() - t0
    minutes = s["sim_duration_s"] / 60.0
    return {"us_per_step": round(spent / max(1, rec.steps) * 1e6, 2), "steps": rec.steps,
            "mb_per_flight_minute": round(path.stat().st_size / 1e6 / minutes, 2)}


def startup() -> dict:
    ts = []
    for _ in range(5):
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "xquad_hil", "--help"], stdout=subprocess.DEVNULL, check=True)
        ts.append(time.perf_counter() - t0)
    return {"help_s": round(statistics.median(ts), 3)}


def memory(minutes: float, log_dir: Path) -> dict:
    """Peak and early/late RSS of a `fly` of that many simulated minutes (own process)."""
    sc = log_dir / "perf-long.toml"
    sc.write_text(f'name = "perf-long"\nduration_s = {minutes * 60.0}\ncontroller = "kk2"\nself_level = true\n'
                  '[altitude_hold]\nkp_1_s = 1.0\nmax_rate_m_s = 1.0\nkv = 0.15\nki = 0.05\n'
                  '[[step]]\nt_s = 0.0\ngesture = "arm"\n[[step]]\nt_s = 1.5\nthrottle = "hold"\n'
                  'target_down_m = -2.0\n')
    p = subprocess.Popen([sys.executable, "-m", "xquad_hil", "fly", "--scenario", str(sc), "--log-dir",
                          str(log_dir), "--json"], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
    samples = []
    while p.poll() is None:
        try:
            with open(f"/proc/{p.pid}/status") as f:
                for line in f:
                    if line.startswith("VmRSS:"):
                        samples.append(int(line.split()[1]) / 1024)
        except OSError:
            pass
        time.sleep(0.25)
    p.communicate()
    import resource
    peak = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    k = max(1, len(samples) // 5)
    return {"flight_minutes": minutes, "peak_rss_mb": round(peak, 1),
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


def run(args) -> dict:
    tmp = Path(tempfile.mkdtemp(prefix="xquad-perf-"))
    res = {"sim": sim_costs(), "codec": codec_costs()}
    res["round_trip"] = round_trips(args.round_trips)
    res["closed_loop"] = {f"{int(r)}hz": closed_loop(r, args.loop_seconds, tmp) for r in (250.0, 400.0)}
    res["realtime"] = {f"{int(r)}hz": realtime(r, args.rt_seconds) for r in (250.0, 1000.0)}
    res["logging"] = logging_cost(args.log_steps, tmp)
    res["startup"] = startup()
    res["memory"] = memory(args.memory_minutes, tmp)
    res["serial"] = serial_capacity(args.baud, res["codec"])
    return res


def table(r: dict) -> str:
    s, c, L = r["sim"], r["codec"], []
    L.append(f"dynamics step                 {s['dynamics_us']:8.2f} us   (target: dynamics + sensors <= 30)")
    L.append(f"sensor step                   {s['sensors_us']:8.2f} us   (whole sim.step {s['sim_step_us']:.2f} us)")
    L.append(f"HIL_SENSOR pack / parse       {c['hil_sensor_pack_us']:8.2f} / {c['hil_sensor_parse_us']:.2f} us")
    L.append(f"HIL_ACTUATOR pack / parse     {c['hil_actuator_pack_us']:8.2f} / {c['hil_actuator_parse_us']:.2f} us")
    for k, v in r["round_trip"].items():
        L.append(f"round trip {k:4s}               {v['median_us']:8.1f} us median, {v['p99_us']:.1f} us p99")
    for k, v in r["closed_loop"].items():
        L.append(f"closed loop {k:6s} lockstep UDP {v['exchanges_per_s']:8.0f} exchanges/s, "
                 f"{v['real_time_factor']}x real time   (target >= 6000/s)")
    for k, v in r["realtime"].items():
        L.append(f"real time {k:6s}  period error p50 {v['period_err_p50_us']} us, p99 {v['period_err_p99_us']} us, "
                 f"max {v['period_err_max_us']} us, {v['overruns']} overruns "
                 f"(longest {v['longest_overrun_periods']} periods) over {v['seconds']} s")
    g = r["logging"]
    L.append(f"logging                       {g['us_per_step']:8.2f} us/step, {g['mb_per_flight_minute']} MB "
             f"per flight-minute at 400 Hz (targets 10 us, 5 MB)")
    L.append(f"xquad-hil --help              {r['startup']['help_s']:8.3f} s   (target <= 0.2)")
    m = r["memory"]
    L.append(f"memory, {m['flight_minutes']} min flight      peak {m['peak_rss_mb']} MB, "
             f"RSS first/last fifth {m['rss_first_fifth_mb']} / {m['rss_last_fifth_mb']} MB (target <= 300)")
    sc = r["serial"]
    L.append(f"serial {sc['baud']} baud          {sc['bytes_per_step_to_fc']} B/step to FC, "
             f"{sc['bytes_per_step_from_fc']} B/step back: max {sc['max_sensor_rate_hz']} Hz sensor rate")
    return "\n".join(L)
