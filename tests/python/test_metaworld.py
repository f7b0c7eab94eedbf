"""metarl's Meta-World against Farama's own package (metaworld 3.1.1, installed by
scripts/setup.sh), both on the one MuJoCo 3.17.0 of the venv.

Meta-World 3.1.1 pins MuJoCo 3.3.0. On 3.17 its ``reset_mocap_welds`` fails: a weld's
``eq_data`` has 12 columns there and it writes 11. The reference below replaces that one
method with one writing the same 11 values plus the twelfth that 3.17 compiles from the
scene (1.0), and is otherwise the unmodified package. Sharing one engine is the point: on
3.3.0 the raw push scene already differs by 1e-2 after one step from 3.17, so a comparison
across engines could not tell metarl's errors from MuJoCo's.

What is compared:
- task parameters: ``ML1(task, seed)`` for every task, ``ML10(seed)``, ``MT10(seed)``:
  the same ``rand_vec`` values, exactly;
- trajectories: same variation, same reset, the same float32 actions (random ones, and the
  task's scripted policy from ``metaworld.policies`` chosen on Meta-World's observations):
  observations to 1e-12, rewards and every ``info`` value to 1e-6 relative (Meta-World's
  reward turns float32 whenever the float32 gripper action enters it, by NumPy 2's
  promotion rules; metarl computes in float64), success flags exactly;
- the scripted policy succeeds on metarl's env exactly when it does on Meta-World's.
"""

from __future__ import annotations

import functools
import pickle
import warnings

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import metarl
from metarl import metaworld as mw

warnings.filterwarnings("ignore", message="Constant\\(s\\) may be too high")

import metaworld  # noqa: E402
import metaworld.policies as policies  # noqa: E402
from metaworld.sawyer_xyz_env import SawyerMocapBase  # noqa: E402


def _welds_for_mujoco_317(self) -> None:
    if self.model.nmocap > 0 and self.model.eq_data is not None:
        for i in range(self.model.eq_data.shape[0]):
            if self.model.eq_type[i] == mujoco.mjtEq.mjEQ_WELD:
                self.model.eq_data[i] = np.array(
                    [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, 5.0, 1.0]
                )


SawyerMocapBase.reset_mocap_welds = _welds_for_mujoco_317

TASKS = mw.TASKS
INFO_KEYS = (
    "success",
    "near_object",
    "grasp_success",
    "grasp_reward",
    "in_place_reward",
    "obj_to_target",
    "unscaled_reward",
)


def rand_vecs(tasks) -> list[np.ndarray]:
    return [pickle.loads(t.data)["rand_vec"] for t in tasks]


def ours(tasks) -> list[np.ndarray]:
    return [np.array(t["rand_vec"]) for t in tasks]


@functools.lru_cache(maxsize=None)
def reference_ml1(task: str, seed: int):
    """``metaworld.ML1(task, seed)``, built once (each build resets its env 200 times)."""
    return metaworld.ML1(task + "-v3", seed=seed)


def reference_env(task: str, seed: int, variation: int, goal_observable: bool):
    """Meta-World's env of ML1 training variation ``variation`` of ``task`` for ``seed``."""
    bench = reference_ml1(task, seed)
    env = bench.train_classes[task + "-v3"]()
    env.set_task(bench.train_tasks[variation])
    if goal_observable:
        env._partially_observable = False
        del env.sawyer_observation_space
    return env


def scripted(task: str):
    return policies.ENV_POLICY_MAP[task + "-v3"]()


def close(a: float, b: float) -> bool:
    return abs(a - b) <= 1e-6 * max(1.0, abs(b))


def test_every_task_of_ml10_and_mt10_exists():
    assert set(mw.ML10_TRAIN_TASKS + mw.ML10_TEST_TASKS + mw.MT10_TASKS) <= set(TASKS)


