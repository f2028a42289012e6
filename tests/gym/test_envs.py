"""The Gymnasium envs: registration, Gymnasium's checker, spaces, seeding, autoreset,
bad keywords, domain randomisation and the rerun recording."""
import math

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")
import xquad_hil.gym  # noqa: E402,F401  (registers the envs)
from gymnasium.utils.env_checker import check_env  # noqa: E402

from xquad_hil.gym import spaces as S  # noqa: E402
from xquad_hil.gym.task import KeywordError  # noqa: E402


@pytest.mark.parametrize("env_id, observes, action", [("xquad-hil/Hover-v0", "sensors", "ctbr"),
                                                       ("xquad-hil/Track-v0", "truth", "rotors")])
def test_the_envs_pass_gymnasiums_checker(env_id, observes, action):
    env = gym.make(env_id, observes=observes, action=action)
    check_env(env.unwrapped, skip_render_check=True)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (S.size(observes),) and env.action_space.shape == ((4,) if action == "ctbr" else (4,))
    assert "ref_pos_ned_m" in env.unwrapped.obs_layout


def test_sb3_check_env_where_installed():
    sb3 = pytest.importorskip("stable_baselines3.common.env_checker")
    sb3.check_env(gym.make("xquad-hil/Hover-v0").unwrapped)
    sb3.check_env(gym.make("xquad-hil/Track-v0", observes="truth").unwrapped)


def _rollout(env, seed, steps=60):
    obs, _ = env.reset(seed=seed)
    out = [obs]
    for k in range(steps):
        obs, r, te, tr, info = env.step(np.full(env.action_space.shape, -0.3 + 0.01 * (k % 5), np.float32))
        out.append(obs)
    return np.array(out), info


def test_a_seeded_reset_is_reproducible_and_seeds_differ():
    env = gym.make("xquad-hil/Hover-v0", randomize={"mass": 0.2, "wind_m_s": 2.0})
    a, ia = _rollout(env, 5)
    m5 = env.unwrapped.sim.airframe.mass_kg
    b, ib = _rollout(env, 5)
    c, _ = _rollout(env, 6)
    assert np.array_equal(a, b) and ia["reward_terms"] == ib["reward_terms"]
    assert not np.allclose(a, c) and env.unwrapped.sim.airframe.mass_kg != m5
    assert abs(m5 / 1.1 - 1) <= 0.2
    v1 = gym.make_vec("xquad-hil/Hover-v0", num_envs=5, vectorization_mode="vector_entry_point")
    x, _ = _rollout(v1, 3, 20)
    y, _ = _rollout(v1, 3, 20)
    assert np.array_equal(x, y)


def test_reward_terms_are_in_info_and_sum_to_the_reward():
    env = gym.make("xquad-hil/Hover-v0", observes="truth")
    env.reset(seed=1)
    _, r, _, _, info = env.step(np.zeros(4, np.float32))
    terms = info["reward_terms"]
    assert set(terms) == set(S.TERMS) and r == pytest.approx(sum(terms.values()))
    assert terms["pos"] == pytest.approx(-S.RewardWeights().pos * info["pos_err_m"]) and terms["pos"] < 0


def test_make_vec_is_a_vector_env_on_the_batch_with_next_step_autoreset():
    envs = gym.make_vec("xquad-hil/Hover-v0", num_envs=6, vectorization_mode="vector_entry_point",
                        episode_s=0.05, observes="truth")
    assert isinstance(envs, gym.vector.VectorEnv) and envs.metadata["autoreset_mode"] == gym.vector.AutoresetMode.NEXT_STEP
    obs, _ = envs.reset(seed=2)
    assert obs.shape == (6, S.size("truth")) and envs.observation_space.contains(obs)
    act = np.zeros((6, 4), np.float32)
    for _ in range(4):
        obs, r, te, tr, info = envs.step(act)
        assert not (te | tr).any()
    obs, r, te, tr, info = envs.step(act)                 # the 5th step: the episode's length
    assert tr.all() and not te.any()
    before = obs
    obs, r, te, tr, info = envs.step(act + 1.0)           # the autoreset step: action ignored
    assert (r == 0).all() and not (te | tr).any() and (info["t_s"] == 0).all()
    assert not np.allclose(obs[:, 0:3], before[:, 0:3])   # a new start
    assert (envs.unwrapped.k == 0).all()


def test_a_crash_terminates_and_the_rest_fly_on():
    envs = gym.make_vec("xquad-hil/Hover-v0", num_envs=3, vectorization_mode="vector_entry_point",
                        action="rotors", observes="truth", start_spread_m=0.0)
    envs.reset(seed=0)
    act = np.array([[-1.0] * 4, [0.1] * 4, [0.1] * 4], np.float32)     # rotors off: it falls
    for _ in range(150):
        _, r, te, tr, info = envs.step(act)
        if te[0]:
            break
    assert te[0] and not te[1:].any()
    assert envs.unwrapped.b.crashed[0] and info["reward_terms"]["terminated"][0] == -S.RewardWeights().terminated
    assert (info["reward_terms"]["terminated"][1:] == 0).all()


