"""perf's figures for the direct placement (fly --link direct): one in-process flight
with the KK-2 law at 400 Hz and no recording, its real-time factor, and beside it the
floor measured on the same flight: the physics steps and the controller's own loops
alone, replayed from a recording of that flight (same seed, same inputs, same
commands). What the flight costs beyond that floor is the direct slot's own work:
wire rounding, inputs, checks, output mapping, the summary's observers. Beside it, the
same replay with the two taking turns step by step, as they do in a flight: each then
runs slower than in a hot loop of its own (on a 2-vCPU VM by some 6 us a step), a cost
of interleaving them that no slot can avoid.
"""
from __future__ import annotations

import statistics
import time


def _record_flight(scenario: str):
    """(every loop's Inputs, every step's rotor commands) of one direct KK-2 flight."""
    from ..control.direct import DirectLoop
    from ..controllers import load
    from ..control.slot import Slot
    from ..hil.profiles import load_profile
    from ..pilot import ScenarioPilot, load_scenario
    from ..sim.airframe import load_airframe
    from ..sim.sensors import SensorConfig
    from ..sim.simulator import Simulator
    sc, af, prof = load_scenario(scenario), load_airframe("paper-x"), load_profile("kk2")
    inputs, cmds = [], []

    class Recording(Slot):
        def call(self, inp):
            inputs.append(inp)
            return super().call(inp)

    class Commands:
        def step(self, s):
            cmds.append(list(s.rotor_cmd_rad_s))

    sensors = SensorConfig(gps_rate_hz=prof.gps_rate_hz, gps_delay_s=prof.gps_delay_s)
    loaded = load("kk2", preset={"SL_ON": float(sc.self_level)})
    ctl = loaded.new(af, prof.sensor_rate_hz)
    loop = DirectLoop(Simulator(af, seed=0, sensors=sensors), Recording(ctl, len(af.rotors), prof.sensor_rate_hz),
                      prof, pilot=ScenarioPilot(sc, af.speed_to_throttle(af.hover_speed_rad_s())),
                      observers=[Commands()])
    loop.run(sc.duration_s)
    return inputs, cmds, (loaded, af, prof, sensors)


def direct_flight(runs: int = 3, scenario: str = "hover") -> dict:
    """The median of `runs` direct flights and the floor (physics + controller alone, per
    step), in CPU time of this process (one core: on a shared machine the wall clock also
    counts what others took) and wall time; the slot's overhead is the difference. Each
    round flies once and then measures the floor, so a neighbour's load weighs on both."""
    from ..flightspec import FlightSpec
    from ..fly import fly
    from ..sim.simulator import Simulator
    inputs, cmds, (loaded, af, prof, sensors) = _record_flight(scenario)
    clock = time.process_time
    dt = prof.sensor_dt_us() * 1e-6
    spec = FlightSpec.of(scenario, controller="kk2", link="direct", log_dir=None)
    per_step, rtf, wall_rtf, phys, law, both = [], [], [], [], [], []
    for _ in range(runs):
        s = fly(spec)
        per_step.append(s["loop_cpu_s"] / s["exchanges"] * 1e6)
        rtf.append(round(s["sim_duration_s"] / s["loop_cpu_s"], 1))
        wall_rtf.append(s["real_time_factor"])
        sim = Simulator(af, seed=0, sensors=sensors)
        step = sim.step
        t0 = clock()
        for c in cmds:
            step(dt, c)
            _ = sim.imu                          # the physics' samples, as the flight reads them
        phys.append((clock() - t0) / len(cmds) * 1e6)
        update = loaded.new(af, prof.sensor_rate_hz).update
        t0 = clock()
        for inp in inputs:
            update(inp)
        law.append((clock() - t0) / len(inputs) * 1e6)
        sim, update = Simulator(af, seed=0, sensors=sensors), loaded.new(af, prof.sensor_rate_hz).update
        step = sim.step
        t0 = clock()
        for inp, c in zip(inputs, cmds):       # the same two, taking turns as in a flight
            update(inp)
            step(dt, c)
            _ = sim.imu
        both.append((clock() - t0) / len(cmds) * 1e6)
    wall, floor = statistics.median(per_step), statistics.median(phys) + statistics.median(law)
    turns = statistics.median(both)
    return {"scenario": scenario, "rate_hz": prof.sensor_rate_hz, "steps": len(cmds),
            "real_time_factor": statistics.median(rtf), "runs": rtf, "us_per_step": round(wall, 2),
            "wall_real_time_factor": statistics.median(wall_rtf),
            "physics_us_per_step": round(statistics.median(phys), 2),
            "controller_us_per_step": round(statistics.median(law), 2),
            "floor_us_per_step": round(floor, 2),
            "floor_real_time_factor": round(1e6 / prof.sensor_rate_hz / floor, 1),
            "overhead_us_per_step": round(wall - floor, 2),
            "floor_in_turns_us_per_step": round(turns, 2),
            "own_work_beyond_turns_us_per_step": round(wall - turns, 2)}


def table_lines(d: dict) -> list[str]:
    return [f"direct flight (KK-2, {d['rate_hz']:.0f} Hz)   {d['real_time_factor']:8.1f}x real time on one core, "
            f"{d['us_per_step']} us CPU/step (runs {', '.join(f'{x:.0f}' for x in d['runs'])}; wall "
            f"{d['wall_real_time_factor']}x)",
            f"  floor: physics {d['physics_us_per_step']} + controller {d['controller_us_per_step']} us/step "
            f"= {d['floor_real_time_factor']}x; the slot's own work {d['overhead_us_per_step']} us/step",
            f"  the same two taking turns, as in a flight: {d['floor_in_turns_us_per_step']} us/step; "
            f"the slot's work beyond that {d['own_work_beyond_turns_us_per_step']} us/step"]
