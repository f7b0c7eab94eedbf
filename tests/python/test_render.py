"""Frames from Python: every environment draws an ``rgb_array`` frame (metarl_draw::render,
the pictures of the CLI) of the documented shape and dtype, the frame follows the state,
Gymnasium's checker accepts the render mode, and unsupported modes are refused clearly."""

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import metarl

NAMES = metarl.env_names()

# (height, width) of each environment's frames, as docs/python.md lists them.
SIZES = {
    "reach": (400, 720),
    "point3d": (400, 720),
    "nav2d": (400, 400),
    "pendulum": (400, 400),
    "cartpole": (400, 600),
    # The classic 4 x 3 map: 64-pixel cells, a title and a footer.
    "gridworld": (276, 272),
    # The Sawyer arm from the front and from above.
    "metaworld": (400, 720),
}
MUJOCO = {"half-cheetah", "half-cheetah-vel", "half-cheetah-dir", "ant", "ant-dir", "ant-goal"}


def expected_size(name):
    return (360, 640) if name in MUJOCO else SIZES[name]


def test_every_env_is_covered():
    assert set(NAMES) <= set(SIZES) | MUJOCO
    assert MUJOCO <= set(NAMES)  # the package is built with MuJoCo (scripts/setup.sh)


@pytest.mark.parametrize("name", NAMES)
def test_frames_have_the_documented_shape_and_follow_the_state(name):
    env = metarl.make(name, render_mode="rgb_array")
    assert env.metadata["render_modes"] == ["rgb_array"]
    assert env.metadata["render_fps"] > 0
    env.reset(seed=0)
    first = env.render()
    assert isinstance(first, np.ndarray) and first.dtype == np.uint8
    assert first.shape == expected_size(name) + (3,), first.shape
    assert first.flags["C_CONTIGUOUS"] and first.flags["WRITEABLE"]
    # More than a blank page: background, ink and the body's colour at least.
    assert len(np.unique(first.reshape(-1, 3), axis=0)) >= 3
    # Drawing does not disturb the environment: the same state gives the same frame.
    assert np.array_equal(first, env.render())
    if isinstance(env.action_space, gym.spaces.Discrete):
        action = 1
    else:
        action = np.full(env.action_space.shape, 0.7, dtype=np.float32)
    changed = False
    for _ in range(5):
        *_, term, trunc, _ = env.step(action)
        frame = env.render()
        assert frame.shape == first.shape and frame.dtype == np.uint8
        changed |= not np.array_equal(frame, first)
        if term or trunc:
            break
    assert changed, f"{name}: the frame did not change after steps that move the body"
    env.close()


def test_reach_frame_shows_the_arm_moving():
    env = metarl.make("reach", render_mode="rgb_array")
    env.reset(seed=1)
    a = env.render()
    for _ in range(3):
        env.step(np.array([0.5, 0.0, 0.5], dtype=np.float32))
    b = env.render()
    # The arm (orange, draw::AGENT) moved: its pixels are not where they were.
    orange = np.array([250, 120, 0], dtype=np.uint8)
    ma, mb = np.all(a == orange, axis=-1), np.all(b == orange, axis=-1)
    assert ma.sum() > 100 and mb.sum() > 100
    assert (ma != mb).sum() > 20


def test_without_a_render_mode_render_returns_none():
    env = metarl.make("pendulum")
    assert env.render_mode is None
    env.reset(seed=0)
    assert env.render() is None


@pytest.mark.parametrize("name", NAMES)
def test_check_env_passes_with_rgb_array(name):
    # Through gymnasium.make, so the checker also rebuilds the env for every declared mode.
    env = gym.make(metarl.gym_id(name), render_mode="rgb_array")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        check_env(env.unwrapped)
    env.close()


@pytest.mark.parametrize("mode", ["human", "ansi", "rgb", 3])
def test_unsupported_render_modes_are_refused(mode):
    with pytest.raises(ValueError) as e:
        metarl.make("reach", render_mode=mode)
    msg = str(e.value)
    assert "render_mode" in msg and repr(mode) in msg and "'rgb_array'" in msg, msg
    if mode == "human":
        assert "window" in msg
    with pytest.raises(ValueError):
        metarl.make_vec("reach", num_envs=2, render_mode=mode)


def test_vector_env_renders_every_copy():
    v = metarl.make_vec("nav2d", num_envs=3, render_mode="rgb_array")
    assert v.render_mode == "rgb_array" and "rgb_array" in v.metadata["render_modes"]
    v.reset(seed=0)
    frames = v.render()
    # Gymnasium's convention (SyncVectorEnv): a tuple of one frame per copy.
    assert isinstance(frames, tuple) and len(frames) == 3
    assert all(f.shape == (400, 400, 3) and f.dtype == np.uint8 for f in frames)
    # Copy 1 alone moves: only its frame changes.
    v.step(np.array([[0.0, 0.0], [0.1, 0.1], [0.0, 0.0]], dtype=np.float32))
    after = v.render()
    assert np.array_equal(after[0], frames[0]) and np.array_equal(after[2], frames[2])
    assert not np.array_equal(after[1], frames[1])
    v.close()
    plain = metarl.make_vec("nav2d", num_envs=2)
    plain.reset(seed=0)
    assert plain.render() is None


def test_gymnasium_make_vec_passes_the_render_mode():
    v = gym.make_vec("metarl/CartPole-v0", num_envs=2, vectorization_mode="vector_entry_point", render_mode="rgb_array")
    v.reset(seed=0)
    frames = v.render()
    assert len(frames) == 2 and frames[0].shape == (400, 600, 3)
