"""The Stable-Baselines3-style models (metarl.PPO / DQN / TD3, python/metarl/algorithms.py):
they learn, their runs are the CLI's run folders with the CLI's bits, they save and load,
their callbacks see every iteration and can stop it, and they train on Python envs."""

import json

import gymnasium as gym
import numpy as np
import pytest

import metarl
from conftest import run

# PPO on metarl's cart-pole, small enough for seconds: 128-step rollouts in 2 minibatches.
PPO_HP = dict(n_steps=128, batch_size=64, n_epochs=4, learning_rate=1e-3, seed=3)
PPO_TOML = {"num_steps": 128, "num_minibatches": 2, "update_epochs": 4, "learning_rate": 1e-3}


def fingerprint(model):
    return model.summary["params_fingerprint"]


def mean_return(model, env, episodes=5, seed=100):
    total = 0.0
    for e in range(episodes):
        obs, _ = env.reset(seed=seed + e)
        done = False
        while not done:
            a, _ = model.predict(obs, deterministic=True)
            obs, r, term, trunc, _ = env.step(a)
            total += float(r)
            done = term or trunc
    return total / episodes


def test_ppo_learns_cartpole_with_the_bits_of_metarl_train(tmp_path):
    model = metarl.PPO("MlpPolicy", "cartpole", runs=tmp_path, **PPO_HP)
    before = mean_return(model, metarl.make("cartpole"))
    assert model.learn(total_timesteps=16384) is model
    after = mean_return(model, metarl.make("cartpole"))
    assert model.num_timesteps == 16384
    # Untrained: about 10 steps; trained: near the episode limit of 500.
    assert before < 60 and after > 400, (before, after)
    # The same config through metarl.train (the CLI's run): the same learned bits and rows.
    cli = metarl.train(
        {"algo": "ppo", "seed": 3, "total_steps": 16384, "eval_episodes": 0, "env": {"name": "cartpole"}, "ppo": PPO_TOML},
        runs=tmp_path,
    )
    assert cli.summary["params_fingerprint"] == fingerprint(model)
    ours = metarl.read_metrics(model.run_dir)
    for col in ("global_step", "charts/episodic_return", "losses/value_loss"):
        np.testing.assert_array_equal(ours[col], cli.metrics[col])
    # The folder is an ordinary run folder: config.toml, checkpoint, metrics, TensorBoard.
    assert (model.run_dir / "config.toml").is_file()
    assert list(model.run_dir.glob("events.out.tfevents.*"))
    assert metarl.load(model.run_dir).evaluate(episodes=2)["episodes"] == 2


def test_stop_then_learn_again_equals_one_uninterrupted_learn(tmp_path):
    seen = []

    def stop_at_4(metrics):
        seen.append(metrics["iteration"])
        return metrics["iteration"] < 4

    a = metarl.PPO("MlpPolicy", "cartpole", runs=tmp_path, **PPO_HP)
    a.learn(1024, callback=stop_at_4)
    assert seen == [1, 2, 3, 4] and a.num_timesteps == 512
    assert not a.summary["complete"]
    a.learn(512)  # 512 more: the 8 iterations the first call planned, same annealing
    assert a.num_timesteps == 1024
    b = metarl.PPO("MlpPolicy", "cartpole", runs=tmp_path, **PPO_HP).learn(1024)
    assert fingerprint(a) == fingerprint(b)
    # Both calls wrote into one run folder; its rows continue.
    rows = metarl.read_metrics(a.run_dir)
    np.testing.assert_array_equal(rows["iteration"], np.arange(1, 9))


def test_callback_metrics_objects_and_lists(tmp_path):
    class Recorder:
        def __init__(self):
            self.rows = []

        def on_iteration(self, metrics):
            self.rows.append(dict(metrics))

    rec = Recorder()
    model = metarl.DQN(
        "MlpPolicy", "cartpole", runs=tmp_path, seed=1, learning_starts=200, buffer_size=2000,
        batch_size=32, steps_per_iteration=250, policy_kwargs=dict(net_arch=[32]),
    )
    model.learn(2000, callback=[rec, lambda m: m["iteration"] != 3])
    assert [r["iteration"] for r in rec.rows] == [1, 2, 3]
    assert [r["steps"] for r in rec.rows] == [250, 500, 750]
    first = rec.rows[0]
    assert first["iterations"] == 8 and first["run_dir"] == model.run_dir
    assert {"episode_return", "episode_length", "success_rate", "losses/td_loss"} <= set(first)
    assert isinstance(first["episode_return"], float)
    with pytest.raises(TypeError, match="on_iteration"):
        model.learn(100, callback=42)


