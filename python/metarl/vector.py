"""N copies of a metarl environment stepped together in Rust (``gymnasium.vector.VectorEnv``).

The copies live in one ``metarl._core.VecEnv``; ``step`` hands all actions over at once and
Rust steps every copy on its worker threads with the GIL released. Copies whose episode
ends are reset within the same step (Gymnasium's ``AutoresetMode.SAME_STEP``): their last
observation is in ``info["final_obs"]`` and the info of their last step in
``info["final_info"]`` (masks ``info["_final_obs"]``, ``info["_final_info"]``); the top-level
``success`` / ``is_success`` are those of the copies still running, as ``SyncVectorEnv``
gives them. With
``render_mode="rgb_array"``, ``render()`` returns one frame per copy (Gymnasium's
``SyncVectorEnv`` convention).

Seeding: ``reset(seed=s)`` resets copy ``i`` with ``derive_seed(s, [i])``, as metarl's own
learners do, so results do not depend on the thread count; ``reset(seed=[s0, s1, ...])``
resets copy ``i`` with ``s_i`` exactly (as ``metarl.make(...).reset(seed=s_i)``; ``None``
continues that copy's stream); ``reset()`` continues every copy's stream, and the first
``reset()`` of a fresh batch draws its seed from ``np_random`` (entropy).
"""

from __future__ import annotations

import json
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from . import _core
from .envs import (
    RENDER_MODES,
    TASK_OPTIONS,
    box_action_bytes,
    check_render_mode,
    frame_array,
    render_fps,
    seed_value,
    space_from_json,
    task_from_options,
)


