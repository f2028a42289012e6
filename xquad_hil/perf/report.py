"""The report: one line per figure, then the verdicts (<= 79 columns each)."""
from __future__ import annotations

from .targets import verdicts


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
    """perf's figures as lines of text, then its targets' verdicts."""
    L = [*_compute_lines(r), *_loop_lines(r), *_paced_lines(r), *_other_lines(r)]
    vs = r.get("verdicts") or verdicts(r)
    n_missed = sum(1 for v in vs if v["met"] is False)
    L.append("")
    L.append(f"targets: {len(vs) - n_missed} of {len(vs)} met" + (f", {n_missed} missed" if n_missed else ""))
    L += [verdict_line(v) for v in vs]
    return "\n".join(L)


def _compute_lines(r: dict) -> list[str]:
    """The physics step and the codec's messages, alone."""
    s, c, L = r["sim"], r["codec"], []
    L.append(f"dynamics step (RK4 alone)     {s['dynamics_us']:8.2f} us   (sensors {s['sensors_us']:.2f} us)")
    ratio = s.get("step_vs_rk4")
    L.append(f"whole sim.step                {s['sim_step_us']:8.2f} us" +
             (f"   ({ratio:.2f}x the RK4 step alone)" if ratio is not None else ""))
    if "sim_step_imu_read_us" in s:
        L.append(f"  with its IMU read            {s['sim_step_imu_read_us']:8.2f} us   (as a bridge steps: "
                 f"{s['sim_step_imu_read_us'] / s['dynamics_us']:.2f}x the RK4 step)")
    if "sim_step_aero_us" in s:
        L.append(f"  every aero term on           {s['sim_step_aero_us']:8.2f} us   ({s['aero_vs_plain']:.2f}x the "
                 f"plain step; paper-x-aero)")
    if "sim_step_faults_us" in s:
        L.append(f"  with a battery, 3 faults     {s['sim_step_faults_us']:8.2f} us   (paper-x-3s, a motor at 70 %, "
                 f"IMU vibration, GPS degraded: {s['sim_step_faults_us'] / s['sim_step_imu_read_us']:.2f}x)")
    L.append(f"HIL_SENSOR pack / parse       {c['hil_sensor_pack_us']:8.2f} / {c['hil_sensor_parse_us']:.2f} us"
             + (f" (pymavlink's pack {c['hil_sensor_pack_pymavlink_us']:.2f})"
                if "hil_sensor_pack_pymavlink_us" in c else ""))
    L.append(f"HIL_ACTUATOR pack / parse     {c['hil_actuator_pack_us']:8.2f} / {c['hil_actuator_parse_us']:.2f} us"
             + (f" (pymavlink's parse {c['hil_actuator_parse_pymavlink_us']:.2f})"
                if "hil_actuator_parse_pymavlink_us" in c else ""))
    return L


def _loop_lines(r: dict) -> list[str]:
    """Round trips, closed loops and the lockstep loop's own work."""
    L = []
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
    return L


def _paced_lines(r: dict) -> list[str]:
    """Paced and real-time runs against their floors."""
    L = []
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
        if "longest_stall_ms" in v:
            L.append(f"  longest stall {v['longest_stall_ms']} ms, {v['skipped_steps']} sensor steps skipped "
                     f"(never sent stale), closest sends {v.get('closest_sends_ms')} ms apart")
            if v.get("worst_stall"):
                L.append(f"  worst stall: {v['worst_stall']}")
    return L


def _other_lines(r: dict) -> list[str]:
    """Logging, start-up, idle, memory, beside PX4, direct, serial and the machine."""
    L = []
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
    px = r.get("px4")
    if px:
        for sim in ("xquad", "jmavsim"):
            v = px.get(sim)
            if v and "us_per_step" in v:
                L.append(f"beside PX4 SITL: {sim:8s}     {v['us_per_step']:8.1f} us CPU/step ({v['cpu_pct_core']} % of a "
                         f"core; PX4 beside it {v['px4_cpu_pct_core']} %), lockstep 1x 250 Hz, {v['seconds']} s")
            elif v:
                L.append(f"beside PX4 SITL: {sim:8s}     {v.get('error')}")
    if "direct" in r:
        from .direct import table_lines
        L += table_lines(r["direct"])
    if r.get("gym"):
        from .gym import table_lines as gym_lines
        L += gym_lines(r["gym"])
    sc = r["serial"]
    L.append(f"serial {sc['baud']} baud          {sc['bytes_per_step_to_fc']} B/step to FC, "
             f"{sc['bytes_per_step_from_fc']} B/step back: max {sc['max_sensor_rate_hz']} Hz sensor rate")
    mb, ma = r.get("machine_before", {}), r.get("machine_after", {})
    if mb:
        L.append(f"machine                       {mb.get('cpus')} CPUs, load average {mb.get('load_avg_1_5_15')} "
                 f"before, {ma.get('load_avg_1_5_15')} after")
    return L


def gym_table(r: dict) -> str:
    """`perf --only gym`: the gym figures and their verdicts."""
    from .gym import table_lines as gym_lines
    if r.get("gym") is None:
        return "gym: Gymnasium is not installed (pip install -e '.[gym]')"
    return "\n".join([*gym_lines(r["gym"]), "", *(verdict_line(v) for v in r["verdicts"])])
