"""metarl.train from Python for the CLI's learners and studies, and loading runs back."""

import json
import struct
import zlib

import numpy as np
import pytest

import metarl

SMALL_PPO = {
    "algo": "ppo",
    "seed": 3,
    "total_steps": 2048,
    "num_envs": 2,
    "checkpoint_every": 1,
    "eval_episodes": 3,
    "env": {"name": "nav2d"},
    "ppo": {"num_steps": 256, "num_minibatches": 4, "update_epochs": 2},
}


def png_size(path):
    """(width, height) of a PNG, after checking every chunk's CRC and that the inflated image
    data holds exactly `height` filtered rows (Python's own zlib does the decoding)."""
    b = open(path, "rb").read()
    assert b[:8] == b"\x89PNG\r\n\x1a\n", path
    at, idat, ihdr = 8, b"", None
    while at < len(b):
        (n,) = struct.unpack(">I", b[at:at + 4])
        kind, data = b[at + 4:at + 8], b[at + 8:at + 8 + n]
        (crc,) = struct.unpack(">I", b[at + 8 + n:at + 12 + n])
        assert zlib.crc32(kind + data) == crc, f"bad CRC in {kind!r}"
        if kind == b"IHDR":
            ihdr = struct.unpack(">IIBBBBB", data)
        elif kind == b"IDAT":
            idat += data
        at += 12 + n
    w, h, depth, colour = ihdr[:4]
    channels = {0: 1, 2: 3, 3: 1, 4: 2, 6: 4}[colour]
    assert len(zlib.decompress(idat)) == h * (1 + (w * channels * depth + 7) // 8)
    return w, h


def test_ppo_run_returns_arrays_and_its_checkpoint_loads_back(tmp_path):
    r = metarl.train(SMALL_PPO, runs=tmp_path, out=tmp_path / "ppo")
    assert r.kind == "train" and r.run_dir == tmp_path / "ppo"
    s = r.summary
    assert s["complete"] and s["iterations"] == 4 and s["global_step"] == 2048
    assert r.metrics["global_step"].tolist() == [512, 1024, 1536, 2048]
    assert r.metrics["losses/value_loss"].dtype == np.float64
    policy = r.load()
    assert isinstance(policy, metarl.Policy)
    assert policy.params()["fingerprint"] == s["params_fingerprint"]
    # Deterministic actions, in the action space, single and batched.
    env = metarl.make("nav2d")
    obs, _ = env.reset(seed=0)
    a = policy.act(obs)
    assert a.shape == env.action_space.shape and env.action_space.contains(a)
    assert np.array_equal(policy.act(np.stack([obs, obs]))[1], a)
    ev = policy.evaluate(episodes=2, seed=5)
    assert ev["episodes"] == 2 and ev == policy.evaluate(episodes=2, seed=5)
    # The same config (as a TOML file with the same values) gives the same bits.
    r2 = metarl.train(SMALL_PPO, runs=tmp_path, out=tmp_path / "ppo2")
    assert r2.summary["params_fingerprint"] == s["params_fingerprint"]


def test_gridworld_study(tmp_path):
    r = metarl.train(
        {"study": "gridworld", "scenario": "classic", "episodes": 3000, "seed": 1},
        runs=tmp_path,
        out=tmp_path / "grid",
    )
    assert r.kind == "gridworld"
    assert r.summary["episodes"] == 3000 and r.summary["policy_agreement"] > 0.5
    assert metarl.load(r.run_dir)["scenario"] == "classic"


def test_reach_ppo_study_smoke(tmp_path):
    r = metarl.train({"study": "reach-ppo", "preset": "smoke", "seeds": [1]}, runs=tmp_path, out=tmp_path / "study")
    assert r.kind == "reach-ppo" and r.summary["seeds"] == [1] and r.summary["targets"] == 10


def test_grasp_reach_study_smoke_with_overrides(tmp_path):
    r = metarl.train(
        {"study": "grasp-reach", "preset": "smoke", "seeds": [1], "threads": 2},
        runs=tmp_path,
        out=tmp_path / "grasp",
    )
    assert r.kind == "grasp-reach" and r.summary["preset"] == "smoke" and r.summary["seeds"] == [1]
    assert [m["method"] for m in r.summary["methods"]][-1] == "random"
    assert (r.run_dir / "report.md").is_file() and (r.run_dir / "success_vs_iteration.png").is_file()


def test_morphology_study_tiny_on_the_cheetah(tmp_path):
    r = metarl.train(
        {
            "study": "morphology",
            "env": "half-cheetah",
            "experiment": "zeroshot",
            "preset": "tiny",
            "seeds": [1],
            "methods": ["mtppo"],
        },
        runs=tmp_path,
        out=tmp_path / "morph",
    )
    assert r.kind == "morphology" and r.summary["env"] == "half-cheetah"
    assert r.summary["experiment"] == "zeroshot" and r.summary["seeds"] == [1]
    assert [m["method"] for m in r.summary["results"]] == ["mtppo"]
    assert (r.run_dir / "return_vs_steps.png").is_file()
    # The finished cell as --status shows it: its last evaluation, nothing left to run.
    (cell,) = metarl.study_status(r.run_dir)
    last = r.summary["jobs"][0]["points"][-1]
    assert cell["cell"] == "mtppo-seed1" and cell["state"] == "done"
    assert cell["env_steps"] == last["env_steps"] and cell["eval_return"] == last["eval_return"]
    assert cell["adapted_return"] is None and cell["eta_seconds"] is None
    assert (r.run_dir / "tb" / "mtppo-seed1").is_dir()
    with pytest.raises(ValueError, match="not a run folder"):
        metarl.study_status(tmp_path / "nothing")


def test_morphology_study_needs_a_body_and_an_experiment(tmp_path):
    with pytest.raises(ValueError, match="needs `env`"):
        metarl.train({"study": "morphology", "preset": "tiny"}, runs=tmp_path)
    with pytest.raises(ValueError, match="experiment"):
        metarl.train({"study": "morphology", "env": "ant", "experiment": "both"}, runs=tmp_path)


def test_meta_train_local_and_theta_loads_back(tmp_path):
    r = metarl.train({"study": "meta-train", "preset": "smoke"}, runs=tmp_path, out=tmp_path / "meta")
    assert r.kind == "meta-train" and r.summary["complete"] and r.summary["executor"].startswith("local")
    theta = r.load()
    assert theta["fingerprint"] == r.summary["theta_fingerprint"]
    assert theta["policy"].dtype == np.float32 and theta["policy"].size > 100
    assert r.metrics["iteration"].tolist() == [0.0, 1.0]


def test_td3_run_loads_back_as_a_policy(tmp_path):
    cfg = {
        "algo": "td3",
        "seed": 2,
        "total_steps": 600,
        "steps_per_iteration": 200,
        "eval_episodes": 2,
        "env": {"name": "pendulum"},
        "td3": {"learning_starts": 300, "batch_size": 32, "buffer_size": 1000, "hidden": [32]},
    }
    r = metarl.train(cfg, runs=tmp_path, out=tmp_path / "td3")
    policy = r.load()
    assert isinstance(policy, metarl.Policy) and policy.algo == "td3"
    env = metarl.make("pendulum")
    obs, _ = env.reset(seed=0)
    a = policy.act(obs)
    assert a.shape == env.action_space.shape and env.action_space.contains(a)
    # Played by hand from Python, the loaded actor earns what `metarl eval` reports: a
    # one-copy vector env reset with seed s starts from derive_seed(s, [0]), as eval's
    # episode 0 does.
    venv = metarl.make_vec("pendulum", num_envs=1)
    obs, _ = venv.reset(seed=5)
    total, done = 0.0, False
    while not done:
        obs, rew, term, trunc, _ = venv.step(policy.act(obs))
        total += float(rew[0])
        done = bool(term[0] or trunc[0])
    assert total == pytest.approx(policy.evaluate(episodes=1, seed=5)["mean_return"], rel=1e-12)
    with pytest.raises(ValueError, match="td3"):
        policy.params()


def test_a_finished_morphology_cell_plays_its_last_evaluation_from_python(tmp_path):
    r = metarl.train(
        {
            "study": "morphology",
            "env": "half-cheetah",
            "experiment": "zeroshot",
            "preset": "tiny",
            "seeds": [1],
            "methods": ["mql", "td3-context"],
            "mql": {"adapt": {"meta_updates": 0}},
        },
        runs=tmp_path,
        out=tmp_path / "morph",
    )
    job = next(j for j in r.summary["jobs"] if j["method"] == "td3-context")
    policy = metarl.load_cell(r.run_dir, "mql-seed1")
    assert isinstance(policy, metarl.CellPolicy) and policy.family == "mql"
    assert policy.finished and policy.env_steps == job["points"][-1]["env_steps"]
    assert policy.task == {"kind": "leg-scale", "scales": r.summary["split"]["eval"][0]["scales"]}
    env = policy.make_env()
    # The study evaluated point p on held-out task 0 with seed derive_seed(seed, [9, p, 0]),
    # its episode e resetting with derive_seed(that, [e]).
    p = len(job["points"]) - 1
    obs, _ = env.reset(seed=metarl.derive_seed(metarl.derive_seed(1, [9, p, 0]), [0]))
    policy.reset()
    total, done = 0.0, False
    while not done:
        a = policy.act(obs)
        assert a.shape == env.action_space.shape
        nxt, rew, term, trunc, _ = env.step(a)
        total += rew
        policy.record(a, rew, obs)
        obs, done = nxt, term or trunc
    assert total == job["points"][-1]["per_task"][0]
    with pytest.raises(ValueError, match="mql-seed1"):
        metarl.load_cell(r.run_dir, "mql-seed7")


def test_resume_continues_a_learner_run_and_a_morphology_study_bit_for_bit(tmp_path):
    # A learner run stopped after 2 of its 4 iterations, then resumed from Python.
    full = metarl.train(SMALL_PPO, runs=tmp_path, out=tmp_path / "ppo-full")
    kind, s, d = metarl._core.train(SMALL_PPO, runs=str(tmp_path), out=str(tmp_path / "ppo-cut"),
                                    stop_after=2)
    assert kind == "train" and not json.loads(s)["complete"]
    r = metarl.resume(d)
    assert r.kind == "train" and r.summary["complete"]
    assert r.summary["params_fingerprint"] == full.summary["params_fingerprint"]
    assert r.summary["global_step"] == full.summary["global_step"]
    # A morphology study killed mid-cell (its cells checkpoint at 384 of 768 steps).
    cfg = {"study": "morphology", "env": "half-cheetah", "experiment": "zeroshot",
           "preset": "tiny", "seeds": [1], "threads": 1}
    whole = metarl.train(cfg, runs=tmp_path, out=tmp_path / "morph-full")
    cut = tmp_path / "morph-cut"
    with pytest.raises(RuntimeError, match="--resume"):
        metarl._core.train(cfg, runs=str(tmp_path), out=str(cut), stop_after=500)
    assert {c["state"] for c in metarl.study_status(cut)} == {"running"}
    # The running study draws as far as its checkpoints; with the finished one, two panels.
    fig = metarl.study_figure(tmp_path / "fig3.png", [cut])
    # An 800x500 panel, as PNG at twice the size, with its SVG beside it.
    assert (fig["panels"], fig["width"], fig["height"]) == (1, 1600, 1000)
    assert png_size(fig["figure"]) == (1600, 1000)
    assert (tmp_path / "fig3.svg").is_file()
    fig = metarl.study_figure(tmp_path / "fig3.png", [cut, whole.run_dir])
    assert png_size(fig["figure"]) == (3200, 1000)
    r = metarl.resume(cut, threads=2)
    assert r.kind == "morphology" and r.run_dir == cut
    for f in ["metrics.csv", "curve.csv", "return_vs_steps.png", "return_vs_steps.svg",
              "config.toml"]:
        assert (cut / f).read_bytes() == (whole.run_dir / f).read_bytes(), f
    assert {c["state"] for c in metarl.study_status(cut)} == {"done"}
    # What does not resume is named.
    with pytest.raises(ValueError, match="not a run folder"):
        metarl.resume(tmp_path / "nothing")
    grid = metarl.train({"study": "gridworld", "scenario": "cliff", "episodes": 20}, runs=tmp_path,
                        out=tmp_path / "grid")
    with pytest.raises(ValueError, match="not a run that resumes.*learner runs, morphology studies"):
        metarl.resume(grid.run_dir)
    with pytest.raises(TypeError, match="meta-training runs only"):
        metarl.resume(cut, executor="ray")
