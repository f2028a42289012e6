"""`xquad-hil sweep --bench`: what a sweep costs on this machine, measured now.

- rtf_400hz: one flight as a sweep flies it (the KK-2's law called directly, 400 Hz, no
  logs): simulated seconds per wall second (target >= 50), best of 3; rtf_400hz_cpu the same
  per CPU second (load-independent); rtf_400hz_floor: the physics and the controller alone on
  the same flight (`perf.direct`), what no direct flight can pass on this machine.
- scaling: the same batch of flights on a local cluster of 1 worker, then of 2 (each
  cluster started and warmed up before the clock starts), alternated twice, best of
  each; flights/s of each and the ratio (target >= 1.7 on 2 free cores).
- overhead_s: per flight, the client's submit-to-result time minus the flight's own wall
  time in the worker, one flight at a time so nothing hides it (target <= 0.2 s).
A loaded machine lowers every figure: run it on an idle one to judge the targets.
"""
from __future__ import annotations

import os
import statistics
import tempfile
import time
from pathlib import Path

SHORT = """name = "bench-hover"
duration_s = {d}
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
t_s = 0.7
throttle = "hold"
target_down_m = -1.0
"""


def _spec(d: Path, duration_s: float, n: int):
    from .spec import load_spec
    (d / "bench-hover.toml").write_text(SHORT.format(d=duration_s))
    p = d / f"bench-{n}.toml"
    p.write_text(f'scenario = "bench-hover.toml"\nseeds = {list(range(n))}\nduration_s = {duration_s}\n')
    return load_spec(p)


def rtf(seconds: float = 10.0, repeat: int = 3) -> tuple[float, float]:
    """Best of `repeat` flights: (simulated s per wall s after the handshake, simulated s per
    CPU s of the whole flight: what an unloaded core would give)."""
    from ..flightspec import FlightSpec
    from ..fly import fly
    spec = FlightSpec.of("hover", link="direct", log_dir=None, recorder=False, duration_s=seconds, rate_hz=400)
    best_wall = best_cpu = 0.0
    for _ in range(repeat):
        c0 = time.process_time()
        s = fly(spec)
        best_cpu = max(best_cpu, s["sim_duration_s"] / (time.process_time() - c0))
        best_wall = max(best_wall, s["real_time_factor"])
    return best_wall, best_cpu


def throughput(n_workers: int, spec) -> float:
    """Flights per second of `spec`'s flights on a warmed-up local cluster of n workers."""
    from distributed import Client, wait
    from .cluster import local_cluster
    from .spec import plan
    from .worker import fly_one, task
    flights = plan(spec)
    with local_cluster(n_workers) as cl, Client(cl) as c:
        wait([c.submit(fly_one, task(spec, f), pure=False) for f in flights[:n_workers]])   # warm-up
        t0 = time.monotonic()
        futs = [c.submit(fly_one, task(spec, f), pure=False) for f in flights]
        rows = c.gather(futs)
        el = time.monotonic() - t0
    bad = [r["error"] for r in rows if r["status"] != "ok"]
    if bad:
        raise RuntimeError(f"bench flight failed: {bad[0]}")
    return len(flights) / el


def overhead(spec, n: int = 10) -> float:
    """Median of (submit-to-result wall time - the flight's own wall time), s."""
    from distributed import Client
    from .cluster import local_cluster
    from .spec import plan
    from .worker import fly_one, task
    flights = plan(spec)
    out = []
    with local_cluster(1) as cl, Client(cl) as c:
        c.submit(fly_one, task(spec, flights[0]), pure=False).result()                 # warm-up
        for f in flights[:n]:
            t0 = time.monotonic()
            r = c.submit(fly_one, task(spec, f), pure=False).result()
            out.append(time.monotonic() - t0 - r["wall_s"])
    return statistics.median(out)


def bench(flights: int = 12, duration_s: float = 4.0) -> dict:
    with tempfile.TemporaryDirectory(prefix="xquad-bench-") as d:
        spec = _spec(Path(d), duration_s, flights)
        tiny = _spec(Path(d), 0.05, 10)
        load = round(os.getloadavg()[0], 2)
        wall, cpu = rtf()
        from ..perf.direct import direct_flight
        floor = direct_flight(1)["floor_real_time_factor"]
        r = {"rtf_400hz": wall, "rtf_400hz_cpu": round(cpu, 2), "rtf_400hz_floor": round(floor, 2),
             "cores": os.cpu_count(), "load_avg_1min": load}
        one = two = 0.0
        for _ in range(2):                  # alternate, best of two: load from others comes and goes
            one = max(one, throughput(1, spec))
            two = max(two, throughput(2, spec))
        r.update({"flights": flights, "flight_s": duration_s, "flights_per_s_1": round(one, 3),
                  "flights_per_s_2": round(two, 3), "scaling_2_vs_1": round(two / one, 3),
                  "overhead_s": round(overhead(tiny), 4)})
        r["targets"] = {"rtf_400hz >= 50": r["rtf_400hz"] >= 50, "scaling_2_vs_1 >= 1.7": r["scaling_2_vs_1"] >= 1.7,
                        "overhead_s <= 0.2": r["overhead_s"] <= 0.2}
        return r


def table(r: dict) -> str:
    t = r["targets"]

    def ok(k):
        return "ok" if t[k] else "MISSED"
    return "\n".join([
        f"sweep bench ({r['cores']} cores, load average {r['load_avg_1min']} at the start)",
        f"  one direct flight, 400 Hz: {r['rtf_400hz']}x real time (wall), {r['rtf_400hz_cpu']}x per "
        f"CPU second  [{ok('rtf_400hz >= 50')}: >= 50x]",
        f"    floor (physics and the controller alone, see perf): {r['rtf_400hz_floor']}x real time",
        f"  {r['flights']} flights of {r['flight_s']} s: {r['flights_per_s_1'] * 60:.0f} flights/min on 1 worker, "
        f"{r['flights_per_s_2'] * 60:.0f} on 2: {r['scaling_2_vs_1']}x  [{ok('scaling_2_vs_1 >= 1.7')}: >= 1.7x]",
        f"  overhead per flight (dispatch + result): {r['overhead_s'] * 1000:.1f} ms  "
        f"[{ok('overhead_s <= 0.2')}: <= 200 ms]"])