@pytest.mark.parametrize("task", TASKS)
def test_ml1_variations_are_metaworlds(task):
    ref = reference_ml1(task, 1)
    got = mw.ML1(task, seed=1)
    assert len(got.train_tasks) == len(got.test_tasks) == 50
    np.testing.assert_array_equal(ours(got.train_tasks), rand_vecs(ref.train_tasks))
    np.testing.assert_array_equal(ours(got.test_tasks), rand_vecs(ref.test_tasks))


@pytest.mark.parametrize("make_ref, make_ours", [(metaworld.ML10, mw.ML10), (metaworld.MT10, mw.MT10)])
def test_ml10_and_mt10_variations_are_metaworlds(make_ref, make_ours):
    ref, got = make_ref(seed=11), make_ours(seed=11)
    assert got.train_classes == [n.removesuffix("-v3") for n in ref.train_classes]
    assert got.test_classes == [n.removesuffix("-v3") for n in ref.test_classes]
    assert [t["task"] for t in got.train_tasks] == [t.env_name.removesuffix("-v3") for t in ref.train_tasks]
    np.testing.assert_array_equal(np.concatenate(ours(got.train_tasks)), np.concatenate(rand_vecs(ref.train_tasks)))
    if ref.test_tasks:
        np.testing.assert_array_equal(np.concatenate(ours(got.test_tasks)), np.concatenate(rand_vecs(ref.test_tasks)))


def test_the_report_protocol_trains_on_five_ml1_goals_and_tests_on_ml1s_test_goals():
    got, ml1 = mw.GraspPush(seed=2), mw.ML1("push", seed=2)
    assert got.train_tasks == ml1.train_tasks[:5]
    assert got.test_tasks == ml1.test_tasks


def test_metaworlds_gymnasium_ml1_train_id_builds_the_test_split():
    # The bug metarl does not follow: `Meta-World/ML1-train` and `-test` are registered by a
    # lambda inside a loop over the splits that reads the loop variable late, so in 3.1.1
    # both build the test split. metaworld.ML1's own train split (seed, not seed + 1) is
    # what metarl's ML1 follows.
    import metaworld  # noqa: F401  (registers Meta-World/*)

    envs = gym.make_vec("Meta-World/ML1-train", env_name="push-v3", seed=1, meta_batch_size=1)
    try:
        vecs = [pickle.loads(t.data)["rand_vec"] for t in envs.envs[0].get_wrapper_attr("tasks")]
    finally:
        envs.close()
    split = reference_ml1("push", 1)
    key = lambda v: tuple(v)  # noqa: E731
    assert sorted(map(key, vecs)) == sorted(map(key, rand_vecs(split.test_tasks)))
    assert sorted(map(key, vecs)) != sorted(map(key, rand_vecs(split.train_tasks)))
    assert sorted(map(key, ours(mw.ML1("push", seed=1).train_tasks))) == sorted(map(key, rand_vecs(split.train_tasks)))


def lockstep(task: str, actions, *, variation: int, goal_observable: bool, policy=None):
    """Steps Meta-World's env and metarl's side by side; returns the worst differences and
    whether each ever succeeded."""
    ref = reference_env(task, seed=1, variation=variation, goal_observable=goal_observable)
    env = mw.make(task, variation=variation, benchmark_seed=1, goal_observable=goal_observable)
    o_ref, _ = ref.reset()
    o, _ = env.reset(seed=0)
    worst_obs = float(np.abs(o - o_ref).max())
    ok, ever_ref, ever = True, False, False
    for i in range(mw.MAX_PATH_LENGTH):
        a = (policy.get_action(o_ref) if policy else actions[i]).astype(np.float32)
        o_ref, r_ref, _, trunc_ref, info_ref = ref.step(a)
        o, r, term, trunc, info = env.step(a)
        worst_obs = max(worst_obs, float(np.abs(o - o_ref).max()))
        ok &= close(r, float(r_ref)) and all(close(info[k], float(info_ref[k])) for k in INFO_KEYS)
        ok &= (info["success"] > 0) == (info_ref["success"] > 0) and trunc == trunc_ref and not term
        ever_ref |= bool(info_ref["success"])
        ever |= info["success"] > 0
    assert trunc and trunc_ref
    return worst_obs, ok, ever_ref, ever


