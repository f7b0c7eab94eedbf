"""Gymnasium's conventions, as a Gymnasium user expects them of metarl's environments:
seeding from entropy, episode limits through ``gymnasium.make``, the vector env's
same-step autoreset infos, per-copy seeds, ``close``, and pickling / deep copies that carry
the Rust state (issue 20)."""

import copy
import pickle
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils import seeding
from gymnasium.utils.env_checker import check_env
from gymnasium.vector import AutoresetMode, SyncVectorEnv

import metarl
from metarl import _core

NAMES = metarl.env_names()


def rollout(env, actions):
    """Obs, rewards and flags of ``env`` under ``actions``, as one float64 array per step."""
    out = []
    for a in actions:
        obs, r, term, trunc, _ = env.step(a)
        out.append(np.concatenate([np.asarray(obs, np.float64).ravel(), np.ravel(r), np.ravel(term), np.ravel(trunc)]))
        if np.ndim(term) == 0 and (term or trunc):
            env.reset()
    return np.stack(out)


def actions_for(env, n, seed=0):
    space = env.action_space
    space.seed(seed)
    return [space.sample() for _ in range(n)]


# --- seeding ------------------------------------------------------------------------------


def test_a_fresh_env_reset_without_a_seed_starts_from_entropy():
    # Every env whose first state is random (not nav2d's origin or reach's home pose).
    for name in ["cartpole", "pendulum", "half-cheetah", "ant"]:
        firsts = [metarl.make(name).reset()[0] for _ in range(3)]
        assert not np.array_equal(firsts[0], firsts[1]) and not np.array_equal(firsts[1], firsts[2]), name


def test_the_entropy_seed_comes_from_np_random_and_later_resets_continue_the_stream():
    def fresh(gen_seed):
        env = metarl.make("cartpole")
        env.np_random, _ = seeding.np_random(gen_seed)
        return env

    a, b = fresh(9), fresh(9)
    first = a.reset()[0]
    assert np.array_equal(first, b.reset()[0])
    # The seed is one draw from np_random: the same env reset with it explicitly agrees.
    drawn = int(seeding.np_random(9)[0].integers(0, 2**64, dtype=np.uint64))
    assert np.array_equal(first, metarl.make("cartpole").reset(seed=drawn)[0])
    # A later unseeded reset continues the Rust stream (it does not draw a new seed).
    raw = _core.Env("cartpole")
    raw.reset(drawn)
    cont = np.frombuffer(raw.reset(None), "<f4")
    assert np.array_equal(a.reset()[0], cont) and not np.array_equal(cont, first)


@pytest.mark.parametrize("name", ["cartpole", "reach", "ant"])
def test_seeded_resets_are_exactly_the_rust_env_seeded_resets(name):
    env = metarl.make(name)
    for s in [0, 3, 2**64 - 1]:
        ref = np.frombuffer(_core.Env(name).reset(s), "<f4")
        assert np.array_equal(env.reset(seed=s)[0], ref)
        env.step(env.action_space.sample())
        assert np.array_equal(env.reset(seed=s)[0], ref)


def obs_of(*seeds):
    return np.stack([metarl.make("cartpole").reset(seed=s)[0] for s in seeds])


def test_vector_env_seeds_per_copy_from_a_list_an_int_or_entropy():
    v = metarl.make_vec("cartpole", num_envs=3)
    obs, _ = v.reset(seed=[5, 6, 2**64 - 1])
    for i, s in enumerate([5, 6, 2**64 - 1]):
        assert np.array_equal(obs[i], metarl.make("cartpole").reset(seed=s)[0])
    # An int: copy i with derive_seed(s, [i]), as metarl's learners seed their copies.
    obs, _ = v.reset(seed=4)
    for i in range(3):
        assert np.array_equal(obs[i], metarl.make("cartpole").reset(seed=metarl.derive_seed(4, [i]))[0])
    # No seed: every copy continues its own stream; None in a list does it for one copy.
    again, _ = v.reset()
    for i in range(3):
        e = metarl.make("cartpole")
        e.reset(seed=metarl.derive_seed(4, [i]))
        assert np.array_equal(again[i], e.reset()[0])
    mixed, _ = v.reset(seed=[None, 8, None])
    assert np.array_equal(mixed[1], metarl.make("cartpole").reset(seed=8)[0])
    assert np.array_equal(v.reset(seed=np.array([5, 6, 7], dtype=np.uint64))[0][:2], obs_of(5, 6))
    # Fresh batches reset without a seed start from entropy.
    a, b = (metarl.make_vec("cartpole", num_envs=2).reset()[0] for _ in range(2))
    assert not np.array_equal(a, b)
    with pytest.raises(ValueError, match=r"a list of 2 seeds \(allowed: one seed or None for each of the 3 copies"):
        v.reset(seed=[1, 2])
    with pytest.raises(ValueError, match="invalid value for `seed`: -1"):
        v.reset(seed=[1, -1, 2])


