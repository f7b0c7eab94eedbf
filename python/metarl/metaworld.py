"""Meta-World in metarl: Farama's Sawyer tasks written in Rust, step for step the same as
``metaworld`` 3.1.1 on the same MuJoCo (``docs/metaworld.md``).

- ``metarl.metaworld.make("push", variation=3)`` or ``gymnasium.make("metarl/MetaWorld-push-v3")``:
  one task as a ``gymnasium.Env`` returning Meta-World's float64 observations and ``info``
  (``success``, ``near_object``, ``grasp_success``, ``grasp_reward``, ``in_place_reward``,
  ``obj_to_target``, ``unscaled_reward``);
- ``ML1("push", seed=s)``, ``ML10(seed=s)``, ``MT10(seed=s)``, ``GraspPush(seed=s)``: the
  benchmarks' task sets, the same variations as ``metaworld.ML1("push-v3", seed=s)`` and
  friends; ``env.set_task(benchmark.train_tasks[i])`` switches to one.
"""

from __future__ import annotations

import json
from typing import Any

import gymnasium as gym
import numpy as np

from . import _core
from .envs import MetarlEnv, NO_LIMIT

#: Meta-World's episode length (``max_path_length``).
MAX_PATH_LENGTH = 500

#: The tasks of this build (names without ``-v3``); empty without MuJoCo.
TASKS: tuple[str, ...] = tuple(_core.metaworld_tasks()) if _core.MUJOCO else ()


#: ML10's training and held-out tasks and MT10's, in Meta-World's order.
ML10_TRAIN_TASKS = (
    "reach", "push", "pick-place", "door-open", "drawer-close",
    "button-press-topdown", "peg-insert-side", "window-open", "sweep", "basketball",
)
ML10_TEST_TASKS = ("drawer-open", "door-close", "shelf-place", "sweep-into", "lever-pull")
MT10_TASKS = (
    "reach", "push", "pick-place", "door-open", "drawer-open",
    "drawer-close", "button-press-topdown", "peg-insert-side", "window-open", "window-close",
)


def _bare(task: str) -> str:
    name = task.removesuffix("-v3")
    if name not in TASKS:
        raise ValueError(f"invalid Meta-World task {task!r} (allowed: {', '.join(TASKS)})")
    return name


class Benchmark:
    """A benchmark's task sets: ``train_tasks`` and ``test_tasks`` are lists of tasks (dicts
    ``{"kind": "meta-world", "task": ..., "rand_vec": [...]}``) for ``MetaWorldEnv.set_task``;
    ``train_classes`` / ``test_classes`` the task names in the benchmark's order."""

    def __init__(self, kind: str, seed: int = 0, task: str | None = None):
        if not _core.MUJOCO:
            raise RuntimeError("Meta-World needs metarl built with MuJoCo (scripts/setup.sh)")
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 0 <= int(seed) < 2**32:
            raise ValueError(f"invalid benchmark seed: {seed!r} (allowed: an integer in 0..2^32, as NumPy's)")
        train, test = _core.metaworld_benchmark(kind, int(seed), None if task is None else _bare(task))
        self.seed = int(seed)
        self.train_tasks: list[dict[str, Any]] = [json.loads(t) for t in train]
        self.test_tasks: list[dict[str, Any]] = [json.loads(t) for t in test]
        self.train_classes = list(dict.fromkeys(t["task"] for t in self.train_tasks))
        self.test_classes = list(dict.fromkeys(t["task"] for t in self.test_tasks))


def ML1(task: str, seed: int = 0) -> Benchmark:
    """One task's 50 training variations (from ``seed``) and 50 test ones (``seed + 1``)."""
    return Benchmark("ml1", seed, task)


def ML10(seed: int = 0) -> Benchmark:
    """ML10: 10 training tasks and 5 held-out ones, 50 variations each."""
    return Benchmark("ml10", seed)


def MT10(seed: int = 0) -> Benchmark:
    """MT10: 10 tasks, 50 variations each (build the envs with ``goal_observable=True``)."""
    return Benchmark("mt10", seed)


def GraspPush(seed: int = 0) -> Benchmark:
    """The Team Grasp report's protocol: ML1 push with 5 fixed training goals and ML1's 50
    test goals."""
    return Benchmark("grasp-push", seed)


class MetaWorldEnv(MetarlEnv):
    """One Meta-World task (``MetaWorldEnv(task="push", variation=0, goal_observable=False)``;
    also ``rand_vec=[...]``, ``benchmark_seed``, ``max_episode_steps``): observations are
    float64 as Meta-World's, ``info`` carries Meta-World's keys (``success`` as 0.0 / 1.0)
    beside ``is_success``."""

    def __init__(self, render_mode: str | None = None, **options: Any):
        options = dict(options)
        if isinstance(options.get("task"), str):
            options["task"] = _bare(options["task"])
        super().__init__("metaworld", render_mode=render_mode, **options)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, shape=(39,), dtype=np.float64)

    def _last(self) -> tuple[np.ndarray, dict[str, float]]:
        raw, info = _core.metaworld_last(self._live())
        return np.frombuffer(raw, dtype="<f8").copy(), dict(info)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed, options=options)
        return self._last()[0], {}

    def step(self, action: Any):
        _, reward, terminated, truncated, info = super().step(action)
        obs, terms = self._last()
        info.update(terms)
        return obs, reward, terminated, truncated, info

    def set_task(self, task: dict[str, Any] | None = None, **kwargs: Any) -> None:  # type: ignore[override]
        """``env.set_task(benchmark.train_tasks[i])``; reset afterwards, as in Meta-World."""
        if task is None:
            return super().set_task(**kwargs)
        if not isinstance(task, dict) or task.get("kind") != "meta-world":
            raise TypeError(f"invalid Meta-World task: {task!r} (allowed: an entry of a benchmark's train_tasks or test_tasks)")
        self._live().set_task(json.dumps(task))


def make(task: str = "push", render_mode: str | None = None, **options: Any) -> MetaWorldEnv:
    """``MetaWorldEnv(task=task, **options)``."""
    return MetaWorldEnv(render_mode=render_mode, task=task, **options)


def make_registered(task: str, render_mode: str | None = None, **options: Any) -> MetaWorldEnv:
    """The entry point of ``gymnasium.make("metarl/MetaWorld-<task>-v3")``: Gymnasium's
    ``TimeLimit`` truncates (at 500 steps by default), the Rust env runs without a limit."""
    options.setdefault("max_episode_steps", NO_LIMIT)
    return MetaWorldEnv(render_mode=render_mode, task=task, **options)


make_registered.metadata = MetarlEnv.metadata  # type: ignore[attr-defined]


def gym_id(task: str) -> str:
    """``metarl/MetaWorld-<task>-v3``."""
    return f"metarl/MetaWorld-{_bare(task)}-v3"


def _register() -> None:
    for task in TASKS:
        env_id = gym_id(task)
        if env_id in gym.registry:
            continue
        gym.register(
            id=env_id,
            entry_point="metarl.metaworld:make_registered",
            kwargs={"task": task},
            max_episode_steps=MAX_PATH_LENGTH,
            disable_env_checker=True,
            order_enforce=False,
        )


_register()