@pytest.mark.parametrize("task", TASKS)
def test_random_actions_give_metaworlds_trajectory(task):
    actions = np.random.default_rng(7).uniform(-1, 1, (mw.MAX_PATH_LENGTH, 4))
    worst, ok, _, _ = lockstep(task, actions, variation=4, goal_observable=False)
    assert worst <= 1e-12 and ok, (task, worst)


@pytest.mark.parametrize("task", TASKS)
def test_scripted_policy_succeeds_alike(task):
    policy = scripted(task)
    wins_ref = wins = 0
    for variation in (0, 1, 2):
        worst, ok, ever_ref, ever = lockstep(task, None, variation=variation, goal_observable=True, policy=policy)
        assert worst <= 1e-12 and ok, (task, variation, worst)
        wins_ref += ever_ref
        wins += ever
    assert wins == wins_ref
    # Meta-World's scripted policies solve their tasks; a parity test over episodes that
    # never succeed would not test the success rule.
    assert wins_ref >= 2, (task, wins_ref)


def test_gymnasium_ids_and_info():
    env = gym.make("metarl/MetaWorld-push-v3", variation=2)
    assert env.spec.max_episode_steps == mw.MAX_PATH_LENGTH
    obs, _ = env.reset(seed=1)
    assert obs.dtype == np.float64 and obs.shape == (39,)
    assert np.all(obs[36:] == 0.0)  # the goal is hidden by default, as in Meta-World's classes
    obs, r, term, trunc, info = env.step(np.zeros(4, dtype=np.float32))
    assert set(INFO_KEYS) <= set(info) and info["is_success"] == (info["success"] > 0)
    shown = gym.make("metarl/MetaWorld-push-v3", variation=2, goal_observable=True)
    o, _ = shown.reset(seed=1)
    ml1 = mw.ML1("push", seed=0)
    assert np.allclose(o[36:38], ml1.train_tasks[2]["rand_vec"][3:5])


def test_set_task_switches_variation_and_task():
    env = mw.make("push")
    bench = mw.ML1("reach", seed=1)
    env.set_task(bench.test_tasks[9])
    with pytest.raises(ValueError, match="reset"):
        env.step(np.zeros(4, dtype=np.float32))
    env.reset(seed=0)
    assert env.task == bench.test_tasks[9]
    ref = reference_ml1("reach", 1)
    r = ref.test_classes["reach-v3"]()
    r.set_task(ref.test_tasks[9])
    np.testing.assert_array_equal(env._last()[0], r.reset()[0])


def test_bad_input_names_the_value():
    with pytest.raises(ValueError, match="no-such-task.*push"):
        mw.make("no-such-task")
    with pytest.raises(ValueError, match="rand_vec"):
        mw.make("push", rand_vec=[0.0, 0.6, 0.02, 0.0, 0.85, 5.0])
    with pytest.raises(ValueError, match="variation"):
        mw.make("push", variation=50)
    env = mw.make("push")
    with pytest.raises(ValueError, match="before reset"):
        env.step(np.zeros(4, dtype=np.float32))
    env.reset(seed=0)
    with pytest.raises(ValueError, match="NaN|non-finite|finite"):
        env.step(np.array([np.nan, 0, 0, 0], dtype=np.float32))
    assert metarl.metaworld.gym_id("push-v3") == "metarl/MetaWorld-push-v3"


def test_a_missing_assets_folder_says_to_run_the_set_up(metarl_bin, tmp_path):
    import os
    import subprocess

    env = dict(os.environ, METARL_METAWORLD_ASSETS=str(tmp_path / "nowhere"))
    p = subprocess.run(
        [metarl_bin, "env", "metaworld", "info"], cwd=tmp_path, env=env, capture_output=True, text=True
    )
    assert p.returncode == 2, p.stderr
    assert "nowhere" in p.stderr and "scripts/setup.sh" in p.stderr and "3.1.1" in p.stderr, p.stderr
