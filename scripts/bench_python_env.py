"""Steps per second of PPO on the same cart-pole stepped natively (Rust) and through Python
(the learner calling back into a gymnasium.Env), plus Gymnasium's own CartPole-v1 (pure
Python), side by side: `.venv/bin/python scripts/bench_python_env.py [--steps N]`.

The figures are docs/python.md's and docs/benchmarks.md's; the test suite never times anything.
"""

import argparse
import json
import os
import tempfile
import time

import gymnasium as gym

import metarl

HP = dict(n_steps=2048, batch_size=64, n_epochs=10, seed=1)


def sps(env, steps, runs):
    model = metarl.PPO("MlpPolicy", env, runs=runs, **HP)
    t0 = time.perf_counter()
    model.learn(steps)
    return model.num_timesteps / (time.perf_counter() - t0), model.summary["sps"]


def env_only(env, steps):
    """Random-action steps per second of the environment alone, from Python."""
    env.reset(seed=0)
    t0 = time.perf_counter()
    for _ in range(steps):
        _, _, term, trunc, _ = env.step(env.action_space.sample())
        if term or trunc:
            env.reset()
    return steps / (time.perf_counter() - t0)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=20480)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as runs:
        rows = {
            "native (metarl cartpole, Rust)": sps("cartpole", args.steps, runs),
            # A bare MetarlEnv has no spec to rebuild it from, so it is stepped through Python.
            "through Python (metarl cartpole)": sps(metarl.make("cartpole"), args.steps, runs),
            "through Python (Gymnasium CartPole-v1)": sps("CartPole-v1", args.steps, runs),
        }
    rows = {k: {"learn_sps": round(v[0]), "summary_sps": round(v[1])} for k, v in rows.items()}
    rows["env only, Python loop (metarl cartpole)"] = {"steps_per_s": round(env_only(metarl.make("cartpole"), 50000))}
    rows["env only, Python loop (Gymnasium CartPole-v1)"] = {"steps_per_s": round(env_only(gym.make("CartPole-v1"), 50000))}
    print(json.dumps({"load": os.getloadavg()[0], "steps": args.steps, "ppo": HP, "rows": rows}, indent=1))


if __name__ == "__main__":
    main()