# --- episode limits -----------------------------------------------------------------------


def test_registrations_carry_the_built_in_limit():
    for name in NAMES:
        limit = metarl.make(name).max_episode_steps
        gid = metarl.gym_id(name)
        assert gym.spec(gid).max_episode_steps == limit > 0, name
        assert gym.make(gid).spec.max_episode_steps == limit, name
    assert gym.spec("metarl/HalfCheetahMorph-v0").max_episode_steps == 1000
    assert gym.spec("metarl/Pendulum-v0").max_episode_steps == 200


def truncation_step(env, most):
    """The step (1-based) at which ``env`` first reports ``truncated``, or None within ``most``."""
    env.reset(seed=0)
    z = np.zeros(env.action_space.shape, dtype=np.float32)
    for t in range(1, most + 1):
        _, _, term, trunc, _ = env.step(z)
        assert not term
        if trunc:
            return t
    return None


@pytest.mark.parametrize("n", [7, 200, 333])
def test_gym_make_max_episode_steps_below_at_and_above_the_built_in_limit(n):
    env = gym.make("metarl/Pendulum-v0", max_episode_steps=n)
    assert env.spec.max_episode_steps == n
    assert truncation_step(env, 400) == n
    # The next episode runs exactly as long.
    assert truncation_step(env, 400) == n


def test_gym_make_limits_above_the_built_in_one_run_in_mujoco_too():
    env = gym.make("metarl/HalfCheetahMorph-v0", max_episode_steps=1010)
    assert truncation_step(env, 1100) == 1010
    assert truncation_step(gym.make("metarl/HalfCheetahMorph-v0"), 1100) == 1000


def test_gym_make_without_a_time_limit_and_metarl_make_keep_their_meaning():
    # -1: no TimeLimit at all (Gymnasium's meaning), and the Rust env has none either.
    assert truncation_step(gym.make("metarl/Pendulum-v0", max_episode_steps=-1), 300) is None
    # metarl.make: the limit is the Rust env's own option.
    assert truncation_step(metarl.make("pendulum"), 300) == 200
    assert truncation_step(metarl.make("pendulum", max_episode_steps=250), 300) == 250
    assert metarl.make("pendulum", max_episode_steps=250).max_episode_steps == 250
    assert gym.make("metarl/Pendulum-v0").unwrapped.max_episode_steps is None


@pytest.mark.parametrize("n", [3, 230])
def test_gym_make_vec_hands_the_limit_to_the_rust_copies(n):
    v = gym.make_vec("metarl/Pendulum-v0", num_envs=2, vectorization_mode="vector_entry_point", max_episode_steps=n)
    v.reset(seed=0)
    z = np.zeros((2, 1), dtype=np.float32)
    flags = [v.step(z)[3].copy() for _ in range(n)]
    assert not any(f.any() for f in flags[:-1]) and flags[-1].all()
    default = gym.make_vec("metarl/Pendulum-v0", num_envs=1, vectorization_mode="vector_entry_point")
    default.reset(seed=0)
    assert [default.step(z[:1])[3][0] for _ in range(200)].index(True) == 199


# --- the vector env -----------------------------------------------------------------------


def nav2d_actions(steps, n, seed):
    # Some copies walk onto the goal at (0.1, 0) in one step (success, terminated), the others
    # wander until the 4-step limit truncates them.
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(steps):
        a = rng.uniform(-0.05, 0.05, size=(n, 2)).astype(np.float32)
        a[rng.random(n) < 0.3] = [0.1, 0.0]
        out.append(a)
    return out


