"""Issue 19: inputs that cannot abort the interpreter or poison an environment, and errors
that say what was wrong instead of a parser's internals. Each test reproduces a failure
reported against the first wave and holds the fix to it."""

import subprocess
import sys

import numpy as np
import pytest

import metarl


def in_fresh_interpreter(code: str) -> subprocess.CompletedProcess:
    """Runs `code` in a new interpreter: an allocation failure there would kill it (SIGABRT)
    instead of raising, which is exactly what these tests must rule out."""
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)


def test_oversized_requests_raise_instead_of_aborting(tmp_path):
    row = "." * 1000
    big_map = tmp_path / "big.map"
    big_map.write_text("S" + row[1:] + "\n" + "\n".join([row] * 1000) + "\n")
    code = (
        "import metarl\n"
        "def expect(f, *words):\n"
        "    try:\n"
        "        f()\n"
        "    except (ValueError, TypeError, RuntimeError) as e:\n"
        "        assert all(w in str(e) for w in words), str(e)\n"
        "        print('refused:', str(e)[:120])\n"
        "        return\n"
        "    raise SystemExit('accepted: ' + repr(words))\n"
        "expect(lambda: metarl.make_vec('cartpole', num_envs=10**9), 'num_envs', '4096')\n"
        "expect(lambda: metarl.make_vec('cartpole', num_envs=10**30), 'num_envs')\n"
        "expect(lambda: metarl.make_vec('cartpole', num_envs=-1), 'num_envs', 'from 1')\n"
        f"expect(lambda: metarl.train({{'study': 'gridworld', 'map': {str(big_map)!r}, 'episodes': 1}}, out={str(tmp_path / 'g')!r}, quiet=True), 'more than 1000000 cells')\n"
        f"run = metarl.train({{'algo': 'ppo', 'env': {{'name': 'cartpole'}}, 'total_steps': 256, 'ppo': {{'num_steps': 128}}}}, out={str(tmp_path / 'p')!r}, quiet=True)\n"
        "expect(lambda: run.load().evaluate(episodes=10**11), 'episodes')\n"
        "print('alive')\n"
    )
    p = in_fresh_interpreter(code)
    assert p.returncode == 0 and p.stdout.strip().endswith("alive"), (p.stdout, p.stderr[-3000:])


def test_a_nan_action_does_not_poison_a_vector_env():
    v = metarl.make_vec("reach", 3)
    v.reset(seed=0)
    actions = np.zeros((3, 3), dtype=np.float32)
    actions[1, 2] = np.nan
    with pytest.raises(ValueError, match="copy 1"):
        v.step(actions)
    # The next valid batch steps as if the bad one never came.
    obs, rewards, terminated, truncated, info = v.step(np.zeros((3, 3), dtype=np.float32))
    assert obs.shape == (3, 6) and np.isfinite(rewards).all()
    v.close()
    with pytest.raises(RuntimeError, match="closed"):
        v.step(np.zeros((3, 3), dtype=np.float32))
    with pytest.raises(RuntimeError, match="closed"):
        v.reset(seed=0)


def test_task_options_say_what_was_wrong():
    env = metarl.make("half-cheetah") if metarl._core.MUJOCO else metarl.make("nav2d")
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"invalid value for `task`: 'x' \(allowed: a dict"):
        env.reset(options={"task": "x"})
    with pytest.raises(ValueError, match=r"invalid value for `task`.*allowed: \{\"kind\": \"goal\""):
        env.reset(options={"task": {"kind": "teleport"}})
    with pytest.raises(ValueError, match=r"invalid value for `goal`: nan \(allowed: finite numbers\)"):
        env.reset(options={"goal": [0.0, float("nan")]})
    if metarl._core.MUJOCO:
        with pytest.raises(ValueError, match=r"invalid value for `leg_scale`: nan"):
            env.reset(options={"leg_scale": float("nan")})
    with pytest.raises(ValueError) as info:
        env.reset(options={"task": {"kind": "goal", "position": "far"}})
    assert "line 1 column" not in str(info.value)


def test_a_config_file_that_is_not_text_names_the_file(tmp_path):
    cfg = tmp_path / "garbage.toml"
    cfg.write_bytes(b"algo = \xff\xfe\x00")
    with pytest.raises(ValueError, match=r"garbage.toml: not UTF-8 text"):
        metarl.train(str(cfg), out=str(tmp_path / "run"), quiet=True)
    with pytest.raises((ValueError, FileNotFoundError), match=r"no such"):
        metarl.train(str(tmp_path / "missing.toml"), out=str(tmp_path / "run"), quiet=True)
    with pytest.raises((ValueError, IsADirectoryError), match=r"is a folder"):
        metarl.train(str(tmp_path), out=str(tmp_path / "run"), quiet=True)
    assert not (tmp_path / "run").exists()


def test_a_float_for_an_integer_key_is_refused_not_saturated(tmp_path):
    for value in (1e30, 1.5, float("inf")):
        with pytest.raises(ValueError, match="total_steps"):
            metarl.train({"algo": "ppo", "env": {"name": "cartpole"}, "total_steps": value}, out=str(tmp_path / "r"), quiet=True)
    assert not (tmp_path / "r").exists()
