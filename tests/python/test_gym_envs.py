"""metarl's environments from Python: Gymnasium conformance for every registry env,
registration, seeding, task options and the Rust-stepped vector env."""

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import metarl

NAMES = metarl.env_names()


def test_every_registry_env_is_there_mujoco_included():
    # The extension is built with the `mujoco` feature (scripts/setup.sh).
    assert metarl._core.MUJOCO
    for n in ["nav2d", "pendulum", "cartpole", "reach", "point3d", "half-cheetah", "ant"]:
        assert n in NAMES
        assert metarl.gym_id(n) in gym.registry


@pytest.mark.parametrize("name", NAMES)
def test_check_env_passes(name):
    env = metarl.make(name)
    with warnings.catch_warnings():
        # Unbounded observation boxes are honest here; the checker only warns about them.
        warnings.simplefilter("ignore")
        check_env(env, skip_render_check=True)
    env.close()


@pytest.mark.parametrize("name", ["reach", "half-cheetah", "cartpole"])
def test_same_seed_same_trajectory(name):
    def rollout(seed):
        env = metarl.make(name)
        env.action_space.seed(seed)
        obs, _ = env.reset(seed=seed)
        out = [obs]
        for _ in range(20):
            obs, r, term, trunc, _ = env.step(env.action_space.sample())
            out.append(np.append(obs, r))
            if term or trunc:
                obs, _ = env.reset()
        return np.concatenate(out)

    a, b = rollout(3), rollout(3)
    assert a.dtype == np.float64 and np.array_equal(a, b)
    assert not np.array_equal(a, rollout(4))


def test_gymnasium_make_with_leg_scale():
    env = gym.make("metarl/HalfCheetahMorph-v0", leg_scale=1.4)
    assert env.unwrapped.task == {"kind": "leg-scale", "scales": [1.4]}
    default = gym.make("metarl/HalfCheetahMorph-v0")
    o1, _ = env.reset(seed=0)
    o0, _ = default.reset(seed=0)
    z = np.zeros(env.action_space.shape, dtype=np.float32)
    for _ in range(30):
        o1 = env.step(z)[0]
        o0 = default.step(z)[0]
    # Longer legs stand the torso higher: the bodies settle differently.
    assert not np.allclose(o0, o1)
    # gym.make's own max_episode_steps (Gymnasium's TimeLimit) truncates too.
    short = gym.make("metarl/Reach-v0", max_episode_steps=3)
    short.reset(seed=0)
    flags = [short.step(np.zeros(3))[3] for _ in range(3)]
    assert flags == [False, False, True]


def test_vector_env_is_deterministic_across_threads_and_autoresets():
    def run(threads):
        v = metarl.make_vec("point3d", num_envs=4, threads=threads, max_episode_steps=5)
        obs, _ = v.reset(seed=7)
        rng = np.random.default_rng(0)
        rows, finals = [obs], 0
        for _ in range(12):
            a = rng.uniform(-1, 1, size=(4, 3)).astype(np.float32)
            obs, rew, term, trunc, info = v.step(a)
            assert obs.shape == (4, 6) and obs.dtype == np.float32
            assert rew.shape == (4,) and term.dtype == bool and trunc.dtype == bool
            if "final_obs" in info:
                finals += int(info["_final_obs"].sum())
                for i in np.flatnonzero(info["_final_obs"]):
                    assert info["final_obs"][i].shape == (6,)
            rows.append(obs)
            rows.append(rew[:, None].repeat(6, axis=1).astype(np.float32))
        v.close()
        return np.stack(rows), finals

    a, fa = run(1)
    b, fb = run(2)
    assert np.array_equal(a, b)
    # 5-step episodes over 12 steps: every copy finished twice.
    assert fa == fb == 8


def test_gymnasium_make_vec_uses_the_rust_vector_env():
    v = gym.make_vec("metarl/Reach-v0", num_envs=3, vectorization_mode="vector_entry_point")
    assert isinstance(v, metarl.MetarlVectorEnv)
    obs, _ = v.reset(seed=1)
    assert obs.shape == (3, 6)
    obs, *_ = v.step(np.zeros((3, 3), dtype=np.float32))
    assert obs.shape == (3, 6)


def test_discrete_vector_env():
    v = metarl.make_vec("cartpole", num_envs=2)
    assert v.single_action_space == gym.spaces.Discrete(2)
    v.reset(seed=0)
    obs, rew, *_ = v.step(np.array([0, 1]))
    assert obs.shape == (2, 4) and np.all(rew == 1.0)
