"""Every CSV metarl writes reads with Python's `csv` module and `float()`: one spelling for
NaN (and for "no value"), no empty cells in a numeric column (issue 20). The runs cover every
CSV writer: a gridworld run, learner runs (PPO, and TD3, whose early rows have no losses),
meta-training, the grasp-reach study (its metrics, curve and pretrain files, written by the
code reach-ppo shares) and, when the binary has MuJoCo, the morphology study."""

import csv
import math

from conftest import run

# Columns that hold names, not numbers.
TEXT_COLUMNS = {"method"}


def _runs(metarl_bin, tmp_path):
    def go(*args):
        res = run(metarl_bin, *args, "--quiet", cwd=tmp_path)
        assert res.returncode == 0, (args, res.stderr)

    go("gridworld", "learn", "--scenario", "cliff", "--episodes", "50", "--out", str(tmp_path / "grid"))
    go("train", "ppo", "--env", "cartpole", "--total-steps", "512", "--num-envs", "2",
       "--set", "ppo.num_steps=128", "--out", str(tmp_path / "ppo"))
    go("train", "td3", "--env", "pendulum", "--total-steps", "300", "--set", "td3.learning_starts=200",
       "--out", str(tmp_path / "td3"))
    go("meta-train", "--preset", "smoke", "--threads", "2", "--out", str(tmp_path / "meta"))
    go("study", "grasp-reach", "--preset", "smoke", "--seeds", "1", "--out", str(tmp_path / "grasp"))
    envs = run(metarl_bin, "env", "list", "--format", "json", cwd=tmp_path)
    if '"half-cheetah"' in envs.stdout:
        go("study", "morphology", "--env", "half-cheetah", "--experiment", "zeroshot",
           "--preset", "smoke", "--seeds", "1", "--out", str(tmp_path / "morph"))


def test_every_csv_reads_with_the_csv_module_and_float(metarl_bin, tmp_path):
    _runs(metarl_bin, tmp_path)
    files = sorted(tmp_path.rglob("*.csv"))
    names = {(p.parent.name, p.name) for p in files}
    for expected in [("grid", "metrics.csv"), ("ppo", "metrics.csv"), ("td3", "metrics.csv"),
                     ("meta", "metrics.csv"), ("grasp", "curve.csv"), ("grasp", "pretrain.csv")]:
        assert expected in names, (expected, names)
    nans = 0
    for path in files:
        with open(path, newline="") as f:
            rows = list(csv.DictReader(f))
        assert rows, path
        for col in rows[0]:
            if col in TEXT_COLUMNS:
                continue
            for i, r in enumerate(rows):
                cell = r[col]
                try:
                    v = float(cell)
                except ValueError:
                    raise AssertionError(f"{path} row {i + 2} column {col}: {cell!r} is not a number")
                if math.isnan(v):
                    # One spelling: not "nan", not "" (which float() refuses anyway).
                    assert cell == "NaN", (path, col, cell)
                    nans += 1
    # The runs do have missing values (TD3's losses before learning starts, iteration 0's
    # training return), so the spelling was exercised.
    assert nans > 0