class MetarlVectorEnv(VectorEnv):
    """``MetarlVectorEnv("reach", num_envs=8, threads=2, target=[0.3, 0.0, 1.0])``."""

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP, "render_modes": list(RENDER_MODES)}

    def __init__(
        self,
        name: str,
        num_envs: int = 1,
        threads: int = 1,
        render_mode: str | None = None,
        **options: Any,
    ):
        for key, v, most in (
            ("num_envs", num_envs, _core.MAX_ENV_COPIES),
            ("threads", threads, _core.MAX_THREADS),
        ):
            allowed = f"an integer from 1 to {most}"
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)):
                raise TypeError(f"invalid type for `{key}`: {type(v).__name__} (allowed: {allowed})")
            if not 1 <= v <= most:
                raise ValueError(f"invalid value for `{key}`: {v} (allowed: {allowed})")
        check_render_mode(render_mode)
        options = dict(options)
        task = task_from_options(options, name)
        self._env: Any = _core.VecEnv(name, int(num_envs), options, int(threads))
        if task is not None:
            self._env.set_task(json.dumps(task), None)
        self.name = name
        #: The ``[env]`` options every copy was built with (task options apart).
        self.options = options
        self.threads = int(threads)
        self.render_mode = render_mode
        self.metadata = {**type(self).metadata, "render_fps": render_fps(name)}
        self.num_envs = int(num_envs)
        self.single_observation_space = space_from_json(self._env.observation_space())
        self.single_action_space = space_from_json(self._env.action_space())
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._obs_shape = (self.num_envs,) + self.single_observation_space.shape
        self._started = False

    def _live(self) -> Any:
        if self.closed:
            raise RuntimeError(
                f"vector env `{self.name}` is closed (build a new one with metarl.make_vec or gymnasium.make_vec)"
            )
        return self._env

    def _obs(self, b: bytes) -> np.ndarray:
        return np.frombuffer(b, dtype="<f4").astype(np.float32).reshape(self._obs_shape)

    def _seeds(self, seed: Any) -> list[int | None]:
        """One seed (or ``None``) per copy from a list of them, checked."""
        if len(seed) != self.num_envs:
            raise ValueError(
                f"invalid value for `seed`: a list of {len(seed)} seeds (allowed: one seed or "
                f"None for each of the {self.num_envs} copies, an integer, or None)"
            )
        return [seed_value(s) for s in seed]

    def reset(self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None):
        env = self._live()
        if options:
            options = dict(options)
            task = task_from_options(options)
            if options:
                raise ValueError(f"unknown reset options {sorted(options)} (allowed: {', '.join(TASK_OPTIONS)})")
            if task is not None:
                env.set_task(json.dumps(task), None)
        if isinstance(seed, (list, tuple, np.ndarray)):
            seeds = self._seeds(seed)
            if not self._started:
                # Copies a fresh batch resets without a seed start from entropy.
                first = int(self.np_random.integers(0, 2**64, dtype=np.uint64))
                seeds = [_core.derive_seed(first, [i]) if s is None else s for i, s in enumerate(seeds)]
            obs = env.reset_each(seeds)
        else:
            s = seed_value(seed)
            if s is not None:
                self._np_random, self._np_random_seed = gym.utils.seeding.np_random(s)
            elif not self._started:
                # A fresh batch reset without a seed starts from entropy (`np_random` seeds
                # itself from the OS on first use), as Gymnasium's environments do.
                s = int(self.np_random.integers(0, 2**64, dtype=np.uint64))
            obs = env.reset(s) if s is not None else env.reset_each([None] * self.num_envs)
        self._started = True
        return self._obs(obs), {}

    def step(self, actions: Any):
        env = self._live()
        if isinstance(self.single_action_space, gym.spaces.Discrete):
            arr = np.asarray(actions)
            if arr.dtype.kind not in "iu" or arr.shape != (self.num_envs,):
                raise (TypeError if arr.dtype.kind not in "iu" else ValueError)(
                    f"invalid action: {arr.dtype} array of shape {arr.shape} (expected "
                    f"{self.num_envs} integer indices)"
                )
            a: Any = [int(x) for x in arr]
        else:
            a = box_action_bytes(actions, self.single_action_space.shape, batch=self.num_envs)
        obs_b, rew_b, term_b, trunc_b, succ_b, fin_b, final_b = env.step(a)
        obs = self._obs(obs_b)
        rewards = np.frombuffer(rew_b, dtype="<f8").astype(np.float64)
        terminated = np.frombuffer(term_b, dtype=np.uint8).astype(bool)
        truncated = np.frombuffer(trunc_b, dtype=np.uint8).astype(bool)
        success = np.frombuffer(succ_b, dtype=np.uint8).astype(bool)
        done = np.frombuffer(fin_b, dtype=np.uint8).astype(bool)
        info = step_info(success, ~done)
        if done.any():
            finals = self._obs(final_b)
            final_obs = np.full(self.num_envs, None, dtype=object)
            for i in np.flatnonzero(done):
                final_obs[i] = finals[i].copy()
            info["final_obs"], info["_final_obs"] = final_obs, done
            info["final_info"], info["_final_info"] = step_info(success, done), done.copy()
        return obs, rewards, terminated, truncated, info

    def set_task(self, index: int | None = None, **task: Any) -> None:
        """Switches copy ``index`` (or every copy) to a task: ``set_task(0, goal=[...])``."""
        t = task_from_options(dict(task))
        if t is None or len(task) != 1:
            raise ValueError(f"set_task takes exactly one of {', '.join(TASK_OPTIONS)}")
        self._live().set_task(json.dumps(t), index)

    def render(self) -> tuple[np.ndarray, ...] | None:
        """Gymnasium's vector convention: with ``render_mode="rgb_array"``, a tuple of one
        ``(height, width, 3)`` ``uint8`` frame per copy (as ``SyncVectorEnv`` returns);
        ``None`` without a render mode."""
        if self.render_mode is None:
            return None
        env = self._live()
        return tuple(frame_array(env.render(i)) for i in range(self.num_envs))

    def close_extras(self, **kwargs: Any) -> None:
        # `VectorEnv.close` calls this once and then sets `closed`; later calls raise.
        self._env = None

    def __getstate__(self) -> dict[str, Any]:
        # The copies travel as the Rust batch's snapshot (every copy's saved state, the
        # observations and the episodes in progress), the rest as plain attributes.
        state = dict(self.__dict__)
        state["_env"] = self._live().snapshot()
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        state = dict(state)
        snapshot = state.pop("_env")
        env = _core.VecEnv(state["name"], state["num_envs"], state["options"], state["threads"])
        env.restore(snapshot)
        self.__dict__.update(state)
        self._env = env


def step_info(success: np.ndarray, mask: np.ndarray) -> dict[str, Any]:
    """Gymnasium's batched info of the copies in ``mask``: ``success`` and ``is_success``
    (False outside the mask) with their ``_``-prefixed masks; empty when no copy is in it
    (as ``SyncVectorEnv`` leaves a key out that no copy reported)."""
    if not mask.any():
        return {}
    values = np.where(mask, success, False)
    return {
        "success": values,
        "_success": mask.copy(),
        "is_success": values.copy(),
        "_is_success": mask.copy(),
    }
