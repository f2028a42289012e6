"""The single env: one `Simulator` stepped as `fly --link direct` steps it (control/direct.py).
Its observation is made from the controller slot's own Inputs (through the codec's wire
functions, a GPS fix one loop late as over a link), so a policy flown in the slot
(control/policy.py) sees what it saw here, and a scenario flown from the ground
(`start="ground"`) is `fly`'s flight: `info["figures"]` at its end are fly's summary figures.
"""
from __future__ import annotations

import math

import gymnasium as gym
import numpy as np

from ..control import wire
from ..control.api import Inputs
from ..hil import codec
from ..sim.environment import GeoFrame, Home
from ..sim.frames import quat_from_euler
from ..sim.sensors import SensorConfig
from ..sim.simulator import Simulator
from . import spaces as S
from .spaces import Actuator, clip
from .task import KeywordError, task_from

EPS_S = 1e-9
STICKS_HZ = 50.0                       # the controller profile's receiver frames (fly's pilot)


def action_space(task) -> gym.spaces.Box:
    n = len(task.airframe.rotors) if task.action == "rotors" else 4
    return gym.spaces.Box(-1.0, 1.0, (n,), np.float32)


def observation_space(task) -> gym.spaces.Box:
    """Unbounded float32 (N, size) values in spaces' layout (`spaces.describe`, docs/gym.md)."""
    return gym.spaces.Box(-np.inf, np.inf, (S.size(task.observes),), np.float32)