@pytest.mark.parametrize("kw, what", [({"airframe": "no-such"}, "airframe="), ({"action": "thrust"}, "action="),
                                      ({"observes": "pixels"}, "observes="), ({"rate_hz": 0}, "rate_hz="),
                                      ({"randomize": {"colour": 0.1}}, "randomize key"),
                                      ({"reward": {"speed": 1}}, "reward: unknown term"),
                                      ({"airfame": "paper-x"}, "unknown keyword 'airfame' (did you mean 'airframe'?)")])
def test_bad_keywords_raise_one_clear_gymnasium_error(kw, what):
    with pytest.raises(gym.error.Error) as e:
        gym.make("xquad-hil/Hover-v0", **kw)
    assert what in str(e.value) and "\n" not in str(e.value)
    with pytest.raises(ValueError):
        gym.make_vec("xquad-hil/Hover-v0", num_envs=2, vectorization_mode="vector_entry_point", **kw)


def test_num_envs_below_one_is_refused():
    with pytest.raises(gym.error.Error, match="num_envs=0: must be an integer >= 1"):
        gym.make_vec("xquad-hil/Hover-v0", num_envs=0, vectorization_mode="vector_entry_point")


def test_vector_domain_randomisation_gives_each_vehicle_its_own_airframe_and_wind():
    envs = gym.make_vec("xquad-hil/Hover-v0", num_envs=64, vectorization_mode="vector_entry_point",
                        randomize={"mass": 0.2, "inertia": 0.1, "k_thrust": 0.05, "motor_tau": 0.2, "wind_m_s": 3.0})
    envs.reset(seed=0)
    m = envs.unwrapped.b.model
    assert m.m.std() > 0.05 and np.all(np.abs(m.m / 1.1 - 1) <= 0.2 + 1e-12)
    assert np.all(np.abs(m.kt[0] / 1.42e-5 - 1) <= 0.05 + 1e-12) and m.kt[0].std() > 0
    wind = envs.unwrapped.b.wind_mean
    assert np.all(np.hypot(wind[0], wind[1]) <= 3.0 + 1e-12) and wind[0].std() > 0.3


def test_render_rerun_writes_an_ordinary_recording(tmp_path):
    from xquad_hil.record.recording import read_series
    env = gym.make("xquad-hil/Hover-v0", render_mode="rerun", log_dir=tmp_path, episode_s=0.5, observes="truth")
    env.reset(seed=0)
    done = False
    while not done:
        _, _, te, tr, _ = env.step(np.zeros(4, np.float32))
        done = te or tr
    path = env.unwrapped.recording
    assert path.parent == tmp_path and path.suffix == ".rrd"
    t, v = read_series(path, "plots/pos_ned_m")
    assert len(t) > 10 and t[-1] == pytest.approx(0.5, abs=0.05)


def test_same_step_autoreset_puts_the_last_observation_in_info():
    envs = gym.make_vec("xquad-hil/Hover-v0", num_envs=3, vectorization_mode="vector_entry_point",
                        episode_s=0.03, observes="truth", autoreset_mode="same_step")
    assert envs.metadata["autoreset_mode"] == gym.vector.AutoresetMode.SAME_STEP
    envs.reset(seed=0)
    for _ in range(2):
        envs.step(np.zeros((3, 4), np.float32))
    obs, r, te, tr, info = envs.step(np.zeros((3, 4), np.float32))
    assert tr.all() and info["_final_obs"].all() and (envs.unwrapped.k == 0).all()
    assert not np.allclose(info["final_obs"][:, :3], obs[:, :3])


def test_sb3_vec_env_where_installed():
    pytest.importorskip("stable_baselines3")
    from xquad_hil.gym.sb3 import Sb3VecEnv
    venv = Sb3VecEnv(4, episode_s=0.04, observes="truth")
    obs = venv.reset()
    assert obs.shape == (4, S.size("truth"))
    for _ in range(4):
        obs, r, done, infos = venv.step(np.zeros((4, 4), np.float32))
    assert done.all() and all("terminal_observation" in i and i["TimeLimit.truncated"] for i in infos)


def test_a_bad_policy_file_is_one_line(tmp_path):
    from xquad_hil.config import ConfigError
    from xquad_hil.controllers import load
    with pytest.raises(ConfigError, match="file not found"):
        load(f"policy:{tmp_path / 'none.npz'}")
    (tmp_path / "bad.npz").write_bytes(b"not a zip")
    with pytest.raises(ConfigError, match="not a policy file") as e:
        load(f"policy:{tmp_path / 'bad.npz'}")
    assert "\n" not in str(e.value)


def test_the_vector_env_refuses_turbulence_it_does_not_model():
    from xquad_hil.sim.environment import WindConfig
    with pytest.raises(gym.error.Error, match="Dryden|mean wind and gusts only"):
        gym.make_vec("xquad-hil/Hover-v0", num_envs=2, vectorization_mode="vector_entry_point",
                     wind=WindConfig(mean_ned_m_s=(3.0, 0.0, 0.0), turbulence="dryden"))
