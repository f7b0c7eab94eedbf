"""metarl from Python.

- ``metarl.make("reach", target=[0.3, 0.0, 1.0])``: a ``gymnasium.Env`` for every registry
  environment; ``gymnasium.make("metarl/HalfCheetahMorph-v0", leg_scale=1.4)`` works too
  (every environment is registered under ``metarl/<Id>-v0``, see ``metarl.envs.GYM_IDS``);
  with ``render_mode="rgb_array"``, ``render()`` returns an ``(H, W, 3)`` ``uint8`` frame.
- ``metarl.make_vec("reach", num_envs=8)``: a ``gymnasium.vector.VectorEnv`` stepping all
  copies in Rust without the GIL (also ``gymnasium.make_vec("metarl/Reach-v0", 8)``).
- ``metarl.train(config)``: every learner and study of the CLI, from a dict or a TOML file;
  returns a :class:`RunResult` whose run folder loads back with :func:`metarl.load`;
  ``metarl.resume(run_dir)`` continues an interrupted one.
- ``metarl.load_cell(study_dir, "mql-seed1")``: the trained policy of a cell of a morphology
  study, to play on the study's leg-scaled body (``make_env()``) by hand;
  ``metarl.study_status(study_dir)`` says where each cell stands and
  ``metarl.study_figure(png, [study_dir, ...])`` draws the seed's figure, also mid-run.
- ``metarl.PPO("MlpPolicy", env, n_steps=256)``, ``metarl.DQN``, ``metarl.TD3``:
  Stable-Baselines3-style models (``learn``, ``predict``, ``save``, ``load``) on metarl's
  learners and run folders, also on Gymnasium environments written in Python
  (:mod:`metarl.algorithms`).
- ``metarl.metaworld``: Meta-World's Sawyer tasks in Rust (``gymnasium.make(
  "metarl/MetaWorld-push-v3")``), its benchmarks ``ML1``, ``ML10``, ``MT10`` as task sets.
- ``metarl.meta``: meta-training with the inner loops on a Ray cluster
  (``executor = "ray"``), ``resume`` of an interrupted run, and ``run_job`` for Ray workers.

Bad input raises ``ValueError`` (bad values, unknown keys, invalid actions; the CLI's
messages) or ``TypeError`` (wrong Python types).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from . import _core
from .algorithms import DQN, PPO, TD3
from .envs import GYM_IDS, MetarlEnv, default_max_episode_steps, gym_id
from .vector import MetarlVectorEnv
from . import metaworld  # noqa: E402  (registers metarl/MetaWorld-<task>-v3)

__version__ = _core.__version__
__all__ = [
    "CellPolicy",
    "DQN",
    "PPO",
    "TD3",
    "GYM_IDS",
    "MetarlEnv",
    "MetarlVectorEnv",
    "Policy",
    "RunResult",
    "derive_seed",
    "env_names",
    "gym_id",
    "load",
    "load_cell",
    "make",
    "make_vec",
    "resume",
    "study_figure",
    "study_status",
    "train",
]


def derive_seed(seed: int, path: list[int]) -> int:
    """The seed of a sub-stream as metarl derives every stream: episode ``e`` of an evaluation
    seeded ``s`` resets with ``derive_seed(s, [e])``."""
    return int(_core.derive_seed(int(seed), [int(p) for p in path]))


def env_names() -> list[str]:
    """The registry's environment names (MuJoCo ones included when built with them)."""
    return list(_core.env_names())


def make(name: str, render_mode: str | None = None, **options: Any) -> MetarlEnv:
    """A registry environment as a ``gymnasium.Env`` (see :class:`metarl.envs.MetarlEnv`)."""
    return MetarlEnv(name, render_mode=render_mode, **options)


def make_vec(name: str, num_envs: int = 1, threads: int = 1, **options: Any) -> MetarlVectorEnv:
    """``num_envs`` copies stepped together in Rust (see :class:`metarl.vector.MetarlVectorEnv`)."""
    return MetarlVectorEnv(name, num_envs=num_envs, threads=threads, **options)