class CallbackFailed(Exception):
    pass


def test_callback_exception_propagates_and_the_run_resumes(tmp_path):
    def boom(metrics):
        if metrics["iteration"] == 5:
            raise CallbackFailed("at 5")

    model = metarl.PPO("MlpPolicy", "cartpole", runs=tmp_path, checkpoint_every=2, **PPO_HP)
    with pytest.raises(CallbackFailed, match="at 5"):
        model.learn(1024, callback=boom)
    assert not (model.run_dir / "summary.json").exists()
    # The CLI's resume (metarl train --resume) continues from the iteration-4 checkpoint to
    # the bits of an uninterrupted run.
    resumed = metarl.resume(model.run_dir)
    full = metarl.PPO("MlpPolicy", "cartpole", runs=tmp_path, checkpoint_every=2, **PPO_HP).learn(1024)
    assert resumed.summary["params_fingerprint"] == fingerprint(full)


def test_the_cli_resumes_and_evaluates_a_model_run(metarl_bin, tmp_path):
    stopped = metarl.PPO("MlpPolicy", "cartpole", runs=tmp_path, **PPO_HP)
    stopped.learn(1024, callback=lambda m: m["iteration"] < 3)
    p = run(metarl_bin, "train", "--resume", str(stopped.run_dir), cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    summary = json.loads((stopped.run_dir / "summary.json").read_text())
    full = metarl.PPO("MlpPolicy", "cartpole", runs=tmp_path, **PPO_HP).learn(1024)
    assert summary["params_fingerprint"] == fingerprint(full)
    p = run(metarl_bin, "eval", "--run", str(stopped.run_dir), "--episodes", "2", cwd=tmp_path)
    assert p.returncode == 0, p.stderr


def test_save_load_round_trip_and_predict_shapes(tmp_path):
    ppo = metarl.PPO("MlpPolicy", "cartpole", runs=tmp_path, **PPO_HP).learn(512)
    obs = np.stack([metarl.make("cartpole").reset(seed=s)[0] for s in range(6)])
    a1, state = ppo.predict(obs[0], deterministic=True)
    assert state is None and np.shape(a1) == () and ppo.action_space.contains(int(a1))
    batch, _ = ppo.predict(obs, deterministic=True)
    assert batch.shape == (6,) and batch[0] == a1
    path = ppo.save(tmp_path / "cartpole-ppo")
    assert path.name == "cartpole-ppo.safetensors"
    loaded = metarl.PPO.load(path)
    assert loaded.num_timesteps == 512
    np.testing.assert_array_equal(loaded.predict(obs, deterministic=True)[0], batch)
    # Continuing the loaded model (in a new run folder) equals continuing the original.
    loaded.learn(256)
    ppo.learn(256)
    assert loaded.run_dir != ppo.run_dir
    assert fingerprint(loaded) == fingerprint(ppo)
    with pytest.raises(ValueError, match="ppo model"):
        metarl.TD3.load(path)

    td3 = metarl.TD3(
        "MlpPolicy", "pendulum", runs=tmp_path, seed=2, learning_starts=100, buffer_size=1000,
        batch_size=32, steps_per_iteration=200, policy_kwargs=dict(net_arch=[32, 32]),
    ).learn(400)
    p_obs = np.stack([metarl.make("pendulum").reset(seed=s)[0] for s in range(4)])
    single, _ = td3.predict(p_obs[0], deterministic=True)
    many, _ = td3.predict(p_obs, deterministic=True)
    assert single.shape == (1,) and many.shape == (4, 1)
    assert np.all(np.abs(many) <= 2.0)
    again = metarl.TD3.load(td3.save(tmp_path / "td3"))
    np.testing.assert_array_equal(again.predict(p_obs, deterministic=True)[0], many)
    with pytest.raises(ValueError, match="observation shape"):
        td3.predict(np.zeros(5, dtype=np.float32))


def test_predict_samples_unless_deterministic(tmp_path):
    obs = metarl.make("cartpole").reset(seed=0)[0]
    ppo = metarl.PPO("MlpPolicy", "cartpole", runs=tmp_path, seed=4)
    greedy = {int(ppo.predict(obs, deterministic=True)[0]) for _ in range(50)}
    sampled = [int(ppo.predict(obs)[0]) for _ in range(200)]
    # Untrained: logits near 0, so both actions come up about equally often.
    assert len(greedy) == 1 and 60 < sum(sampled) < 140, sum(sampled)
    # A seeded model's predictions repeat.
    again = metarl.PPO("MlpPolicy", "cartpole", runs=tmp_path, seed=4)
    assert [int(again.predict(obs)[0]) for _ in range(200)] == sampled
    # TD3 before learning_starts explores uniformly in the box; DQN at epsilon 1 too.
    td3 = metarl.TD3("MlpPolicy", "pendulum", runs=tmp_path, seed=1)
    p_obs = np.stack([metarl.make("pendulum").reset(seed=0)[0]] * 400)
    a = td3.predict(p_obs)[0]
    assert a.shape == (400, 1) and a.min() < -1.5 and a.max() > 1.5 and np.all(np.abs(a) <= 2)
    assert np.ptp(td3.predict(p_obs, deterministic=True)[0]) == 0
    dqn = metarl.DQN("MlpPolicy", "cartpole", runs=tmp_path, seed=1)
    picks = dqn.predict(np.stack([obs] * 400))[0]
    assert 140 < picks.sum() < 260


def test_bad_hyperparameters_name_the_setting(tmp_path):
    with pytest.raises(ValueError, match=r"unknown hyper-parameter `n_step`.*n_steps"):
        metarl.PPO("MlpPolicy", "cartpole", n_step=128)
    with pytest.raises(ValueError, match=r"ppo\.num_steps.*n_steps"):
        metarl.PPO("MlpPolicy", "cartpole", n_steps=0)
    with pytest.raises(ValueError, match=r"batch_size.*divisor of n_steps \* n_envs = 128"):
        metarl.PPO("MlpPolicy", "cartpole", n_steps=128, batch_size=100)
    with pytest.raises(ValueError, match=r"ppo\.gamma.*gamma"):
        metarl.PPO("MlpPolicy", "cartpole", gamma=1.5)
    with pytest.raises(ValueError, match="MlpPolicy"):
        metarl.PPO("CnnPolicy", "cartpole")
    with pytest.raises(ValueError, match="net_arch"):
        metarl.PPO("MlpPolicy", "cartpole", policy_kwargs=dict(net_arch=dict(pi=[64], vf=[32])))
    with pytest.raises(ValueError, match=r"unknown key `ortho_init`.*net_arch"):
        metarl.PPO("MlpPolicy", "cartpole", policy_kwargs=dict(ortho_init=False))
    with pytest.raises(ValueError, match="discrete"):
        metarl.DQN("MlpPolicy", "pendulum")
    with pytest.raises(ValueError, match="gradient_steps"):
        metarl.TD3("MlpPolicy", "pendulum", gradient_steps=4)
    with pytest.raises(TypeError, match="learning_rate"):
        metarl.DQN("MlpPolicy", "cartpole", learning_rate=lambda p: 1e-3)
    with pytest.raises(ValueError, match="total_timesteps"):
        metarl.PPO("MlpPolicy", "cartpole", runs=tmp_path).learn(0)
    # SB3 names and metarl's own keys side by side.
    m = metarl.PPO("MlpPolicy", "cartpole", n_steps=64, batch_size=16, anneal_lr=False, clip_range_vf=None)
    assert m._config["ppo"] == {"num_steps": 64, "num_minibatches": 4, "anneal_lr": False, "clip_vloss": False}


# --- Python environments -------------------------------------------------------------------


class Corridor(gym.Env):
    """Walk right along a 1-D corridor to its end (a Python env, not metarl's): +1 at the
    end, -0.01 per step; actions Discrete(2, start=-1): -1 left, 0 right."""

    def __init__(self, length=6, fail_at=None):
        self.length = length
        self.fail_at = fail_at
        self.observation_space = gym.spaces.Box(0.0, 1.0, shape=(1,), dtype=np.float64)
        self.action_space = gym.spaces.Discrete(2, start=-1)
        self.pos = 0
        self.t = 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.pos, self.t = 0, 0
        return np.array([0.0]), {}

    def step(self, action):
        assert action in (-1, 0), action
        self.t += 1
        if self.fail_at is not None and self.t == self.fail_at:
            raise RuntimeError(f"corridor broke at step {self.t}")
        self.pos = max(0, self.pos + (1 if action == 0 else -1))
        done = self.pos == self.length
        return np.array([self.pos / self.length]), (1.0 if done else -0.01), done, self.t >= 50, {"is_success": done}


def test_ppo_trains_on_a_python_env_and_its_exceptions_propagate(tmp_path):
    model = metarl.PPO("MlpPolicy", Corridor(), runs=tmp_path, n_steps=128, batch_size=64, n_epochs=4, learning_rate=3e-3, seed=1)
    model.learn(4096)
    # Walking right the whole way: 6 steps, return 1 - 5 * 0.01.
    assert mean_return(model, Corridor(), episodes=2) == pytest.approx(0.95)
    config = (model.run_dir / "config.toml").read_text()
    assert "python = true" in config and "Corridor" in config
    # Saved with its spaces; loads without the env for predicting.
    saved = model.save(tmp_path / "corridor")
    loaded = metarl.PPO.load(saved)
    assert loaded.predict(np.array([0.5]), deterministic=True)[0] == model.predict(np.array([0.5]), deterministic=True)[0]
    assert loaded.action_space == gym.spaces.Discrete(2, start=-1)
    with pytest.raises(ValueError, match="only Python can step"):
        loaded.learn(128)
    # With the environment given back, it learns on (in a new run folder).
    on = metarl.PPO.load(saved, env=Corridor())
    assert on.learn(128).num_timesteps == 4096 + 128
    with pytest.raises(ValueError, match="observation_space"):
        on.set_env(gym.make("CartPole-v1"))
    # The CLI's resume cannot step a Python env and says so (a stopped run: it has to step).
    stopped = metarl.PPO("MlpPolicy", Corridor(), runs=tmp_path, n_steps=64, batch_size=64)
    stopped.learn(256, callback=lambda m: False)
    with pytest.raises(ValueError, match="Python environment `Corridor`"):
        metarl.resume(stopped.run_dir)
    with pytest.raises(ValueError, match="n_envs"):
        metarl.PPO("MlpPolicy", Corridor(), n_envs=2)
    with pytest.raises(RuntimeError, match="corridor broke at step 7"):
        metarl.PPO("MlpPolicy", Corridor(fail_at=7), runs=tmp_path, n_steps=64, batch_size=64).learn(128)


def test_python_env_spaces_are_checked():
    class DictObs(Corridor):
        def __init__(self):
            super().__init__()
            self.observation_space = gym.spaces.Dict({"x": gym.spaces.Box(0, 1, (1,))})

    with pytest.raises(TypeError, match=r"observation_space is Dict.*allowed: Box"):
        metarl.PPO("MlpPolicy", DictObs())

    class MultiAct(Corridor):
        def __init__(self):
            super().__init__()
            self.action_space = gym.spaces.MultiDiscrete([2, 2])

    with pytest.raises(TypeError, match=r"action_space is MultiDiscrete.*Box or Discrete"):
        metarl.PPO("MlpPolicy", MultiAct())


def test_gymnasium_ids_step_through_python_and_pickle_for_exact_resume(tmp_path):
    # Gymnasium's own CartPole (pure Python) by id: stepped through Python, checkpointed
    # with pickle, so stopping and continuing equals one uninterrupted learn.
    hp = dict(runs=tmp_path, n_steps=64, batch_size=32, n_epochs=2, seed=5)
    a = metarl.PPO("MlpPolicy", "CartPole-v1", **hp)
    assert a._py_env is not None
    a.learn(256, callback=lambda m: m["iteration"] < 2)
    a.learn(128)
    b = metarl.PPO("MlpPolicy", "CartPole-v1", **hp).learn(256)
    assert fingerprint(a) == fingerprint(b)
    # metarl's own ids run natively.
    assert metarl.PPO("MlpPolicy", "metarl/CartPole-v0")._py_env is None
    made = metarl.PPO("MlpPolicy", gym.make("metarl/Reach-v0", action_divisor=20.0))
    assert made._py_env is None
    assert made._config["env"]["name"] == "reach" and made._config["env"]["action_divisor"] == 20.0
