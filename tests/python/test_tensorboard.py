"""metarl's TensorBoard event files, read back by TensorBoard's own loader."""

import csv
import json
import math

import pytest

from tensorboard.backend.event_processing import event_accumulator

from conftest import run


def test_tensorboard_reads_the_same_scalars_as_metrics_csv(metarl_bin, tmp_path):
    out = tmp_path / "run"
    res = run(metarl_bin, "gridworld", "learn", "--scenario", "cliff", "--episodes", "500",
              "--seed", "4", "--out", str(out), "-q", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    acc = event_accumulator.EventAccumulator(str(out), size_guidance={event_accumulator.SCALARS: 0})
    acc.Reload()
    tags = set(acc.Tags()["scalars"])
    assert {"return", "length", "exploration", "max_q_error", "policy_agreement"} <= tags
    with open(out / "metrics.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 500
    for tag in ["return", "max_q_error", "policy_agreement"]:
        events = acc.Scalars(tag)
        assert [e.step for e in events] == [int(r["episode"]) for r in rows]
        for e, r in zip(events, rows):
            # TensorBoard stores float32; the CSV keeps full precision.
            assert math.isclose(e.value, float(r[tag]), rel_tol=1e-6, abs_tol=1e-6), (tag, e, r)


def test_tensorboard_reads_a_morphology_study_as_its_summary(metarl_bin, tmp_path):
    """The study's boards (one run per curve in tb/) hold every evaluation of summary.json."""
    out = tmp_path / "study"
    res = run(metarl_bin, "study", "morphology", "--env", "half-cheetah", "--experiment", "zeroshot",
              "--preset", "tiny", "--seeds", "1", "--quiet", "--out", str(out), cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    with open(out / "summary.json") as f:
        summary = json.load(f)
    jobs = {f"{j['method']}-seed{j['seed']}": j for j in summary["jobs"]}
    assert set(jobs) == {"mtppo-seed1", "mql-seed1", "td3-context-seed1"}
    assert {p.name for p in (out / "tb").iterdir()} == set(jobs)
    for name, job in jobs.items():
        acc = event_accumulator.EventAccumulator(
            str(out / "tb" / name), size_guidance={event_accumulator.SCALARS: 0})
        acc.Reload()
        events = acc.Scalars("eval/return")
        assert [e.step for e in events] == [p["env_steps"] for p in job["points"]], name
        for e, p in zip(events, job["points"]):
            assert math.isclose(e.value, p["eval_return"], rel_tol=1e-6, abs_tol=1e-6), (name, e, p)
        tags = set(acc.Tags()["scalars"])
        assert {"eval/return_task0", "train/episode_return"} <= tags, (name, tags)
        # Adaptation figures belong to the adapted curve alone.
        assert ("adapt/lambda" in tags) == (job["method"] == "mql"), (name, tags)
        if job["method"] == "mql":
            lambdas = [e.value for e in acc.Scalars("adapt/lambda")]
            assert lambdas == pytest.approx([a["lambda"] for a in job["adaptation"]], rel=1e-6)