def _register() -> None:
    for name in _core.env_names():
        env_id = gym_id(name)
        if env_id in gym.registry:
            continue
        gym.register(
            id=env_id,
            entry_point="metarl.envs:make_registered",
            vector_entry_point="metarl.vector:MetarlVectorEnv",
            kwargs={"name": name},
            # `make` enforces it with Gymnasium's TimeLimit (the Rust env then has none of its
            # own, see make_registered); `make_vec` hands it to the Rust copies.
            max_episode_steps=default_max_episode_steps(name),
            # Gymnasium's checker wrappers stay off so errors keep metarl's messages.
            disable_env_checker=True,
            order_enforce=False,
        )


_register()


@dataclass
class RunResult:
    """What :func:`train` returns.

    ``kind`` is ``"train"`` (a learner run), ``"gridworld"``, ``"reach-ppo"`` or
    ``"meta-train"``; ``summary`` is the run's ``summary.json`` as a dict; ``metrics`` the
    columns of ``metrics.csv`` as numpy arrays (``NaN`` cells, and the empty cells of runs
    written before metarl spelled every missing value ``NaN``, are NaN).
    """

    kind: str
    run_dir: Path
    summary: dict[str, Any]
    metrics: dict[str, np.ndarray] = field(default_factory=dict)

    def load(self) -> Any:
        """The run's checkpoint: see :func:`load`."""
        return load(self.run_dir)


def read_metrics(run_dir: str | os.PathLike) -> dict[str, np.ndarray]:
    """``metrics.csv`` of a run folder as columns: floats (``NaN`` cells, and the empty cells
    of older runs, are NaN), or strings for a column that holds names (a study's ``method``,
    ...)."""
    path = Path(run_dir) / "metrics.csv"
    if not path.is_file():
        return {}
    lines = path.read_text().splitlines()
    if not lines:
        return {}
    header = lines[0].split(",")
    rows = [ln.split(",") for ln in lines[1:] if ln]
    out = {}
    for j, name in enumerate(header):
        cells = [r[j] if j < len(r) else "" for r in rows]
        try:
            out[name] = np.array([float(c) if c != "" else np.nan for c in cells], dtype=np.float64)
        except ValueError:
            out[name] = np.array(cells, dtype=str)
    return out


def train(
    config: dict[str, Any] | str | os.PathLike,
    *,
    runs: str | os.PathLike = "runs",
    out: str | os.PathLike | None = None,
    quiet: bool = True,
    set: list[str] | tuple[str, ...] = (),
) -> RunResult:
    """Runs a learner or a study from a config dict or a TOML file, as the CLI does.

    - no ``study`` key: a learner run (``metarl train``; ``algo = "ppo"``, ``env.name``,
      ``total_steps``, ``[ppo]``, ... as in ``configs/ppo.toml``);
    - ``study = "gridworld"``: ``metarl gridworld learn`` (``configs/gridworld.toml``);
    - ``study = "reach-ppo"``: ``metarl study reach-ppo`` (``preset``, ``seeds``, ``threads``);
    - ``study = "grasp-reach"``: ``metarl study grasp-reach`` (``preset``, ``threads``, and any
      grasp-reach config key, e.g. ``seeds`` or ``pretrain.iterations``);
    - ``study = "morphology"``: ``metarl study morphology`` (``env``, ``experiment``, ``preset``,
      ``threads``, and any morphology config key, e.g. ``seeds``, ``methods``, ``total_steps``);
    - ``study = "meta-train"``: ``metarl meta-train`` (``method``, ``executor = "ray"``, ...).

    ``set`` takes ``"key=value"`` overrides like ``--set``. Bad configs raise ``ValueError``
    before any work starts.
    """
    if isinstance(set, str):
        set = [set]
    cfg: Any = config
    if not isinstance(config, dict):
        if not isinstance(config, (str, os.PathLike)):
            raise TypeError(
                f"config: expected a dict or the path of a TOML file, got {type(config).__name__}"
            )
        cfg = os.fspath(config)
        if os.path.isdir(cfg):
            raise IsADirectoryError(f"{cfg}: is a folder, not a config file")
        if not os.path.isfile(cfg):
            raise FileNotFoundError(f"{cfg}: no such config file")
    from . import meta

    if meta.is_meta_config(cfg, list(set)):
        return meta.train(cfg, runs=runs, out=out, quiet=quiet, set=list(set))
    kind, summary, run_dir = _core.train(
        cfg, runs=os.fspath(runs), out=None if out is None else os.fspath(out), quiet=quiet, set=list(set)
    )
    return result(kind, summary, run_dir)