def test_vector_env_infos_match_gymnasium_sync_vector_env():
    n, seeds = 4, [11, 12, 13, 14]
    ours = metarl.make_vec("nav2d", num_envs=n, max_episode_steps=4, goal=[0.1, 0.0])
    ref = SyncVectorEnv(
        [lambda: gym.make("metarl/Nav2d-v0", max_episode_steps=4, goal=[0.1, 0.0]) for _ in range(n)],
        autoreset_mode=AutoresetMode.SAME_STEP,
    )
    o1, _ = ours.reset(seed=seeds)
    o2, _ = ref.reset(seed=seeds)
    assert np.array_equal(o1, o2)
    seen = set()
    for a in nav2d_actions(12, n, 0):
        s1, s2 = ours.step(a), ref.step(a)
        for x, y in zip(s1[:4], s2[:4]):
            assert np.array_equal(x, y)
        i1, i2 = s1[4], s2[4]
        for key in ["success", "is_success"]:
            for k in [key, "_" + key]:
                assert (k in i1) == (k in i2), k
                if k in i1:
                    assert np.array_equal(i1[k], i2[k]), k
        assert ("final_obs" in i1) == ("final_obs" in i2)
        if "final_obs" in i1:
            seen.add("final")
            assert np.array_equal(i1["_final_obs"], i2["_final_obs"])
            assert np.array_equal(i1["_final_info"], i2["_final_info"])
            for i in np.flatnonzero(i1["_final_obs"]):
                assert np.array_equal(i1["final_obs"][i], i2["final_obs"][i])
            for k in ["success", "_success", "is_success", "_is_success"]:
                assert np.array_equal(i1["final_info"][k], i2["final_info"][k]), k
            if i1["final_info"]["is_success"].any():
                seen.add("success")
    assert seen == {"final", "success"}


def test_vector_env_close_is_clean():
    v = metarl.make_vec("reach", num_envs=2, render_mode="rgb_array")
    v.reset(seed=0)
    v.close()
    assert v.closed
    v.close()
    for call in [lambda: v.reset(), lambda: v.step(np.zeros((2, 3))), v.render, lambda: pickle.dumps(v)]:
        with pytest.raises(RuntimeError, match=r"vector env `reach` is closed \(build a new one"):
            call()
    env = metarl.make("reach")
    env.close()
    env.close()
    with pytest.raises(RuntimeError, match="environment `reach` is closed"):
        env.reset()


# --- pickling and deep copies -------------------------------------------------------------


@pytest.mark.parametrize("name", NAMES)
def test_envs_pickle_and_deepcopy_mid_episode_to_the_same_bits(name):
    env = metarl.make(name)
    env.reset(seed=2)
    acts = actions_for(env, 40)
    rollout(env, acts[:15])
    twins = [pickle.loads(pickle.dumps(env)), copy.deepcopy(env)]
    expected = rollout(env, acts[15:])
    for twin in twins:
        assert type(twin) is metarl.MetarlEnv and twin.task == env.task
        assert np.array_equal(rollout(twin, acts[15:]), expected)


def test_a_gym_make_env_pickles_with_its_time_limit_and_task():
    env = gym.make("metarl/HalfCheetahMorph-v0", leg_scale=1.3, max_episode_steps=1003)
    env.reset(seed=1)
    z = np.zeros(6, dtype=np.float32)
    for _ in range(999):
        env.step(z)
    twin = pickle.loads(pickle.dumps(env))
    assert twin.unwrapped.task == {"kind": "leg-scale", "scales": [1.3]}
    assert twin.spec.max_episode_steps == 1003
    tail = [env.step(z) for _ in range(4)]
    twin_tail = [twin.step(z) for _ in range(4)]
    assert [t[3] for t in twin_tail] == [False, False, False, True]
    for a, b in zip(tail, twin_tail):
        assert np.array_equal(a[0], b[0]) and a[1:4] == b[1:4]


def test_vector_envs_pickle_and_deepcopy_with_their_episodes_in_progress():
    v = metarl.make_vec("point3d", num_envs=3, threads=2, max_episode_steps=6)
    v.reset(seed=3)
    rng = np.random.default_rng(1)
    acts = [rng.uniform(-1, 1, size=(3, 3)).astype(np.float32) for _ in range(20)]
    for a in acts[:4]:
        v.step(a)
    twins = [pickle.loads(pickle.dumps(v)), copy.deepcopy(v)]
    expected = [v.step(a) for a in acts[4:]]
    for twin in twins:
        assert twin.num_envs == 3 and twin.threads == 2
        for e, t in zip(expected, (twin.step(a) for a in acts[4:])):
            for x, y in zip(e[:4], t[:4]):
                assert np.array_equal(x, y)
            assert np.array_equal(e[4].get("_final_obs", []), t[4].get("_final_obs", []))
            for i in np.flatnonzero(e[4].get("_final_obs", [])):
                assert np.array_equal(e[4]["final_obs"][i], t[4]["final_obs"][i])


# --- Gymnasium's checker on the gymnasium.make route -----------------------------------


@pytest.mark.parametrize("name", ["reach", "cartpole", "half-cheetah", "gridworld"])
def test_check_env_passes_through_gym_make_and_after_a_copy(name):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        check_env(gym.make(metarl.gym_id(name)).unwrapped, skip_render_check=True)
        env = metarl.make(name)
        env.reset(seed=0)
        check_env(pickle.loads(pickle.dumps(env)), skip_render_check=True)
