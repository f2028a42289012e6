"""perf's figures for the Gymnasium envs (issue 36): the vector env's vehicle-steps per second
at N = 4,096 (observations, rewards and resets included), the single env's step against the
direct slot's step (a controller that answers at once, so both are physics plus their own
work), the scalar physics step beside them, and the memory of N = 4,096 vehicles."""
from __future__ import annotations

import statistics
import time
import tracemalloc

import numpy as np

RATE_HZ = 100.0


class _Still:
    """A controller of the slot that answers one fixed command at once (no work of its own)."""
    from ..control.api import NoParams as Params
    observes = "sensors"

    def __init__(self, airframe, rate_hz, params):
        from ..control.api import Command
        self.cmd = Command([airframe.speed_to_throttle(airframe.hover_speed_rad_s())] * len(airframe.rotors))

    def update(self, inp):
        return self.cmd


def _direct_us(seconds: float, policy: bool = False) -> float:
    """CPU us per step of a direct flight (DirectLoop, the slot, the codec, the physics) at RATE_HZ,
    its controller one that answers at once, or (policy) a PolicyController of a constant
    ctbr policy at hover: the env's observation and actuation in the slot, the policy a matmul."""
    from ..control.direct import DirectLoop
    from ..control.slot import Slot
    from ..hil.profiles import load_profile
    from ..sim.airframe import load_airframe
    from ..sim.simulator import Simulator
    af, prof = load_airframe("paper-x"), load_profile("controller")
    sim = Simulator(af, seed=0)
    sim.reset(pos_ned_m=(0, 0, -2), rotor_speed_rad_s=[af.hover_speed_rad_s()] * 4)
    if policy:
        from ..control import observation as S
        from ..control.policy import MlpPolicy, PolicyController
        pol = MlpPolicy((np.zeros((4, S.size("sensors")), np.float32),), (np.array([-0.34, 0, 0, 0], np.float32),),
                        "identity", (("observes", "sensors"), ("action", "ctbr")))
        ctl = type("Constant", (PolicyController,), {"policy": pol})(af, RATE_HZ, None)
    else:
        ctl = _Still(af, RATE_HZ, None)
    loop = DirectLoop(sim, Slot(ctl, 4, RATE_HZ), prof, rate_hz=RATE_HZ,
                      pilot=_Hold() if policy else None)
    t0 = time.process_time()
    loop.run(seconds)
    return (time.process_time() - t0) / loop.k * 1e6