def result(kind: str, summary_json: str, run_dir: str | os.PathLike) -> RunResult:
    """A :class:`RunResult` from what ``_core.train`` returned."""
    return RunResult(
        kind=kind,
        run_dir=Path(run_dir),
        summary=json.loads(summary_json),
        metrics=read_metrics(run_dir),
    )


class Policy:
    """A learner run's checkpointed policy (PPO, DQN or TD3, named by ``algo``): ``act``
    gives deterministic actions (PPO's clipped mean, DQN's greedy action, TD3's actor)."""

    def __init__(self, handle: Any, run_dir: Path):
        self._p = handle
        self.run_dir = run_dir
        self.algo: str = handle.algo
        self.config = json.loads(handle.config)
        env = dict(self.config["env"])
        self.env_name = env.pop("name")
        self.env_options = env
        probe = _core.Env(self.env_name, env)
        from .envs import space_from_json

        self.observation_space = space_from_json(probe.observation_space())
        self.action_space = space_from_json(probe.action_space())

    def act(self, obs: Any) -> np.ndarray:
        """Deterministic actions for one observation or a batch of them."""
        arr = np.asarray(obs, dtype=np.float32)
        single = arr.ndim == 1
        out = self._p.act(np.ascontiguousarray(arr, dtype="<f4").tobytes())
        if isinstance(out, bytes):
            a = np.frombuffer(out, dtype="<f4").astype(np.float32)
            a = a.reshape((-1,) + self.action_space.shape)
        else:
            a = np.asarray(out, dtype=np.int64)
        return a[0] if single else a

    def evaluate(self, episodes: int = 10, seed: int = 0) -> dict[str, Any]:
        """``metarl eval`` on the run: mean return, success rate, ... as a dict."""
        return json.loads(self._p.evaluate(episodes, seed))

    def params(self) -> dict[str, Any]:
        """Policy and value parameters (float32 arrays) and their fingerprint (PPO runs;
        ValueError for DQN and TD3)."""
        p, v, fp = self._p.params()
        return {
            "policy": np.frombuffer(p, dtype="<f4").astype(np.float32),
            "value": np.frombuffer(v, dtype="<f4").astype(np.float32),
            "fingerprint": fp,
        }


def load(run_dir: str | os.PathLike) -> Any:
    """Loads a run folder back: a :class:`Policy` for learner runs, the meta-parameters
    (dict of numpy arrays plus ``fingerprint``) for meta-training runs, the summary dict for
    studies."""
    kind, obj = _core.load_run(os.fspath(run_dir))
    if kind == "train":
        return Policy(obj, Path(run_dir))
    if kind == "meta-train":
        from .meta import theta_arrays

        return theta_arrays(obj)
    return json.loads(obj)


class CellPolicy:
    """The trained policy of a cell of a morphology study (``metarl study morphology``; a
    running cell's last checkpoint, see ``finished``), loaded by :func:`load_cell`: MT-PPO's deterministic policy, or MQL's
    meta-trained actor with its GRU context (TD3-context). Step it by hand: ``reset()`` at an
    episode's start, ``act(obs)`` per observation, ``record(action, reward, obs)`` after each
    step (MQL's context reads the episode so far; MT-PPO ignores it)."""

    def __init__(self, handle: Any, study_dir: Path, cell: str):
        self._p = handle
        self.study_dir = study_dir
        self.cell = cell
        self.family: str = handle.family
        self.env_name: str = handle.env_name
        self.task: dict[str, Any] = json.loads(handle.task)
        self.max_episode_steps: int = handle.max_episode_steps
        #: Training env steps behind the policy; ``finished`` is False for a running cell's
        #: last checkpoint.
        self.env_steps: int = handle.env_steps
        self.finished: bool = handle.finished

    def make_env(self, render_mode: str | None = None) -> MetarlEnv:
        """The study's body on the task this policy was loaded for, as the study built it."""
        return MetarlEnv(
            self.env_name,
            render_mode=render_mode,
            task=self.task,
            max_episode_steps=self.max_episode_steps,
        )

    def reset(self) -> None:
        """Starts an episode (MQL's history is all zeros again)."""
        self._p.reset()

    def act(self, obs: Any) -> np.ndarray:
        """The deterministic action for one observation."""
        arr = np.ascontiguousarray(np.asarray(obs, dtype=np.float32), dtype="<f4")
        if arr.ndim != 1:
            raise ValueError(f"CellPolicy.act takes one observation; got shape {arr.shape}")
        return np.frombuffer(self._p.act(arr.tobytes()), dtype="<f4").astype(np.float32)

    def record(self, action: Any, reward: float, obs: Any) -> None:
        """Records the step just taken: ``action`` from ``obs``, which earned ``reward``."""
        a = np.ascontiguousarray(np.asarray(action, dtype=np.float32), dtype="<f4")
        o = np.ascontiguousarray(np.asarray(obs, dtype=np.float32), dtype="<f4")
        self._p.record(a.tobytes(), float(reward), o.tobytes())


