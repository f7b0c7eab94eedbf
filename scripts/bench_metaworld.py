"""metarl's Meta-World against Farama's metaworld 3.1.1, side by side in one run on one MuJoCo:
`.venv/bin/python scripts/bench_metaworld.py [--steps N] [--tasks push,pick-place,door-open]
[--eval]`.

1. One core: env steps/s of Meta-World's Python env (random float32 actions, a reset every
   500 steps) and of metarl's (`metarl bench env --env metaworld --num-envs 1`), per task.
2. metarl's VecEnv, 8 copies on 2 threads against 1 thread.
3. With `--eval`: Meta-World's meta-learning evaluation of a fixed policy on ML10's test
   tasks (its `metalearning_evaluation` with its default counts, timed) beside metarl's
   (`metarl bench metaworld-eval`), which runs the same protocol and episode counts.

The figures go to docs/benchmarks.md; the test suite never times anything.
"""

from __future__ import annotations

import argparse
import json
import os
import pickle
import subprocess
import time
import warnings

import mujoco
import numpy as np

warnings.filterwarnings("ignore")

import metaworld  # noqa: E402
from metaworld.sawyer_xyz_env import SawyerMocapBase  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BIN = os.environ.get("METARL_BIN", os.path.join(ROOT, "target", "release", "metarl"))


def _welds(self) -> None:
    # MuJoCo 3.17's weld has a twelfth eq_data column (tests/python/test_metaworld.py).
    if self.model.nmocap > 0 and self.model.eq_data is not None:
        for i in range(self.model.eq_data.shape[0]):
            if self.model.eq_type[i] == mujoco.mjtEq.mjEQ_WELD:
                self.model.eq_data[i] = np.array([0, 0, 0, 0, 0, 0, -1.0, 0, 0, 0, 5.0, 1.0])


SawyerMocapBase.reset_mocap_welds = _welds


def python_sps(task: str, steps: int) -> float:
    bench = metaworld.ML1(task + "-v3", seed=0)
    env = bench.train_classes[task + "-v3"]()
    env.set_task(bench.train_tasks[0])
    env.reset()
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (steps, 4)).astype(np.float32)
    t0 = time.perf_counter()
    for i in range(steps):
        _, _, _, trunc, _ = env.step(actions[i])
        if trunc:
            env.reset()
    return steps / (time.perf_counter() - t0)


def metarl_bench(*args: str) -> dict:
    out = subprocess.run([BIN, "bench", *args, "--format", "json"], capture_output=True, text=True, check=True)
    return json.loads(out.stdout)


def metarl_sps(task: str, steps: int, envs: int, threads: int) -> float:
    r = metarl_bench("env", "--env", "metaworld", "--set", f"task={task}",
                     "--num-envs", str(envs), "--threads", str(threads), "--steps", str(steps))
    return float(r["env_steps_per_sec"])


class FixedAgent:
    """Meta-World's MetaLearningAgent protocol with a fixed policy: the hand drifts forward
    and the gripper stays open; nothing adapts."""

    def init(self) -> None:
        pass

    def adapt_action(self, obs):
        return self._act(obs), {}

    def eval_action(self, obs):
        return self._act(obs)

    def _act(self, obs):
        a = np.zeros((obs.shape[0], 4), dtype=np.float32)
        a[:, 1] = 0.3
        a[:, 3] = -1.0
        return a

    def step(self, timestep) -> None:
        pass

    def adapt(self) -> None:
        pass

    def reset(self, env_mask) -> None:
        pass


def python_eval(num_evals: int) -> tuple[float, float]:
    import gymnasium as gym
    from metaworld.evaluation import metalearning_evaluation

    # 40 variations per task: 50 do not split over the 4 slots per task its default
    # meta_batch_size of 20 gives (its docstring assumes 40).
    envs = gym.make_vec("Meta-World/ML10-test", seed=0, vector_strategy="sync", total_tasks_per_cls=40)
    t0 = time.perf_counter()
    rate, _, _ = metalearning_evaluation(FixedAgent(), envs, num_evals=num_evals)
    return time.perf_counter() - t0, rate


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=5000)
    ap.add_argument("--tasks", default="push,pick-place,door-open")
    ap.add_argument("--eval", action="store_true")
    ap.add_argument("--num-evals", type=int, default=10)
    a = ap.parse_args()
    print(f"machine load {os.getloadavg()[0]:.2f}; metarl binary {BIN}")
    print("| task | Meta-World (Python) | metarl, 1 copy | ratio |")
    print("| --- | --- | --- | --- |")
    for task in a.tasks.split(","):
        py = python_sps(task, a.steps)
        rs = metarl_sps(task, a.steps * 4, 1, 1)
        print(f"| {task} | {py:,.0f} steps/s | {rs:,.0f} steps/s | **{rs / py:.1f}x** |")
    one = metarl_sps("push", a.steps * 4, 8, 1)
    two = metarl_sps("push", a.steps * 4, 8, 2)
    print(f"\nVecEnv push, 8 copies: 1 thread {one:,.0f} steps/s, 2 threads {two:,.0f} steps/s: {two / one:.2f}x")
    if a.eval:
        secs, rate = python_eval(a.num_evals)
        r = metarl_bench("metaworld-eval", "--num-evals", str(a.num_evals))
        print(f"\nML10 test evaluation of a fixed policy, {a.num_evals} rounds: Meta-World {secs:.0f} s "
              f"(success {rate:.2f}), metarl {r['seconds']:.0f} s (success {r['success_rate']:.2f}, "
              f"{r['steps']} steps): {secs / r['seconds']:.1f}x")


if __name__ == "__main__":
    main()