class _Hold:
    """A pilot with no sticks whose reference holds 2 m (the policy controller flies armed)."""
    def __init__(self):
        from ..control.api import Reference
        self.ref = Reference((0.0, 0.0, -2.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, 0.0)

    def reference(self, t):
        return self.ref

    def sticks(self, t, truth):
        return None

    def messages(self, t):
        return ()

    def pulses(self, s):
        return None


def _physics_us(steps: int) -> float:
    from ..sim.airframe import load_airframe
    from ..sim.simulator import Simulator
    af = load_airframe("paper-x")
    sim = Simulator(af, seed=0)
    w = [af.hover_speed_rad_s()] * 4
    sim.reset(pos_ned_m=(0, 0, -2), rotor_speed_rad_s=w)
    step, dt = sim.step, 1.0 / RATE_HZ
    t0 = time.process_time()
    for _ in range(steps):
        step(dt, w)
        _ = sim.imu
    return (time.process_time() - t0) / steps * 1e6


def _env_us(steps: int, unwrapped: bool, action: str = "ctbr") -> float:
    """CPU us per env.step at about hover (made: through Gymnasium's wrappers; or unwrapped)."""
    import gymnasium as gym
    env = gym.make("xquad-hil/Hover-v0", rate_hz=RATE_HZ, episode_s=steps / RATE_HZ + 1.0, start_spread_m=0.0,
                   start_tilt_deg=0.0, action=action)
    env = env.unwrapped if unwrapped else env
    env.reset(seed=0)
    a = np.full(4, -0.34 if action == "ctbr" else -0.2, np.float32)           # about hover's thrust
    step = env.step
    t0 = time.process_time()
    for _ in range(steps):
        if step(a)[2]:
            env.reset()
    return (time.process_time() - t0) / steps * 1e6


def _vector(n: int, steps: int, observes: str = "sensors") -> dict:
    import gymnasium as gym
    envs = gym.make_vec("xquad-hil/Hover-v0", num_envs=n, vectorization_mode="vector_entry_point",
                        rate_hz=RATE_HZ, episode_s=2.0, observes=observes)
    envs.reset(seed=0)
    rng = np.random.default_rng(0)
    acts = (-0.34 + 0.2 * rng.standard_normal((8, n, 4))).astype(np.float32)
    resets = 0
    t0 = time.process_time()
    for k in range(steps):
        _, _, te, tr, _ = envs.step(acts[k % 8])
        resets += int(te.sum() + tr.sum())
    cpu = time.process_time() - t0
    return {"num_envs": n, "steps": steps, "vehicle_steps_per_s": round(n * steps / cpu),
            "us_per_batch_step": round(cpu / steps * 1e6, 1), "episodes_ended": resets}


def _memory_mb(n: int) -> float:
    """Peak Python-and-numpy allocation (tracemalloc) of a vector env of n vehicles, built and stepped."""
    import gymnasium as gym
    tracemalloc.start()
    envs = gym.make_vec("xquad-hil/Hover-v0", num_envs=n, vectorization_mode="vector_entry_point")
    envs.reset(seed=0)
    a = np.zeros((n, 4), np.float32)
    for _ in range(20):
        envs.step(a)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return round(peak / 1e6, 1)


def gym_figures(runs: int = 3, n: int = 4096, vector_steps: int = 300, steps: int = 3000) -> dict:
    """Medians of `runs` rounds, CPU time of this process (one core)."""
    import xquad_hil.gym  # noqa: F401  (registers the envs)
    phys, direct, env, raw, rot, vec, dpol = [], [], [], [], [], [], []
    for _ in range(runs):
        phys.append(_physics_us(steps))
        direct.append(_direct_us(steps / RATE_HZ))
        dpol.append(_direct_us(steps / RATE_HZ, policy=True))
        env.append(_env_us(steps, False))
        raw.append(_env_us(steps, True))
        rot.append(_env_us(steps, False, "rotors"))
        vec.append(_vector(n, vector_steps))
    v = sorted(vec, key=lambda d: d["vehicle_steps_per_s"])[len(vec) // 2]
    truth = _vector(n, vector_steps, "truth")        # the IMU unread: sampled only when read
    d, e = statistics.median(direct), statistics.median(env)
    return {"rate_hz": RATE_HZ, "physics_us_per_step": round(statistics.median(phys), 2),
            "direct_us_per_step": round(d, 2), "env_us_per_step": round(e, 2),
            "env_unwrapped_us_per_step": round(statistics.median(raw), 2),
            "env_vs_direct": round(e / d, 3),
            "direct_policy_us_per_step": round(statistics.median(dpol), 2),
            "env_vs_direct_policy": round(e / statistics.median(dpol), 3), "env_rotors_us_per_step": round(statistics.median(rot), 2),
            "env_rotors_vs_direct": round(statistics.median(rot) / d, 3), "vector": v,
            "vector_runs": [x["vehicle_steps_per_s"] for x in vec],
            "vector_4096_vehicle_steps_per_s": v["vehicle_steps_per_s"] if n == 4096 else None,
            "vector_truth_vehicle_steps_per_s": truth["vehicle_steps_per_s"],
            "vector_vs_physics": round(v["vehicle_steps_per_s"] * statistics.median(phys) * 1e-6, 1),
            "memory_4096_mb": _memory_mb(4096)}


def table_lines(g: dict) -> list[str]:
    v = g["vector"]
    return [f"gym vector env, N={v['num_envs']}     {v['vehicle_steps_per_s']:10,d} vehicle-steps/s on one core "
            f"({v['us_per_batch_step']} us a batch step, obs, rewards and {v['episodes_ended']} resets in; "
            f"runs {', '.join(f'{x:,d}' for x in g['vector_runs'])})",
            f"  {g['vector_vs_physics']}x the scalar physics step's rate; observing the truth (IMU unread) "
            f"{g['vector_truth_vehicle_steps_per_s']:,d}/s",
            f"gym env.step (ctbr)           {g['env_us_per_step']:8.2f} us (unwrapped {g['env_unwrapped_us_per_step']}), "
            f"{g['env_vs_direct']:.2f}x the direct slot's step {g['direct_us_per_step']} us; "
            f"{g['env_vs_direct_policy']:.2f}x the slot flying a policy {g['direct_policy_us_per_step']} us",
            f"gym env.step (rotors)         {g['env_rotors_us_per_step']:8.2f} us, {g['env_rotors_vs_direct']:.2f}x the "
            f"direct slot's; the scalar physics step {g['physics_us_per_step']} us ({g['rate_hz']:.0f} Hz)",
            f"gym memory, N=4096            {g['memory_4096_mb']:8.1f} MB peak (tracemalloc)"]
