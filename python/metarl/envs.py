"""metarl's registry environments as Gymnasium environments.

``MetarlEnv`` wraps one Rust environment (``metarl._core.Env``): observations arrive as
float32 bytes and become numpy arrays; actions are converted to float32 (or an index) and
checked in Rust, so a wrong shape or a NaN raises ``ValueError`` with the CLI's message.
"""

from __future__ import annotations

import json
import math
from typing import Any

import gymnasium as gym
import numpy as np

from . import _core

#: The environment table of the Rust registry (``metarl_envs::registry::TABLE``): one
#: ``(name, gym_id, render_fps, summary)`` per environment of this build.
ENV_TABLE = tuple(_core.env_table())

#: Gymnasium ids (``metarl/<Id>-v0``) of the registry names, short form (``Nav2d``).
GYM_IDS = {name: gid.removeprefix("metarl/").removesuffix("-v0") for name, gid, _, _ in ENV_TABLE}

#: Keyword options that choose a task instead of configuring the environment.
TASK_OPTIONS = ("task", "leg_scale", "goal", "target_velocity", "direction")


#: Render modes of every environment.
RENDER_MODES = ("rgb_array",)
#: Frames per second of ``metadata["render_fps"]``: the environments' own time steps where
#: they have one (MuJoCo bodies 0.05 s, cart-pole 0.02 s, Gymnasium's 30 for the pendulum).
RENDER_FPS = {name: fps for name, _, fps, _ in ENV_TABLE}
DEFAULT_RENDER_FPS = 20


def render_fps(name: str) -> int:
    """``metadata["render_fps"]`` of registry environment ``name``."""
    return RENDER_FPS.get(name, DEFAULT_RENDER_FPS)


def check_render_mode(render_mode: Any) -> None:
    """Accepts ``None`` and ``"rgb_array"``; anything else is a ``ValueError`` naming it."""
    if render_mode is None or (isinstance(render_mode, str) and render_mode in RENDER_MODES):
        return
    hint = " (metarl draws frames but opens no window)" if render_mode == "human" else ""
    raise ValueError(
        f"invalid value for `render_mode`: {render_mode!r} (allowed: None, "
        f"{', '.join(repr(m) for m in RENDER_MODES)}){hint}"
    )


def frame_array(frame: tuple[int, int, bytes]) -> np.ndarray:
    """A ``(height, width, 3)`` ``uint8`` array from ``_core``'s ``(height, width, bytes)``."""
    h, w, rgb = frame
    return np.frombuffer(rgb, dtype=np.uint8).reshape(h, w, 3).copy()


def gym_id(name: str) -> str:
    """The Gymnasium id of registry name ``name`` (``metarl/HalfCheetahMorph-v0``)."""
    for n, gid, _, _ in ENV_TABLE:
        if n == name:
            return gid
    raise ValueError(f"invalid env name {name!r} (allowed: {', '.join(GYM_IDS)})")


def _number_list(key: str, value: Any) -> list[float]:
    if isinstance(value, (bool, np.bool_)):
        raise TypeError(f"invalid type for `{key}`: bool (allowed: a number or a list of numbers)")
    if isinstance(value, (int, float, np.integer, np.floating)):
        out = [float(value)]
    else:
        try:
            out = [float(v) for v in value]
        except (TypeError, ValueError):
            raise TypeError(
                f"invalid type for `{key}`: {type(value).__name__} (allowed: a number or a list of numbers)"
            ) from None
    bad = [v for v in out if not np.isfinite(v)]
    if bad:
        raise ValueError(f"invalid value for `{key}`: {bad[0]} (allowed: finite numbers)")
    return out


#: Environments whose ``[env]`` options have a ``task`` key of their own (a task's name),
#: which a plain string ``task=`` option sets at construction.
NAMED_TASK_ENVS = ("metaworld",)


def task_from_options(options: dict[str, Any], env_name: str | None = None) -> dict[str, Any] | None:
    """Pops the task options (``leg_scale=1.4``, ``goal=[...]``, ``target_velocity``,
    ``direction``, or ``task={"kind": ...}``) out of ``options``; returns the task as the
    JSON object of ``metarl_core::Task``, or ``None``."""
    given = [k for k in TASK_OPTIONS if k in options]
    raw = options.get("task")
    if env_name in NAMED_TASK_ENVS and isinstance(raw, str) and not raw.lstrip().startswith("{"):
        # A plain name is the env's own `task` key (metaworld's `task = "push"`), not a task.
        given.remove("task")
    if len(given) > 1:
        raise ValueError(f"invalid task options {given}: give at most one of {', '.join(TASK_OPTIONS)}")
    if not given:
        return None
    key = given[0]
    value = options.pop(key)
    if key == "task":
        if isinstance(value, str):
            try:
                value = json.loads(value)
            except ValueError:
                shown = value if len(value) <= 200 else value[:200] + "..."
                raise ValueError(
                    f"invalid value for `task`: {shown!r} (allowed: a dict like "
                    "{'kind': 'goal', 'position': [x, y, z]}, or its JSON text)"
                ) from None
        if not isinstance(value, dict):
            raise TypeError(f"invalid type for `task`: {type(value).__name__} (allowed: a dict like {{'kind': 'goal', 'position': [x, y, z]}})")
        return value
    if key == "leg_scale":
        return {"kind": "leg-scale", "scales": _number_list(key, value)}
    if key == "goal":
        return {"kind": "goal", "position": _number_list(key, value)}
    if key == "target_velocity":
        return {"kind": "velocity", "target": _number_list(key, value)[0]}
    return {"kind": "direction", "value": _number_list(key, value)[0]}


