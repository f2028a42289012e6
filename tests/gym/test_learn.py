"""Learning on the vector env without SB3 (cross-entropy search over a PD policy's gains),
and a policy flown through the controller slot: fly's summary figures are the env's."""
import math

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")
import xquad_hil.gym  # noqa: E402,F401

from xquad_hil.control.policy import MlpPolicy, pd_policy  # noqa: E402

POP, STARTS, RATE_HZ = 24, 4, 50.0


def _returns(envs, policies, seed, steps):
    """Each policy's mean return over STARTS vehicles' first episodes (vehicles k*STARTS...)."""
    w = np.repeat(np.array([p.weights[0] for p in policies]), STARTS, axis=0)      # (N, 4, obs)
    b = np.repeat(np.array([p.biases[0] for p in policies]), STARTS, axis=0)
    obs, _ = envs.reset(seed=seed)
    ret = np.zeros(len(w))
    live = np.ones(len(w), bool)
    for _ in range(steps):
        obs, r, te, tr, _ = envs.step(np.einsum("nij,nj->ni", w, obs) + b)
        ret += np.where(live, r, 0.0)
        live &= ~(te | tr)
    return ret.reshape(-1, STARTS).mean(axis=1)


def test_cross_entropy_over_pd_gains_raises_the_return():
    steps = int(2.0 * RATE_HZ)
    envs = gym.make_vec("xquad-hil/Hover-v0", num_envs=POP * STARTS, vectorization_mode="vector_entry_point",
                        observes="truth", action="ctbr", rate_hz=RATE_HZ, episode_s=2.0, start_yaw_deg=0.0,
                        reward={"pos": 1.0, "att": 1.0, "rate": 0.05})   # steeper than the default: a clearer signal
    task = envs.unwrapped.task
    rng = np.random.default_rng(0)
    mean, sd = np.log([0.3, 0.3, 0.5, 0.3, 1.0, 1.0]), np.full(6, 0.8)   # weak gains to start from
    history = []
    for it in range(4):
        theta = mean + sd * rng.standard_normal((POP, 6))
        r = _returns(envs, [pd_policy(task, np.exp(t)) for t in theta], seed=it, steps=steps)
        history.append(r.mean())
        elite = theta[np.argsort(r)[-6:]]
        mean, sd = elite.mean(axis=0), elite.std(axis=0) + 0.05
    final = _returns(envs, [pd_policy(task, np.exp(mean))] * POP, seed=99, steps=steps).mean()
    assert final > history[0] + 0.25 * abs(history[0]) and final > max(history[:2])
    assert final > 0.5 * steps          # it hovers: most of each step's alive bonus kept


def test_a_policy_file_flies_through_the_slot_as_in_the_env(tmp_path):
    """`fly --controller policy:FILE --link direct` and the env on the same scenario from the
    ground (its flight as fly flies it) give the same figures: bit for bit, then fly's rounding."""
    from xquad_hil.flightspec import ControllerSpec, FlightSpec, LinkSpec, LoggingSpec, PacingSpec, ScenarioSpec
    from xquad_hil.fly import fly
    env = gym.make("xquad-hil/Hover-v0", scenario="hover", start="ground", observes="truth", rate_hz=50.0)
    pol = pd_policy(env.unwrapped.task, (1.5, 2.0, 3.0, 2.5, 8.0, 2.0))
    path = pol.save(tmp_path / "pd.npz")
    again = MlpPolicy.load(path)
    assert again.info["observes"] == "truth" and np.array_equal(again.weights[0], pol.weights[0])
    obs, _ = env.reset(seed=0)
    done = False
    while not done:
        obs, r, te, tr, info = env.step(np.clip(again(obs), -1, 1))
        done = te or tr
    s = fly(FlightSpec(seed=0, scenario=ScenarioSpec("hover"), controller=ControllerSpec(f"policy:{path}"),
                       link=LinkSpec("direct"), pacing=PacingSpec(rate_hz=50.0), logging=LoggingSpec(dir="")))
    from xquad_hil.record.metrics import PRECISION
    figs = info["figures"]
    assert figs["max_altitude_m"] > 1.5 and not figs["crashed"]
    for k, v in figs.items():                 # fly's summary rounds each to its precision
        if isinstance(v, float) and math.isnan(v):
            assert s[k] is None, k
        else:
            assert s[k] == (round(v, PRECISION[k]) if k in PRECISION and isinstance(v, float) else v), k
