"""Bad input from Python raises ValueError / TypeError with the CLI's messages, and never
takes the interpreter down."""

import subprocess

import numpy as np
import pytest

import metarl
from conftest import run


def cli_error(metarl_bin, *args, cwd):
    p = run(metarl_bin, *args, cwd=cwd)
    assert p.returncode == 2, p.stderr
    line = p.stderr.strip().splitlines()[-1]
    assert line.startswith("error: ")
    return line[len("error: "):]


def test_unknown_env_name_has_the_cli_message(metarl_bin, tmp_path):
    # The CLI's `--env` is a list of possible values (so --help and completion offer them):
    # clap refuses an unknown name and lists the registry; Python refuses it with the
    # library's message. Both name the value and the same set of environments.
    p = run(metarl_bin, "train", "ppo", "--env", "hopper", cwd=tmp_path)
    assert p.returncode == 2, p.stderr
    assert "invalid value 'hopper' for '--env" in p.stderr, p.stderr
    listed = p.stderr.split("[possible values: ", 1)[1].split("]", 1)[0].split(", ")
    for make in (lambda: metarl.make("hopper"), lambda: metarl.make_vec("hopper", 2)):
        with pytest.raises(ValueError) as e:
            make()
        msg = str(e.value)
        assert "hopper" in msg, msg
        allowed = msg.split("(allowed: ", 1)[1].split(")", 1)[0].split(", ")
        assert allowed == listed, (allowed, listed)
    assert "reach" in listed


def test_bad_env_options_have_the_cli_message(metarl_bin, tmp_path):
    msg = cli_error(metarl_bin, "train", "ppo", "--env", "nav2d", "--set", "env.max_sped=0.2", cwd=tmp_path)
    with pytest.raises(ValueError) as e:
        metarl.make("nav2d", max_sped=0.2)
    assert str(e.value) == msg and "max_sped" in msg
    msg = cli_error(metarl_bin, "train", "ppo", "--env", "nav2d", "--set", "env.max_speed=-1.0", cwd=tmp_path)
    with pytest.raises(ValueError) as e:
        metarl.make("nav2d", max_speed=-1.0)
    assert str(e.value) == msg and "env.max_speed" in msg
    with pytest.raises(TypeError, match="max_speed"):
        metarl.make("nav2d", max_speed=object())
    with pytest.raises(ValueError, match="leg scale|scale"):
        metarl.make("half-cheetah", leg_scale=100.0)


def test_invalid_config_files_have_the_cli_message(metarl_bin, tmp_path):
    bad = tmp_path / "bad.toml"
    for text in [
        'algo = "ppo"\ntotal_steps = 0\n',
        'algo = "ppo"\nlearning_rat = 1\n',
        'algo = "ppo"\n[ppo]\nnum_steps = "many"\n',
    ]:
        bad.write_text(text)
        msg = cli_error(metarl_bin, "train", "ppo", "--config", str(bad), cwd=tmp_path)
        with pytest.raises(ValueError) as e:
            metarl.train(bad, runs=tmp_path / "runs")
        assert str(e.value) == msg, text
    assert not (tmp_path / "runs").exists(), "nothing may run before the config is valid"


def test_invalid_config_dicts():
    with pytest.raises(ValueError, match="total_steps"):
        metarl.train({"algo": "ppo", "total_steps": 0})
    with pytest.raises(ValueError, match="learning_rat"):
        metarl.train({"algo": "ppo", "ppo": {"learning_rat": 1e-3}})
    with pytest.raises(ValueError, match="study.*gridworld, reach-ppo, grasp-reach, morphology, meta-train"):
        metarl.train({"study": "grid"})
    with pytest.raises(ValueError, match="method.*maml-fo"):
        metarl.train({"study": "meta-train", "method": "maml"})
    with pytest.raises(TypeError, match="seed"):
        metarl.train({"algo": "ppo", "seed": object()})
    with pytest.raises(TypeError, match="config"):
        metarl.train(42)
    with pytest.raises(ValueError, match="algo.*ppo"):
        metarl.train({"algo": "td9"})
    with pytest.raises(FileNotFoundError, match="missing.toml"):
        metarl.train("missing.toml")


def test_bad_actions():
    env = metarl.make("reach")
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"invalid action: component 1 is NaN"):
        env.step(np.array([0.0, np.nan, 0.0]))
    with pytest.raises(ValueError, match=r"invalid action: length 2 \(expected 3\)"):
        env.step(np.zeros(2))
    with pytest.raises(ValueError, match=r"shape \(2, 3\)"):
        env.step(np.zeros((2, 3)))
    with pytest.raises(TypeError, match="dtype"):
        env.step(np.array(["a", "b", "c"]))
    with pytest.raises(TypeError, match="dtype"):
        env.step(np.zeros(3, dtype=complex))
    # The env is still usable after refused actions.
    obs, *_ = env.step(np.zeros(3, dtype=np.float64))
    assert obs.shape == (6,)
    cp = metarl.make("cartpole")
    cp.reset(seed=0)
    with pytest.raises(ValueError, match=r"index 2 out of range \(allowed: 0..2\)"):
        cp.step(2)
    with pytest.raises(ValueError, match="out of range"):
        cp.step(-1)
    with pytest.raises(TypeError, match="integer index"):
        cp.step(0.5)
    v = metarl.make_vec("reach", 2)
    v.reset(seed=0)
    with pytest.raises(ValueError, match=r"shape \(3,\)"):
        v.step(np.zeros(3))
    with pytest.raises(ValueError, match="NaN"):
        v.step(np.full((2, 3), np.nan))


def test_bad_seeds_and_closed_envs():
    env = metarl.make("nav2d")
    with pytest.raises(ValueError, match="seed"):
        env.reset(seed=-1)
    with pytest.raises(TypeError, match="seed"):
        env.reset(seed="1")
    env.close()
    with pytest.raises(RuntimeError, match="closed"):
        env.reset(seed=0)


def test_nothing_crashes_the_interpreter():
    # Every bad call above in a fresh interpreter: it must exit normally.
    code = (
        "import metarl, numpy as np\n"
        "e = metarl.make('reach'); e.reset(seed=0)\n"
        "for a in [np.full(3, np.inf), np.zeros(7), [1, 2], None, 'x']:\n"
        "    try: e.step(a)\n"
        "    except (ValueError, TypeError): pass\n"
        "for bad in [b'', b'not json', b'{}']:\n"
        "    try: metarl._core.run_job(bad)\n"
        "    except ValueError: pass\n"
        "print('alive')\n"
    )
    import sys

    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert p.returncode == 0 and p.stdout.strip() == "alive", p.stderr