def space_from_json(text: str) -> gym.Space:
    """A Gymnasium space from a ``metarl_core::Space`` JSON document."""
    s = json.loads(text)
    if s["kind"] == "discrete":
        return gym.spaces.Discrete(int(s["n"]))
    low = np.array([-np.inf if v is None else v for v in s["low"]], dtype=np.float32)
    high = np.array([np.inf if v is None else v for v in s["high"]], dtype=np.float32)
    return gym.spaces.Box(low=low, high=high, dtype=np.float32)


def seed_value(seed: Any) -> int | None:
    """Checks a reset seed: ``None`` or an integer in ``0..2**64``."""
    if seed is None:
        return None
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)):
        raise TypeError(f"invalid seed: {seed!r} (allowed: None or an integer >= 0)")
    seed = int(seed)
    if seed < 0 or seed >= 2**64:
        raise ValueError(f"invalid value for `seed`: {seed} (allowed: 0 <= seed < 2^64)")
    return seed


def box_action_bytes(action: Any, shape: tuple[int, ...], batch: int | None = None) -> bytes:
    """float32 bytes of a box action (``batch`` rows for vectorised envs), checked for dtype
    and shape here and for values (NaN, infinity) in Rust."""
    arr = np.asarray(action)
    if arr.dtype.kind not in "fiub":
        raise TypeError(
            f"invalid action: dtype {arr.dtype} (allowed: a float or integer array of shape "
            f"{shape if batch is None else (batch,) + shape})"
        )
    want = shape if batch is None else (batch,) + tuple(shape)
    if arr.shape != want:
        # A flat vector of the right length for a single env is fine; anything else names
        # the shapes, then Rust names the length as the CLI does.
        if not (batch is None and arr.ndim == 1):
            raise ValueError(f"invalid action: shape {arr.shape} (expected {want})")
    return np.ascontiguousarray(arr, dtype="<f4").tobytes()


def discrete_action(action: Any, n: int) -> int:
    """An index from a Python or numpy integer (0-d arrays too)."""
    arr = np.asarray(action)
    if arr.ndim != 0 or arr.dtype.kind not in "iu":
        if arr.ndim == 0 and arr.dtype.kind == "b":
            pass
        else:
            raise TypeError(
                f"invalid action: {action!r} (expected an integer index in 0..{n})"
            )
    return int(arr)


#: The episode limit the Rust side of a ``gymnasium.make`` env runs with: none in practice
#: (2^63 - 1, the largest TOML integer), because Gymnasium's ``TimeLimit`` wrapper, which
#: ``make`` adds with the registered or the given ``max_episode_steps``, is then the limit.
NO_LIMIT = 2**63 - 1


