"""Stable-Baselines3-style learners: ``metarl.PPO("MlpPolicy", env, **hyperparameters)``,
likewise :class:`DQN` and :class:`TD3`.

A model is a metarl learner run seen through SB3's interface. Hyper-parameters take SB3's
names where the concept is the same and are mapped onto metarl's config keys (the table of each
class, :attr:`BaseAlgorithm.HYPERPARAMETERS`); metarl's own keys that SB3 has no name for
(``anneal_lr``, ``norm_obs``, ``hidden``...) are accepted as they are spelled in
``configs/<algo>.toml``. ``learn`` trains through the same code as ``metarl train``: a run
folder under ``runs/`` with ``config.toml``, ``checkpoint.safetensors``, ``metrics.csv`` and
TensorBoard events, which ``metarl eval --run`` and ``metarl train --resume`` read (for
registry environments). The learned bits are the learner's own: a seeded ``learn(N)`` equals
``metarl train`` with the same config.

Environments: a metarl registry name or Gymnasium id (``"cartpole"``, ``"metarl/CartPole-v0"``,
a ``metarl.make(...)`` env) runs natively in Rust; any other ``gymnasium.Env`` (an instance, or
a registered id made with ``gymnasium.make``) is stepped by calling back into Python.

A new learner is one subclass: its ``ALGO`` name and its ``HYPERPARAMETERS`` table.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any, Callable, ClassVar

import gymnasium as gym
import numpy as np

from . import _core
from .envs import GYM_IDS, NO_LIMIT, MetarlEnv, space_from_json

#: Values of ``policy`` (metarl's learners have one network family: MLPs).
POLICIES = ("MlpPolicy",)
#: Keys of ``policy_kwargs``.
POLICY_KWARGS = ("net_arch", "activation_fn")
#: Settings every learner takes, beyond its hyper-parameters.
COMMON = (
    "seed", "verbose", "tensorboard_log", "policy_kwargs", "device", "runs", "checkpoint_every",
    "eval_episodes", "env_kwargs",
)
#: Seed stream of ``predict(deterministic=False)``: ``derive_seed(seed, [PREDICT_STREAM, k])``
#: for the model's ``k``-th such call (training's streams are the learners' own).
PREDICT_STREAM = 1_000
#: File suffix of saved models (SB3 appends ``.zip`` the same way).
SUFFIX = ".safetensors"

Callback = Callable[[dict[str, Any]], Any]


class _Map:
    """How one SB3 hyper-parameter becomes metarl config keys: ``key`` in the learner's
    section (``None``: a top-level key), converted by ``convert(value, settings)``, which
    returns ``{key: value}`` pairs and may read the other settings (PPO's ``batch_size``
    needs ``n_steps`` and ``n_envs``)."""

    def __init__(self, key: str | None, convert: Callable[..., dict[str, Any]] | None = None, section: bool = True):
        self.key = key
        self.convert = convert
        self.section = section


def _number(name: str, value: Any, kind: type = float) -> Any:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
        what = "an integer" if kind is int else "a number"
        raise TypeError(f"invalid type for `{name}`: {type(value).__name__} (allowed: {what})")
    if kind is int:
        if float(value) != int(value):
            raise ValueError(f"invalid value for `{name}`: {value!r} (allowed: an integer)")
        return int(value)
    return float(value)


def _learning_rate(name: str, value: Any, _: dict[str, Any]) -> dict[str, Any]:
    if callable(value):
        raise TypeError(
            f"invalid type for `{name}`: a schedule (allowed: a number; metarl's PPO anneals it "
            "linearly to 0 over the run with anneal_lr=True)"
        )
    return {"learning_rate": _number(name, value)}


def _steps_per_train(name: str, value: Any, key: str) -> dict[str, Any]:
    """SB3's ``train_freq``: an int or ``(n, "step")``; metarl counts steps, not episodes."""
    if isinstance(value, (tuple, list)):
        if len(value) != 2 or value[1] != "step":
            raise ValueError(
                f"invalid value for `{name}`: {value!r} (allowed: an integer or (n, \"step\"); "
                "metarl trains every n environment steps, not every n episodes)"
            )
        value = value[0]
    return {key: _number(name, value, int)}


