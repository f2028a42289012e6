"""The vector env: N vehicles on the batch physics (sim/batch.py), observations, actions and
rewards as arrays with the single env's layouts and formulas (control/observation.py, gym/spaces.py), Gymnasium's
next-step autoreset: the step after an episode ends resets that vehicle (its action ignored,
reward 0, terminated and truncated False) and returns its first observation.

    envs = gymnasium.make_vec("xquad-hil/Hover-v0", num_envs=4096, vectorization_mode="vector_entry_point")

Differences from the single env, by design: the sensors' noise is the batch's own stream (the
same statistics), the GPS position is the measured NED position (not through degE7 on the
wire: 1 cm), and values are not rounded to float32 before the controller reads them.
"""
from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from ..control.mixing import Allocation
from ..sim.batch import BatchConfig, BatchSimulator
from ..sim.frames import quat_from_euler
from ..sim.sensors import SensorConfig
from . import spaces as S
from .env import action_space, observation_space
from .task import KeywordError, task_from

POOL = 64                  # randomised airframes drawn at the start; each reset picks one


class QuadVectorEnv(VectorEnv):
    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int = 1, task: str = "hover", render_mode: str | None = None, seed: int = 0,
                 autoreset_mode: str = "next_step", **kw):
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise KeywordError(f"num_envs={num_envs!r}: must be an integer >= 1")
        if autoreset_mode not in ("next_step", "same_step"):
            raise KeywordError(f"autoreset_mode={autoreset_mode!r}: must be 'next_step' or 'same_step'")
        self.same_step = autoreset_mode == "same_step"
        self.metadata = {**self.metadata, "autoreset_mode": AutoresetMode.SAME_STEP if self.same_step
                         else AutoresetMode.NEXT_STEP}
        if render_mode is not None:
            raise KeywordError(f"render_mode={render_mode!r}: the vector env does not render "
                               f"(gymnasium.make('xquad-hil/...', render_mode='rerun') records one episode)")
        self.task = t = task_from(task, kw)
        if t.wind.turbulence != "none":
            raise KeywordError(f"wind turbulence {t.wind.turbulence!r}: the vector env's batch physics has "
                               f"mean wind and gusts only (the single env flies turbulence)")
        self.num_envs = N = int(num_envs)
        self.render_mode = None
        self.single_action_space = action_space(t)
        self.single_observation_space = observation_space(t)
        self.action_space = batch_space(self.single_action_space, N)
        self.observation_space = batch_space(self.single_observation_space, N)
        self.obs_layout = S.describe(t.observes)
        self.dt_s = t.dt_s
        af = t.airframe
        self.n = len(af.rotors)
        ref = t.reference()                 # the reference by step, once: (steps + 1, 10), and whether given
        rows = [ref(k * self.dt_s) for k in range(t.steps + 1)]
        self.ref_table = np.array([S.ref_values(r) for r in rows]).T.copy()
        self.ref_on = np.array([r is not None for r in rows])
        alloc = Allocation(af)
        self.inv = np.array(alloc.inv)                                   # (n, 4)
        self.j = np.array(alloc.inertia_diag)[:, None]
        self.thrust_max = S.thrust_max_n(af)
        self.wmin = np.array(alloc.wmin)[:, None]
        self.wmax = np.array(alloc.wmax)[:, None]
        self.curve = np.array(af.throttle_curve).T                     # throttle 0..1, rad/s
        self._seed(seed)

    def _seed(self, seed: int | None) -> None:
        t, N = self.task, self.num_envs
        self._np_random, self._np_random_seed = gym.utils.seeding.np_random(seed)
        rng = self._np_random
        self.b = BatchSimulator([t.airframe] * N, seed=int(rng.integers(2 ** 31)),
                                config=BatchConfig(noise=t.noise, sensors=SensorConfig()), wind=t.wind)
        self.pool = None
        if any(t.randomize.get(k, 0.0) for k in ("mass", "inertia", "k_thrust", "motor_tau")):
            self.pool = self.b.model.add_variants([t.airframe_for(rng) for _ in range(POOL)])
        self.k = np.zeros(N, int)
        self.prev_action = np.zeros((self.single_action_space.shape[0], N))
        self.held_pos, self.held_vel = np.zeros((3, N)), np.zeros((3, N))
        self.held_t = np.full(N, np.nan)
        self.arriving = np.zeros(N, bool)          # a fix released last step: the controller's this loop
        self.arr_pos, self.arr_vel = np.zeros((3, N)), np.zeros((3, N))
        self.ended = np.zeros(N, bool)

    # -- episodes ------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options=None):
        if seed is not None or not hasattr(self, "b"):
            self._seed(seed)
        self._place(np.ones(self.num_envs, bool))
        return self._obs(), {}

    def _place(self, sel: np.ndarray) -> None:
        """Start the episodes of `sel`: a randomised airframe and wind, the start pose."""
        t, b, rng = self.task, self.b, self._np_random
        idx = np.flatnonzero(sel)
        m = len(idx)
        if self.pool is not None:
            b.model.assign(sel, rng.choice(self.pool, m))
        if t.randomize.get("wind_m_s"):
            s = t.randomize["wind_m_s"] * np.sqrt(rng.uniform(size=m))
            az = rng.uniform(0, 2 * math.pi, m)
            mean = np.array(t.wind.mean_ned_m_s)[:, None] + np.array((s * np.cos(az), s * np.sin(az), 0 * s))
            b.wind_mean[:, sel] = mean
            b.wind_on = True
        pos, q, w = np.zeros((3, m)), np.zeros((4, m)), None     # the selected vehicles' columns
        q[0] = 1.0
        if t.start == "air":
            p0 = self.ref_table[0:3, :1] if self.ref_on[0] else np.array(t.ref_start_ned_m)[:, None]
            pos = p0 + rng.uniform(-t.start_spread_m, t.start_spread_m, (3, m))
            pos[2] = np.minimum(pos[2], -0.3)
            tl = math.radians(t.start_tilt_deg)
            yl = math.radians(t.start_yaw_deg)
            r, p, y = rng.uniform(-tl, tl, m), rng.uniform(-tl, tl, m), rng.uniform(-yl, yl, m)
            q = np.array(quat_from_euler(r, p, y, np))
            mod = b.model
            w = np.broadcast_to(np.sqrt(mod.weight_n[idx] / mod.kt[:, idx].sum(axis=0)), (self.n, m))
        b.reset(pos_ned_m=pos, q_ned_frd=q, rotor_speed_rad_s=w, mask=sel)
        self.k[idx] = 0
        self.prev_action[:, idx] = 0.0
        self.held_pos[:, idx] = 0.0
        self.held_vel[:, idx] = 0.0
        self.held_t[idx] = np.nan
        self.arriving[idx] = False

    def _obs(self) -> np.ndarray:
        """(N, size) float32: spaces' layout, each vehicle at its own loop."""
        b, t = self.b, self.task
        ref = self.ref_table[:, np.minimum(self.k, self.task.steps)]
        if t.observes == "truth":
            return np.concatenate((b.x, ref)).T.astype(np.float32)
        t_ctrl = self.k * self.dt_s
        a = self.arriving
        if a.any():                             # the fix sent with the last step's sensors
            self.held_pos[:, a], self.held_vel[:, a] = self.arr_pos[:, a], self.arr_vel[:, a]
            self.held_t[a] = t_ctrl[a]
        g = b.gps
        self.arriving = g.new.copy()
        if self.arriving.any():
            self.arr_pos[:, g.new], self.arr_vel[:, g.new] = g.pos_ned_m[:, g.new], g.vel_ned_m_s[:, g.new]
        age = np.where(np.isnan(self.held_t), S.GPS_AGE_MAX_S, np.minimum(t_ctrl - self.held_t, S.GPS_AGE_MAX_S))
        imu = b.imu
        return np.concatenate((imu.accel_frd_m_s2, imu.gyro_frd_rad_s, imu.mag_frd_ga,
                               (imu.pressure_alt_m - S.HOME_ALT_M)[None], self.held_pos, self.held_vel,
                               age[None], ref)).T.astype(np.float32)

    def _speeds(self, a: np.ndarray) -> np.ndarray:
        """Actions (k, N) -> rotor speed commands (n, N) rad/s."""
        if self.task.action == "rotors":
            u = S.rotors_from_action(a)
            return np.where(u > 0.0, np.interp(u, self.curve[0], self.curve[1]), 0.0)
        gyro = self.b.imu.gyro_frd_rad_s if self.task.observes == "sensors" else self.b.x[10:13]
        wr = np.array(S.ctbr_wrench(a, gyro, self.thrust_max, self.j[:, 0], self.task.rate_loop))
        w2 = self.inv @ wr
        return np.clip(np.sqrt(np.maximum(w2, 0.0)), self.wmin, self.wmax)

    def step(self, actions):
        t, b, N = self.task, self.b, self.num_envs
        a = np.array(np.asarray(actions).T, float, order="C")       # (k, N): contiguous rows
        np.clip(a, -1.0, 1.0, out=a)
        on = self.ref_on[np.minimum(self.k, t.steps)]
        w = self._speeds(a)
        if not on.all():
            w = np.where(on, w, 0.0)
        ref_pos = self.ref_table[0:3, np.minimum(self.k, t.steps)]
        b.step(self.dt_s, w)
        self.k += 1
        x = b.x
        crashed = b.crashed
        terms, err = S.reward_terms(t.reward, x[0:3], ref_pos, x[6:10], x[10:13], S.mean_square(a),
                                    S.mean_square(a, self.prev_action))
        self.prev_action = a
        r22 = 1.0 - 2.0 * (x[7] * x[7] + x[8] * x[8])
        terminated = crashed | (on & (err > t.bounds.pos_err_m)) | (r22 < t.bounds.cos_tilt)
        if t.start == "air":
            terminated |= b.landed | b.contact
        truncated = (self.k >= t.steps) & ~terminated
        was = self.ended                                  # ended last step: reset now (next-step autoreset)
        if was.any():
            self._place(was)
            terminated = terminated & ~was
            truncated = truncated & ~was
        terms["terminated"] = np.where(terminated, -t.reward.terminated, 0.0)
        reward = sum(terms.values())
        if was.any():
            reward = np.where(was, 0.0, reward)
            terms = {k: np.where(was, 0.0, v) for k, v in terms.items()}
        self.ended = terminated | truncated
        obs = self._obs()
        info = {"reward_terms": terms, "pos_err_m": err, "t_s": b.t_s.copy()}
        if self.same_step and self.ended.any():   # reset now: the last observation in info["final_obs"]
            info["final_obs"], info["_final_obs"] = obs.copy(), self.ended.copy()
            self._place(self.ended)
            self.ended = np.zeros(N, bool)
            obs = self._obs()
        return obs, reward, terminated, truncated, info