def load_cell(study_dir: str | os.PathLike, cell: str, task: int = 0) -> CellPolicy:
    """The policy of cell ``cell`` (``mtppo-seed1``, ``mql-seed2``, ... as ``metarl study
    morphology --status`` lists them) of the study in ``study_dir``: the one a finished cell
    kept, or a running cell's learner at its last checkpoint; for the study's evaluation task
    ``task`` (zero-shot: 0 is the held-out body)."""
    handle = _core.load_cell(os.fspath(study_dir), str(cell), int(task))
    return CellPolicy(handle, Path(study_dir), str(cell))


def study_status(study_dir: str | os.PathLike) -> list[dict[str, Any]]:
    """Where every (method, seed) cell of the morphology study in ``study_dir`` stands, as
    ``metarl study morphology --status`` prints it: one dict per cell with ``cell``,
    ``state`` (``done``, ``running`` or ``not started``), ``env_steps``, ``total_steps``,
    ``eval_return``, ``adapted_return`` (MQL cells), ``wall_seconds`` and ``eta_seconds``
    (``None`` where there is none). Reads only headers, so it is quick and safe while the study
    runs; the live curves are in ``study_dir/tb`` (TensorBoard)."""
    return json.loads(_core.study_status(os.fspath(study_dir)))


def study_figure(
    png: str | os.PathLike, studies: list[str | os.PathLike]
) -> dict[str, Any]:
    """Draws the robust-RL seed's Figure 2 (multitask) or 3 (zero-shot) into ``png``, as
    ``metarl study morphology --figure`` does: one panel per morphology study in ``studies``
    (all of one experiment, e.g. the HalfCheetah and the Ant study), left to right. A finished
    study's panel is its own figure; a study still running is drawn as far as its cells' last
    checkpoints (safe while it runs). A ``.png`` gets its ``.svg`` beside it. Returns ``figure``
    (the path), ``files`` (every file written), ``panels``, and the PNG's ``width`` and
    ``height`` (twice the nominal 800x500 per panel)."""
    out = json.loads(_core.study_figure(os.fspath(png), [os.fspath(s) for s in studies]))
    out["figure"] = Path(out["figure"])
    return out


def resume(
    run_dir: str | os.PathLike,
    *,
    threads: int | None = None,
    quiet: bool = True,
    **meta_options: Any,
) -> RunResult:
    """Continues an interrupted run from its checkpoints with its saved config, as the CLI's
    ``--resume RUN_DIR`` does: a learner run (``metarl train``), a morphology study (finished
    cells kept, the others from their last checkpoint) or a meta-training run (then
    ``meta_options`` go to :func:`metarl.meta.resume`: ``executor``, ``ray_address``, ...).
    Only how it runs may change (``threads``, ``quiet``); the result is bit for bit the one
    an uninterrupted run gives. A folder that holds no such run raises ``ValueError``."""
    rd = os.fspath(run_dir)
    if _core.run_kind(rd) == "meta-train":
        from . import meta

        return meta.resume(rd, threads=threads, quiet=quiet, **meta_options)
    if meta_options:
        raise TypeError(f"resume: {sorted(meta_options)} apply to meta-training runs only")
    kind, summary, out = _core.resume(rd, threads=threads, quiet=quiet)
    return result(kind, summary, out)