def _only(name: str, allowed: Any, why: str) -> Callable[..., dict[str, Any]]:
    """A setting metarl has one value of: that value is accepted, others are errors."""

    def convert(key: str, value: Any, _: dict[str, Any]) -> dict[str, Any]:
        if value != allowed and not (value is allowed):
            raise ValueError(f"invalid value for `{key}`: {value!r} (allowed: {allowed!r}; {why})")
        return {}

    return convert


def _ppo_batch_size(name: str, value: Any, s: dict[str, Any]) -> dict[str, Any]:
    size = _number(name, value, int)
    rollout = int(s.get("n_steps", 2048)) * int(s.get("n_envs", 1))
    if size < 1 or rollout % size != 0:
        divisors = [d for d in range(1, rollout + 1) if rollout % d == 0]
        shown = ", ".join(map(str, divisors[-8:]))
        raise ValueError(
            f"invalid value for `batch_size`: {value!r} (allowed: a divisor of n_steps * n_envs "
            f"= {rollout}, e.g. {shown}; metarl splits each rollout into equal minibatches)"
        )
    return {"num_minibatches": rollout // size}


def _clip_range_vf(name: str, value: Any, s: dict[str, Any]) -> dict[str, Any]:
    if value is None:
        return {"clip_vloss": False}
    clip = s.get("clip_range", 0.2)
    if _number(name, value) != float(clip):
        raise ValueError(
            f"invalid value for `clip_range_vf`: {value!r} (allowed: None, or clip_range = {clip}; "
            "metarl clips the value loss by the policy's clip range)"
        )
    return {"clip_vloss": True}


def _target_kl(name: str, value: Any, _: dict[str, Any]) -> dict[str, Any]:
    return {"target_kl": 0.0 if value is None else _number(name, value)}


def _action_noise(name: str, value: Any, _: dict[str, Any]) -> dict[str, Any]:
    """SB3's ``NormalActionNoise(mean=0, sigma=s)`` (in the action box scaled to [-1, 1], as
    SB3's TD3 adds it) is metarl's ``exploration_noise`` in units of the half-range."""
    if value is None:
        return {"exploration_noise": 0.0}
    mu = getattr(value, "_mu", None)
    sigma = getattr(value, "_sigma", None)
    if type(value).__name__ != "NormalActionNoise" or sigma is None:
        raise ValueError(
            f"invalid value for `action_noise`: {value!r} (allowed: None or "
            "NormalActionNoise(mean=0, sigma=s) with one s for every dimension)"
        )
    sigma = np.asarray(sigma, dtype=np.float64).ravel()
    if np.any(np.asarray(mu) != 0) or np.any(sigma != sigma[0]):
        raise ValueError(
            f"invalid value for `action_noise`: mean {np.asarray(mu).tolist()}, sigma "
            f"{sigma.tolist()} (allowed: mean 0 and the same sigma in every dimension)"
        )
    return {"exploration_noise": float(sigma[0])}


def _rename(key: str, kind: type = float) -> Callable[..., dict[str, Any]]:
    return lambda name, value, _: {key: _number(name, value, kind)}


def _flag(key: str) -> Callable[..., dict[str, Any]]:
    def convert(name: str, value: Any, _: dict[str, Any]) -> dict[str, Any]:
        if not isinstance(value, (bool, np.bool_)):
            raise TypeError(f"invalid type for `{name}`: {type(value).__name__} (allowed: True, False)")
        return {key: bool(value)}

    return convert


_NO_GRADIENT_STEPS = _only("gradient_steps", 1, "metarl takes one gradient step per training step")


class BaseAlgorithm:
    """What every SB3-style learner shares; a subclass names its learner (``ALGO``) and its
    hyper-parameter table (``HYPERPARAMETERS``: SB3 name -> converter returning metarl keys of
    the learner's section)."""

    ALGO: ClassVar[str] = ""
    HYPERPARAMETERS: ClassVar[dict[str, Callable[..., dict[str, Any]]]] = {}
    #: metarl's own keys of the learner's section that SB3 has no name for.
    NATIVE: ClassVar[tuple[str, ...]] = ()
    #: Top-level config keys a learner's hyper-parameters may set (PPO's ``n_envs``).
    TOP_LEVEL: ClassVar[dict[str, str]] = {}

    def __init__(
        self,
        policy: str,
        env: Any,
        *,
        seed: int | None = None,
        verbose: int = 0,
        tensorboard_log: str | os.PathLike | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        device: str = "auto",
        runs: str | os.PathLike | None = None,
        checkpoint_every: int | None = None,
        eval_episodes: int = 0,
        env_kwargs: dict[str, Any] | None = None,
        **hyperparameters: Any,
    ):
        if policy not in POLICIES:
            raise ValueError(f"invalid value for `policy`: {policy!r} (allowed: {', '.join(POLICIES)})")
        if device not in ("auto", "cpu"):
            raise ValueError(f"invalid value for `device`: {device!r} (allowed: 'auto', 'cpu'; metarl runs on the CPU)")
        self.verbose = int(verbose)
        self.seed = seed
        self.runs = Path(runs if runs is not None else tensorboard_log if tensorboard_log is not None else "runs")
        self.env, self._py_env, env_table = _resolve_env(env, dict(env_kwargs or {}))
        config: dict[str, Any] = {"algo": self.ALGO, "env": env_table, "eval_episodes": int(eval_episodes)}
        if seed is not None:
            config["seed"] = _number("seed", seed, int)
        if checkpoint_every is not None:
            config["checkpoint_every"] = _number("checkpoint_every", checkpoint_every, int)
        section = self._section(hyperparameters, policy_kwargs or {})
        for sb3, key in self.TOP_LEVEL.items():
            if sb3 in hyperparameters:
                config[key] = _number(sb3, hyperparameters[sb3], int)
        if self._py_env is not None and config.get("num_envs", 1) != 1:
            raise ValueError(
                f"invalid value for `n_envs`: {config['num_envs']} (allowed: 1 with a Python "
                "environment instance, which is one environment; metarl's own environments, "
                "given by name, take any n_envs)"
            )
        config[self.ALGO] = section
        self._config = config
        #: The run folder of the last ``learn`` (``None`` before the first).
        self.run_dir: Path | None = None
        self._checkpoint: Path | None = None
        self._handle: Any = None
        #: Environment steps trained so far (SB3's ``num_timesteps``).
        self.num_timesteps = 0
        try:
            self._handle = _core.fresh_policy(self._config, self._py_env)
        except ValueError as e:
            raise ValueError(self._explain(str(e))) from None
        self.observation_space = self.env.observation_space
        self.action_space = self.env.action_space
        self._action_start = int(env_table.get("action_start", 0))

    # --- hyper-parameters ---------------------------------------------------------------

    def _section(self, hp: dict[str, Any], policy_kwargs: dict[str, Any]) -> dict[str, Any]:
        out: dict[str, Any] = {}
        accepted = sorted(set(self.HYPERPARAMETERS) | set(self.NATIVE) | set(self.TOP_LEVEL) | set(COMMON))
        for name, value in hp.items():
            if name in self.TOP_LEVEL:
                continue
            if name in self.HYPERPARAMETERS:
                out.update(self.HYPERPARAMETERS[name](name, value, hp))
            elif name in self.NATIVE:
                out[name] = value
            else:
                raise ValueError(
                    f"unknown hyper-parameter `{name}` for metarl.{type(self).__name__} "
                    f"(accepted: {', '.join(accepted)})"
                )
        out.update(_policy_kwargs(policy_kwargs))
        return out

    def _explain(self, message: str) -> str:
        """A config error from Rust names metarl's key (``ppo.num_steps``); say which SB3
        name set it."""
        for sb3, metarl_key in self._sb3_names().items():
            if f"`{self.ALGO}.{metarl_key}`" in message or f"{self.ALGO}.{metarl_key}" in message:
                return f"{message} (set through `{sb3}`)"
        return message

    def _sb3_names(self) -> dict[str, str]:
        names = {}
        for sb3, convert in self.HYPERPARAMETERS.items():
            try:
                keys = list(convert(sb3, 1, {"n_steps": 1, "n_envs": 1}))
            except (TypeError, ValueError):
                continue
            if keys:
                names[sb3] = keys[0]
        return names

    # --- training -------------------------------------------------------------------------

    def learn(
        self,
        total_timesteps: int,
        callback: Callback | Any | None = None,
        log_interval: int | None = None,
        tb_log_name: str | None = None,
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> "BaseAlgorithm":
        """Trains for ``total_timesteps`` more environment steps (rounded down to whole
        iterations, at least one) and returns the model, as SB3's ``learn`` does; a later call
        continues the same learner. ``callback`` is called after every iteration with the
        metrics (see :func:`metrics_callback`); returning ``False`` stops training.
        ``log_interval``, ``tb_log_name`` and ``reset_num_timesteps`` are accepted for SB3's
        signature: every iteration is logged to the run folder, whose step counts always
        continue."""
        steps = _number("total_timesteps", total_timesteps, int)
        if steps < 1:
            raise ValueError(f"invalid value for `total_timesteps`: {total_timesteps!r} (allowed: at least 1)")
        user = _iteration_hook(callback)

        def hook(metrics: dict[str, Any]) -> bool:
            # Known from the first iteration on, so an exception leaves the model holding the
            # folder a later learn() continues from its last checkpoint.
            self.run_dir = Path(metrics["run_dir"])
            return True if user is None else user(metrics)

        quiet = not (progress_bar or self.verbose >= 1)
        if self.run_dir is None and self._checkpoint is not None:
            self.run_dir = Path(_core.adopt_model(os.fspath(self._checkpoint), os.fspath(self.runs)))
        # Exceptions from the callback or a Python environment arrive as themselves.
        summary, run_dir = _core.learn(
            self._config,
            steps,
            runs=os.fspath(self.runs),
            quiet=quiet,
            callback=hook,
            env=self._py_env,
            run_dir=None if self.run_dir is None else os.fspath(self.run_dir),
        )
        self.run_dir = Path(run_dir)
        self.summary = json.loads(summary)
        self.num_timesteps = int(self.summary["global_step"])
        self._handle = _core.model_policy(os.fspath(self.run_dir / "checkpoint.safetensors"))
        if self.verbose >= 1:
            print(f"metarl.{type(self).__name__}: {self.num_timesteps} steps, run folder {self.run_dir}")
        return self

    # --- acting ---------------------------------------------------------------------------

    def predict(
        self,
        observation: Any,
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, Any]:
        """The policy's actions for one observation or a batch (leading axis), and the
        recurrent state (``None``: metarl's policies are MLPs). ``deterministic=True``: PPO's
        clipped mean or most likely class, DQN's greedy action, TD3's actor. ``False`` (SB3's
        default): the learner's exploring actions at its current step (PPO samples its policy,
        DQN is epsilon-greedy, TD3 adds its exploration noise), drawn from a stream derived
        from the model's seed and a count of such calls, so a seeded model's sequence of
        predictions repeats."""
        obs = np.asarray(observation, dtype=np.float32)
        shape = self.observation_space.shape
        single = obs.shape == tuple(shape)
        if not single and obs.shape[1:] != tuple(shape):
            raise ValueError(
                f"invalid observation shape {obs.shape} (allowed: {tuple(shape)} for one observation "
                f"or (n, {', '.join(map(str, shape))}) for a batch)"
            )
        raw = np.ascontiguousarray(obs, dtype="<f4").tobytes()
        if deterministic:
            out = self._handle.act(raw)
        else:
            self._sampled = getattr(self, "_sampled", 0) + 1
            stream = _core.derive_seed(int(self.seed or 0), [PREDICT_STREAM, self._sampled])
            out = self._handle.act_sampled(raw, stream)
        if isinstance(out, bytes):
            a = np.frombuffer(out, dtype="<f4").astype(np.float32).reshape((-1,) + self.action_space.shape)
        else:
            a = np.asarray(out, dtype=np.int64) + self._action_start
        return (a[0] if single else a), state

    # --- files ------------------------------------------------------------------------------

    def save(self, path: str | os.PathLike) -> Path:
        """Writes the model (the run's latest checkpoint: learner, config, environment states)
        to ``path``, adding ``.safetensors`` when it has no suffix; returns the path written."""
        source = self._checkpoint if self.run_dir is None else self.run_dir / "checkpoint.safetensors"
        if source is None:
            raise ValueError(f"metarl.{type(self).__name__}.save: nothing learned yet (call learn first)")
        dest = Path(path)
        if dest.suffix == "":
            dest = dest.with_suffix(SUFFIX)
        dest.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=dest.parent, prefix=f".{dest.name}.")
        os.close(fd)
        try:
            shutil.copyfile(source, tmp)
            os.replace(tmp, dest)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
        return dest

    @classmethod
    def load(cls, path: str | os.PathLike, env: Any = None, **kwargs: Any) -> "BaseAlgorithm":
        """The model saved by :meth:`save` (or a run folder's checkpoint): predicts at once,
        and ``learn`` continues it in a new run folder under ``runs``. ``env`` is needed only
        for models trained on a Python environment (to continue learning on it)."""
        p = Path(path)
        if p.is_dir():
            p = p / "checkpoint.safetensors"
        elif not p.exists() and p.suffix == "":
            p = p.with_suffix(SUFFIX)
        if not p.is_file():
            raise FileNotFoundError(f"{p}: no such model file")
        handle = _core.model_policy(os.fspath(p))
        if handle.algo != cls.ALGO:
            raise ValueError(f"{p} holds a {handle.algo} model; load it with metarl.{handle.algo.upper()}.load")
        config = json.loads(handle.config)
        model = cls.__new__(cls)
        model.verbose = int(kwargs.pop("verbose", 0))
        model.runs = Path(kwargs.pop("runs", "runs"))
        if kwargs:
            raise TypeError(f"load: unexpected arguments {sorted(kwargs)} (accepted: env, verbose, runs)")
        python_env = bool(config["env"].get("python", False))
        if python_env:
            model.env = model._py_env = None
        else:
            model._py_env = None
            env_opts = {k: v for k, v in config["env"].items() if k != "name"}
            model.env = MetarlEnv(config["env"]["name"], **env_opts)
        model._config = config
        model.seed = config.get("seed")
        model.run_dir = None
        model._checkpoint = p
        model._handle = handle
        model.num_timesteps = int(handle.steps_done)
        obs_space, act_space = handle.spaces()
        model._action_start = int(config["env"].get("action_start", 0))
        model.observation_space = space_from_json(obs_space)
        model.action_space = space_from_json(act_space)
        if isinstance(model.action_space, gym.spaces.Discrete) and model._action_start:
            model.action_space = gym.spaces.Discrete(int(model.action_space.n), start=model._action_start)
        if python_env and env is not None:
            model.set_env(env)
        return model

    def get_env(self) -> Any:
        """The environment the model trains on."""
        return self.env

    def set_env(self, env: Any) -> None:
        """Trains on ``env`` from the next ``learn`` on: a model of a Python environment
        takes another instance with the same spaces (a model loaded without one needs this
        to learn); a model of a metarl environment keeps its own, recorded in its config."""
        if not self._config["env"].get("python", False):
            raise ValueError(
                f"set_env: this model trains on metarl's `{self._config['env']['name']}` natively; "
                "make a new model for another environment"
            )
        env = gym.make(env) if isinstance(env, str) else env
        if not isinstance(env, gym.Env):
            raise TypeError(f"invalid type for `env`: {type(env).__name__} (allowed: a gymnasium.Env)")
        for what in ("observation_space", "action_space"):
            mine, theirs = getattr(self, what), getattr(env, what)
            if getattr(mine, "shape", None) != getattr(theirs, "shape", None) or getattr(mine, "n", None) != getattr(theirs, "n", None):
                raise ValueError(f"set_env: the environment's {what} is {theirs}; the model's is {mine}")
        self.env = self._py_env = env


def _policy_kwargs(kw: dict[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in kw.items():
        if k == "net_arch":
            out["hidden"] = _net_arch(v)
        elif k == "activation_fn":
            name = getattr(v, "__name__", str(v)).lower()
            if name not in ("tanh", "relu"):
                raise ValueError(
                    f"invalid value for `policy_kwargs['activation_fn']`: {v!r} "
                    "(allowed: torch.nn.Tanh, torch.nn.ReLU, 'tanh', 'relu')"
                )
            out["activation"] = name
        else:
            raise ValueError(f"unknown key `{k}` in policy_kwargs (accepted: {', '.join(POLICY_KWARGS)})")
    return out


def _net_arch(v: Any) -> list[int]:
    if isinstance(v, dict):
        parts = {k: list(x) for k, x in v.items()}
        if set(parts) - {"pi", "vf", "qf"} or len({tuple(x) for x in parts.values()}) != 1:
            raise ValueError(
                f"invalid value for `policy_kwargs['net_arch']`: {v!r} (allowed: a list of widths, "
                "or a dict of pi/vf/qf with the same widths; metarl's networks share one shape)"
            )
        v = next(iter(parts.values()))
    try:
        widths = [int(x) for x in v]
    except (TypeError, ValueError):
        raise ValueError(f"invalid value for `policy_kwargs['net_arch']`: {v!r} (allowed: a list of widths, e.g. [64, 64])") from None
    if any(float(x) != int(x) or int(x) < 1 for x in v):
        raise ValueError(f"invalid value for `policy_kwargs['net_arch']`: {v!r} (allowed: positive integer widths)")
    return widths


def _resolve_env(env: Any, env_kwargs: dict[str, Any]) -> tuple[Any, Any, dict[str, Any]]:
    """``(gymnasium env, Python env for Rust to step or None, [env] table)``: metarl's own
    environments run natively (by name or Gymnasium id, options in ``env_kwargs``, or made by
    ``gymnasium.make``, whose spec keeps the options); any other ``gymnasium.Env`` is stepped
    through Python."""
    if isinstance(env, str):
        name = _registry_name(env)
        if name is not None:
            return MetarlEnv(name, **env_kwargs), None, {"name": name, **env_kwargs}
        env = gym.make(env, **env_kwargs)
    elif env_kwargs:
        raise TypeError("env_kwargs: only with an environment given by name or Gymnasium id")
    if not isinstance(env, gym.Env):
        raise TypeError(
            f"invalid type for `env`: {type(env).__name__} (allowed: a metarl env name such as "
            "'cartpole', a Gymnasium id, or a gymnasium.Env)"
        )
    spec = getattr(env, "spec", None)
    if isinstance(env.unwrapped, MetarlEnv) and spec is not None and "name" in (spec.kwargs or {}):
        options = {k: v for k, v in spec.kwargs.items() if k not in ("name", "render_mode")}
        # gymnasium.make enforces the limit with its TimeLimit wrapper around a Rust env
        # without one; natively, the Rust env enforces the same limit itself.
        limit = spec.max_episode_steps
        if limit is not None:
            options["max_episode_steps"] = NO_LIMIT if limit < 1 else int(limit)
        name = spec.kwargs["name"]
        return MetarlEnv(name, **options), None, {"name": name, **options}
    label = spec.id if spec is not None else type(env.unwrapped).__name__
    table: dict[str, Any] = {"name": label, "python": True}
    start = int(getattr(env.action_space, "start", 0)) if isinstance(env.action_space, gym.spaces.Discrete) else 0
    if start != 0:
        # Gymnasium's Discrete(n, start): metarl's learners pick indices 0..n; the record
        # keeps the offset so a loaded model predicts the environment's own actions.
        table["action_start"] = start
    return env, env, table


def _registry_name(s: str) -> str | None:
    if s in GYM_IDS:
        return s
    for name, short in GYM_IDS.items():
        if s == f"metarl/{short}-v0":
            return name
    return None


def _iteration_hook(callback: Any) -> Callable[[dict[str, Any]], bool] | None:
    """One callable for Rust to call after each iteration: ``callback`` may be a function of
    the metrics dict, an object with ``on_iteration(metrics)``, or a list of them; training
    stops when any of them returns ``False`` (``None`` and ``True`` continue)."""
    if callback is None:
        return None
    parts = list(callback) if isinstance(callback, (list, tuple)) else [callback]
    calls = []
    for c in parts:
        if hasattr(c, "on_iteration"):
            calls.append(c.on_iteration)
        elif callable(c):
            calls.append(c)
        else:
            raise TypeError(
                f"invalid type for `callback`: {type(c).__name__} (allowed: a function of the metrics "
                "dict, an object with on_iteration(metrics), or a list of them)"
            )

    def hook(metrics: dict[str, Any]) -> bool:
        keep = True
        for call in calls:
            if call(metrics) is False:
                keep = False
        return keep

    return hook


def metrics_callback(metrics: dict[str, Any]) -> None:
    """What a callback receives after each iteration (documentation only): ``steps``
    (environment steps so far), ``iteration`` and ``iterations`` (of this run), ``run_dir``,
    ``episode_return`` / ``episode_length`` / ``success_rate`` (means over the episodes that
    finished in the iteration, NaN when none did), and every ``metrics.csv`` column by its
    name (``losses/policy_loss``, ``charts/learning_rate``, ...)."""


class PPO(BaseAlgorithm):
    """PPO (CleanRL's continuous PPO, metarl's defaults) with SB3's names: ``learning_rate``,
    ``n_steps``, ``batch_size`` (minibatch size; must divide ``n_steps * n_envs``),
    ``n_epochs``, ``gamma``, ``gae_lambda``, ``clip_range``, ``clip_range_vf`` (None or
    ``clip_range``), ``normalize_advantage``, ``ent_coef``, ``vf_coef``, ``max_grad_norm``,
    ``target_kl``, ``n_envs`` (copies of a registry env)."""

    ALGO = "ppo"
    HYPERPARAMETERS = {
        "learning_rate": _learning_rate,
        "n_steps": _rename("num_steps", int),
        "batch_size": _ppo_batch_size,
        "n_epochs": _rename("update_epochs", int),
        "gamma": _rename("gamma"),
        "gae_lambda": _rename("gae_lambda"),
        "clip_range": _rename("clip_coef"),
        "clip_range_vf": _clip_range_vf,
        "normalize_advantage": _flag("norm_adv"),
        "ent_coef": _rename("ent_coef"),
        "vf_coef": _rename("vf_coef"),
        "max_grad_norm": _rename("max_grad_norm"),
        "target_kl": _target_kl,
        "use_sde": _only("use_sde", False, "metarl's Gaussian has a state-independent log-std"),
    }
    NATIVE = ("anneal_lr", "norm_obs", "obs_clip", "norm_reward", "reward_clip", "hidden", "activation", "init_log_std", "adam_eps")
    TOP_LEVEL = {"n_envs": "num_envs"}


# SB3's names the off-policy learners (DQN, TD3, and SAC next) share, with metarl's keys.
_OFF_POLICY = {
    "learning_rate": _learning_rate,
    "buffer_size": _rename("buffer_size", int),
    "learning_starts": _rename("learning_starts", int),
    "batch_size": _rename("batch_size", int),
    "tau": _rename("tau"),
    "gamma": _rename("gamma"),
}


class DQN(BaseAlgorithm):
    """DQN (CleanRL's ``dqn.py``, metarl's defaults) with SB3's names: ``learning_rate``,
    ``buffer_size``, ``learning_starts``, ``batch_size``, ``tau``, ``gamma``, ``train_freq``,
    ``target_update_interval``, ``exploration_fraction``, ``exploration_initial_eps``,
    ``exploration_final_eps``, ``max_grad_norm``."""

    ALGO = "dqn"
    HYPERPARAMETERS = {
        **_OFF_POLICY,
        "train_freq": lambda n, v, _: _steps_per_train(n, v, "train_frequency"),
        "gradient_steps": _NO_GRADIENT_STEPS,
        "target_update_interval": _rename("target_network_frequency", int),
        "exploration_fraction": _rename("exploration_fraction"),
        "exploration_initial_eps": _rename("start_e"),
        "exploration_final_eps": _rename("end_e"),
        "max_grad_norm": _rename("max_grad_norm"),
    }
    NATIVE = ("anneal_lr", "hidden", "activation", "loss", "huber_delta", "double_q", "adam_eps")
    TOP_LEVEL = {"steps_per_iteration": "steps_per_iteration"}


class TD3(BaseAlgorithm):
    """TD3 (CleanRL's ``td3_continuous_action.py``, metarl's defaults) with SB3's names:
    ``learning_rate``, ``buffer_size``, ``learning_starts``, ``batch_size``, ``tau``,
    ``gamma``, ``policy_delay``, ``target_policy_noise``, ``target_noise_clip``,
    ``action_noise`` (``NormalActionNoise(0, sigma)``); ``train_freq`` and
    ``gradient_steps`` only 1."""

    ALGO = "td3"
    HYPERPARAMETERS = {
        **_OFF_POLICY,
        "train_freq": _only("train_freq", 1, "metarl's TD3 trains after every environment step"),
        "gradient_steps": _NO_GRADIENT_STEPS,
        "policy_delay": _rename("policy_frequency", int),
        "target_policy_noise": _rename("policy_noise"),
        "target_noise_clip": _rename("noise_clip"),
        "action_noise": _action_noise,
    }
    NATIVE = ("hidden", "activation", "exploration_noise", "adam_eps")
    TOP_LEVEL = {"steps_per_iteration": "steps_per_iteration"}