class MetarlEnv(gym.Env):
    """A metarl registry environment as a ``gymnasium.Env``.

    ``MetarlEnv("half-cheetah", leg_scale=1.4, max_episode_steps=500)``: the first argument is
    the registry name; keyword options are the environment's ``[env]`` config keys (as in a
    config file) or one task option (``leg_scale``, ``goal``, ``target_velocity``,
    ``direction``, ``task``). The environment enforces its own time limit (``truncated``),
    the built-in one or ``max_episode_steps``.

    Seeding follows Gymnasium: ``reset(seed=s)`` reseeds the Rust environment's stream with
    ``s`` (the same bits every time), ``reset()`` continues it, and the first ``reset()`` of
    a fresh environment without a seed draws one from ``np_random`` (entropy, as Gymnasium
    seeds a fresh env). Environments pickle and ``copy.deepcopy`` with their mid-episode
    Rust state: the copy steps to the same bits as the original.
    """

    #: ``rgb_array`` frames are drawn in Rust (``metarl_draw::render``, the pictures of the
    #: CLI); there is no window, so no ``human`` mode. ``render_fps`` is set per instance
    #: from :data:`RENDER_FPS`.
    metadata = {"render_modes": list(RENDER_MODES), "render_fps": DEFAULT_RENDER_FPS}

    def __init__(self, name: str, render_mode: str | None = None, **options: Any):
        if not isinstance(name, str):
            raise TypeError(f"invalid env name: {name!r} (allowed: {', '.join(_core.env_names())})")
        check_render_mode(render_mode)
        options = dict(options)
        task = task_from_options(options, name)
        self._env: Any = _core.Env(name, options)
        if task is not None:
            self._env.set_task(json.dumps(task))
        self.name = name
        #: The ``[env]`` options the Rust environment was built with (task options apart).
        self.options = options
        self.render_mode = render_mode
        self.metadata = {**type(self).metadata, "render_fps": render_fps(name)}
        self.observation_space = space_from_json(self._env.observation_space())
        self.action_space = space_from_json(self._env.action_space())
        self._obs_shape = self.observation_space.shape
        limit = self._env.max_episode_steps()
        #: The episode limit the Rust environment enforces itself (``None`` when a
        #: ``gymnasium.make`` env leaves it to Gymnasium's ``TimeLimit`` wrapper).
        self.max_episode_steps: int | None = None if limit == NO_LIMIT else limit
        self._started = False

    def _live(self) -> Any:
        if self._env is None:
            raise RuntimeError(
                f"environment `{self.name}` is closed (build a new one with metarl.make or gymnasium.make)"
            )
        return self._env

    def _obs(self, b: bytes) -> np.ndarray:
        return np.frombuffer(b, dtype="<f4").astype(np.float32).reshape(self._obs_shape)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        env = self._live()
        seed = seed_value(seed)
        super().reset(seed=seed)
        if options:
            options = dict(options)
            task = task_from_options(options)
            if options:
                raise ValueError(
                    f"unknown reset options {sorted(options)} (allowed: {', '.join(TASK_OPTIONS)})"
                )
            if task is not None:
                env.set_task(json.dumps(task))
        if seed is None and not self._started:
            # A fresh env reset without a seed starts from entropy, as Gymnasium's do:
            # `np_random` seeds itself from the OS on first use. Later unseeded resets
            # continue the Rust stream.
            seed = int(self.np_random.integers(0, 2**64, dtype=np.uint64))
        self._started = True
        return self._obs(env.reset(seed)), {}

    def step(self, action: Any):
        env = self._live()
        if isinstance(self.action_space, gym.spaces.Discrete):
            a: Any = discrete_action(action, int(self.action_space.n))
        else:
            a = box_action_bytes(action, self.action_space.shape)
        obs_b, reward, terminated, truncated, info = env.step(a)
        obs = self._obs(obs_b)
        if not math.isfinite(reward):
            raise RuntimeError(f"environment `{self.name}` returned a non-finite reward {reward}")
        info["is_success"] = info["success"]
        return obs, float(reward), bool(terminated), bool(truncated), info

    def set_task(self, **task: Any) -> None:
        """Switches the MDP: ``env.set_task(leg_scale=1.2)``, ``env.set_task(goal=[...])``."""
        t = task_from_options(dict(task))
        if t is None or len(task) != 1:
            raise ValueError(f"set_task takes exactly one of {', '.join(TASK_OPTIONS)}")
        self._live().set_task(json.dumps(t))

    @property
    def task(self) -> dict[str, Any]:
        """The task in force, as ``metarl_core::Task`` JSON."""
        return json.loads(self._live().task())

    def render(self):
        """With ``render_mode="rgb_array"``: the current state as a ``(height, width, 3)``
        ``uint8`` array (the size depends on the environment, e.g. 400 x 720 for ``reach``);
        with ``render_mode=None``: ``None``."""
        if self.render_mode is None:
            return None
        return frame_array(self._live().render())

    def close(self) -> None:
        """Frees the Rust environment; later calls raise ``RuntimeError``, a second
        ``close()`` does nothing."""
        self._env = None

    def __getstate__(self) -> dict[str, Any]:
        # The Rust environment travels as its own saved state (dynamics, random stream, step
        # count, task: `Env::save_state`), the rest as plain attributes.
        state = dict(self.__dict__)
        state["_env"] = bytes(self._live().save_state())
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        state = dict(state)
        saved = state.pop("_env")
        env = _core.Env(state["name"], state["options"])
        env.load_state(saved)
        self.__dict__.update(state)
        self._env = env


def default_max_episode_steps(name: str) -> int | None:
    """The built-in episode limit of registry env ``name`` with its default options (what
    ``gymnasium.spec("metarl/<Id>-v0").max_episode_steps`` says)."""
    return _core.Env(name).max_episode_steps()


def make_registered(name: str, render_mode: str | None = None, **options: Any) -> MetarlEnv:
    """The entry point ``gymnasium.make`` builds ``metarl/<Id>-v0`` with.

    ``make`` wraps the env in Gymnasium's ``TimeLimit`` with the registered
    ``max_episode_steps`` (the env's built-in limit) or the one it is given, which may lie
    above the built-in limit. So the Rust environment runs without a limit of its own
    (:data:`NO_LIMIT`) and the wrapper alone truncates, at exactly that many steps
    (``max_episode_steps=-1``: no limit at all, as Gymnasium defines it).
    """
    options.setdefault("max_episode_steps", NO_LIMIT)
    return MetarlEnv(name, render_mode=render_mode, **options)


# `gymnasium.make` reads the entry point's metadata (render modes) before calling it.
make_registered.metadata = MetarlEnv.metadata  # type: ignore[attr-defined]