class QuadEnv(gym.Env):
    """xquad-hil/Hover-v0 and xquad-hil/Track-v0 (keywords: docs/gym.md, gym/task.py)."""

    metadata = {"render_modes": ["rerun"], "render_fps": 30}

    def __init__(self, task: str = "hover", render_mode: str | None = None, log_dir="logs", figures: bool | None = None,
                 **kw):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise KeywordError(f"render_mode={render_mode!r}: must be None or 'rerun'")
        self.task = t = task_from(task, kw)
        self.render_mode, self.log_dir = render_mode, log_dir
        self.figures_on = t.start == "ground" if figures is None else bool(figures)   # fly's figures in info
        self.action_space = action_space(t)
        self.observation_space = observation_space(t)
        self.observation_space.__doc__ = S.describe(t.observes)
        self.obs_layout = S.describe(t.observes)
        self.dt_s = t.dt_s
        self.dt_us = int(round(1e6 * self.dt_s))
        self.sensors_cfg = SensorConfig()       # fly's for the controller profile (10 Hz, 0.11 s old)
        self.geo = GeoFrame(Home())
        self.sim = None
        self.recording = None              # the last episode's .rrd (render_mode="rerun")
        self._rec = None

    # -- episode -----------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options=None):
        super().reset(seed=seed)
        t, rng = self.task, self.np_random
        self._close_recording()
        af = t.airframe_for(rng)
        # the Simulator's own seed: reset(seed=S) is `fly --seed S`'s noise; later resets draw one
        self.sim_seed = seed if seed is not None else int(rng.integers(2 ** 31))
        self.sim = sim = Simulator(af, seed=self.sim_seed, noise=t.noise, wind=t.wind_for(rng), sensors=self.sensors_cfg,
                                   crash_ends_flight=t.scenario.crash_ends_flight if t.scenario else True)
        self.ref_at = t.reference()
        if t.start == "air":
            r0 = self.ref_at(0.0)
            p0 = np.array(r0.pos_ned_m if r0 is not None else t.ref_start_ned_m)
            p0 = p0 + rng.uniform(-t.start_spread_m, t.start_spread_m, 3)
            p0[2] = min(p0[2], -0.3)
            tl = math.radians(t.start_tilt_deg)
            yl = math.radians(t.start_yaw_deg)
            q = quat_from_euler(*rng.uniform(-tl, tl, 2), rng.uniform(-yl, yl))
            sim.reset(pos_ned_m=p0, q_ned_frd=q, rotor_speed_rad_s=[af.hover_speed_rad_s()] * len(af.rotors))
        else:
            sim.reset()
        self.actuator = Actuator(t.airframe, t.action, t.rate_loop)   # told the nominal airframe
        self.observer = S.Observer(t.observes)
        self.k = 0
        self.gps_next = None               # the fix sent with the last step's sensors
        self.prev_action = [0.0] * self.action_space.shape[0]
        self.armed = False
        self._figures_setup()
        self.speed = t.airframe.throttle_to_speed
        self.cos_tilt, self.air_start = t.bounds.cos_tilt, t.start == "air"
        self.observers = self.figures_on or self.render_mode == "rerun"
        self._sticks = None
        self._next_sticks_t = 0.0
        if self.render_mode == "rerun":
            self._open_recording()
        self._inp = self._inputs()
        return self.observer.observe(self._inp), {"t_s": 0.0}

    def _inputs(self, sticks: bool = True) -> Inputs:
        """The slot's Inputs at loop k, as DirectLoop makes them (and fly's pilot's sticks
        then, for the figures; none after the last loop)."""
        sim, k = self.sim, self.k
        t_ctrl = (k * self.dt_us) * 1e-6
        r = self.ref_at(k * self.dt_s)
        ref = wire.reference_from_wire(codec.reference_wire(r)) if r is not None else None
        truth = wire.state_from_wire(codec.state_wire(sim.truth)) if self.task.observes == "truth" else None
        gps = self.gps_next
        g = sim.gps
        self.gps_next = wire.gps_from_wire(codec.gps_wire(g), self.geo) if g is not None else None
        if sticks and self.pilot is not None and k * self.dt_s + EPS_S >= self._next_sticks_t:   # fly's pilot, for its figures
            self._next_sticks_t += 1.0 / STICKS_HZ
            self._sticks = self.pilot.sticks(k * self.dt_s, sim.truth)
        return tuple.__new__(Inputs, (t_ctrl, wire.imu_from_wire(t_ctrl, codec.imu_wire(sim.imu)), gps,
                                      None, None, ref, truth))

    def step(self, action):
        t, sim, inp = self.task, self.sim, self._inp
        a = clip(action)
        if inp.ref is None:                  # no reference: disarmed, rotors stopped (as the policy in the slot)
            cmd = [0.0] * len(sim.airframe.rotors)
            self.armed = False
        else:
            gyro = inp.imu.gyro_frd_rad_s if t.observes == "sensors" else inp.truth.omega_frd_rad_s
            speed = self.speed
            cmd = [speed(u) if u > 0.0 else 0.0 for u in codec.controls_wire(self.actuator.rotors(a, gyro))]
            self.armed = True
        sim.step(self.dt_s, cmd)
        self.k += 1
        tr = sim.truth
        last = self.k >= t.steps
        self._inp = self._inputs(sticks=not last)
        if self.observers:
            self._observe(tr, cmd)
        r = inp.ref
        ref_pos = r.pos_ned_m if r is not None else (0.0, 0.0, 0.0)
        q = tr.q_ned_frd
        terms, err = S.reward_terms(t.reward, tr.pos_ned_m, ref_pos, q, tr.omega_frd_rad_s, S.mean_square(a),
                                    S.mean_square(a, self.prev_action))
        self.prev_action = a
        out = (r is not None and err > t.bounds.pos_err_m) or 1.0 - 2.0 * (q[1] * q[1] + q[2] * q[2]) < self.cos_tilt
        terminated = tr.crashed or out or (self.air_start and (tr.landed or sim.contact))
        truncated = last and not terminated
        terms["terminated"] = -t.reward.terminated if terminated else 0.0
        info = {"t_s": tr.t_s, "reward_terms": terms, "pos_err_m": err, "crashed": tr.crashed}
        if terminated or truncated:
            if self.observers:
                info["figures"] = self.figures()
            self._close_recording()
        return self.observer.observe(self._inp), sum(terms.values()), terminated, truncated, info

    # -- figures (fly's summary) and the recording ---------------------------------------
    def _figures_setup(self) -> None:
        from ..control.tracking import Tracking
        from ..pilot import ScenarioPilot
        from ..record.metrics import FlightMetrics, stick_scaling
        t, af = self.task, self.sim.airframe
        sc = t.scenario
        self.pilot = ScenarioPilot(sc, af.speed_to_throttle(af.hover_speed_rad_s())) if sc is not None else None
        self.metrics = FlightMetrics(sc, af, stick_scaling({})) if sc is not None else None
        self.tracking = Tracking(self.ref_at, t.pieces, af, None, energy=self.metrics)

    def _observe(self, truth, cmd) -> None:
        if self.metrics is not None:
            self.metrics.step_block((truth,), (self._sticks,))
        self.tracking.step_block((truth,), (self._sticks,))
        if self._rec is not None:
            from ..hil.health import Counters
            from ..hil.node import StepSample
            c = Counters()
            c.sensor_msgs = c.actuator_msgs = self.k
            self._rec.step(StepSample(truth, self.sim.imu, tuple(cmd), self._sticks, None, c, 0.0, 0,
                                      float(self.k) * self.dt_s, []))

    def figures(self) -> dict:
        """The flight's figures so far, as `fly`'s summary names them."""
        from ..record.metrics import TRACKING
        tr = self.tracking.result()
        out = dict(self.metrics.result()) if self.metrics is not None else {}
        out.update({col: tr[k] for col, k in TRACKING.items()})
        out.update(crashed=self.sim.truth.crashed, landed=self.sim.truth.landed)
        return out

    def _open_recording(self) -> None:
        from pathlib import Path
        from types import SimpleNamespace
        from ..hil.profiles import load_profile
        from ..record.recording import recorder_factory
        from ..runs import reserve_run
        name = f"gym-{self.task.kind}"
        run, paths = reserve_run(Path(self.log_dir), name, (".rrd",))
        sess = SimpleNamespace(sim=self.sim, node=SimpleNamespace(profile=load_profile("controller")), run=run,
                               seed=0)
        self._rec = recorder_factory(name, False, {"controller": "gym", "link": "direct"})(paths[".rrd"], sess)
        self.recording = paths[".rrd"]

    def _close_recording(self) -> None:
        if self._rec is not None:
            self._rec.close()
            self._rec = None

    def render(self):
        """render_mode="rerun": the episode is written as it flies (self.recording); nothing to return."""
        return None

    def close(self):
        self._close_recording()
        super().close()
