"""The Ray executor against a real local Ray cluster (2 CPUs, started by the `ray_cluster`
fixture): bit-identical meta-parameters to local threads, a worker killed mid-iteration
changes nothing, and a job that keeps failing fails the run with its task named, after the
finished iterations were checkpointed."""

import json
import os
import signal
import subprocess
import threading
import time

import pytest

import metarl
from metarl import meta

# Two meta-iterations of multi-headed Reptile with two heads; jobs long enough (~0.3 s) to
# be killed mid-run.
CONFIG = {
    "study": "meta-train",
    "preset": "smoke",
    "method": "mh-reptile",
    "iterations": 2,
    "inner_iterations": 3,
    "tasks_per_iteration": 2,
    "num_envs": 2,
    # Jobs long enough (tens of ms) that the killer below sees one running: with 128 steps
    # the whole run could end between two of its scans of /proc.
    "ppo": {"num_steps": 512},
}


@pytest.fixture(scope="module")
def local_theta(tmp_path_factory):
    d = tmp_path_factory.mktemp("local")
    r = metarl.train(dict(CONFIG, executor="local", threads=1), runs=d, out=d / "run")
    return r


def test_ray_gives_bit_identical_meta_parameters(ray_cluster, local_theta, tmp_path):
    r = meta.train(CONFIG, executor="ray", runs=tmp_path, out=tmp_path / "ray")
    assert r.summary["executor"] == "ray" and r.summary["complete"]
    assert r.summary["theta_fingerprint"] == local_theta.summary["theta_fingerprint"]
    a, b = r.load(), local_theta.load()
    for k in ["policy", "value", "obs_mean", "obs_var"]:
        assert a[k].tobytes() == b[k].tobytes(), k
    # The executor did not leave the cluster (the fixture owns it).
    assert ray_cluster.is_initialized()


def _job_pids():
    """PIDs of Ray workers currently running a metarl job (Ray titles them
    `ray::_run_job_task` while the task runs)."""
    pids = []
    for p in os.listdir("/proc"):
        if not p.isdigit():
            continue
        try:
            with open(f"/proc/{p}/cmdline", "rb") as f:
                cmd = f.read()
        except OSError:
            continue
        if cmd.startswith(b"ray::_run_job_task"):
            pids.append(int(p))
    return pids


def test_a_worker_killed_mid_iteration_gives_the_identical_result(ray_cluster, local_theta, tmp_path):
    killed = []
    done = threading.Event()

    def killer():
        deadline = time.monotonic() + 60
        while not done.is_set() and time.monotonic() < deadline:
            pids = _job_pids()
            if pids:
                # Let the job get going, then kill its worker process outright.
                time.sleep(0.05)
                try:
                    os.kill(pids[0], signal.SIGKILL)
                    killed.append(pids[0])
                except ProcessLookupError:
                    continue
                return
            time.sleep(0.005)

    t = threading.Thread(target=killer)
    t.start()
    try:
        r = meta.train(CONFIG, executor="ray", runs=tmp_path, out=tmp_path / "killed")
    finally:
        done.set()
        t.join()
    assert killed, "no job was running to kill"
    assert r.summary["complete"]
    assert r.summary["theta_fingerprint"] == local_theta.summary["theta_fingerprint"]


def test_a_job_that_keeps_failing_fails_the_run_naming_its_task(ray_cluster, tmp_path):
    # A learning rate that turns the policy into NaNs at the first update: every attempt of
    # the job fails the same way.
    cfg = dict(CONFIG, ppo={"num_steps": 64, "learning_rate": 1e30, "max_grad_norm": 1e30})
    with pytest.raises(RuntimeError) as e:
        meta.train(cfg, executor="ray", runs=tmp_path, out=tmp_path / "failing")
    msg = str(e.value)
    # An exception in the job is deterministic: it fails at the first attempt, not after
    # max_retries more.
    assert "failed on Ray (an error in the job itself: not retried" in msg, msg
    assert "task goal [" in msg and "non-finite" in msg, msg
    run = tmp_path / "failing"
    summary = json.loads((run / "summary.json").read_text())
    assert not summary["complete"] and "non-finite" in summary["error"]
    # What finished is checkpointed: theta as of the last completed iteration.
    theta = metarl.load(run)
    assert theta["fingerprint"] == summary["theta_fingerprint"]


def test_an_interrupted_ray_run_resumes_to_the_same_theta(ray_cluster, local_theta, tmp_path):
    d = tmp_path / "interrupted"
    part = meta.train(CONFIG, executor="ray", runs=tmp_path, out=d, stop_after=1)
    assert part.summary["iterations"] == 1 and not part.summary["complete"]
    assert (d / "checkpoint.safetensors").is_file()
    r = meta.resume(d, executor="ray")
    assert r.summary["complete"] and r.summary["iterations"] == 2
    assert r.summary["theta_fingerprint"] == local_theta.summary["theta_fingerprint"]
    assert r.load()["policy"].tobytes() == local_theta.load()["policy"].tobytes()
    assert len(r.metrics["iteration"]) == 2


def test_a_local_run_resumes_on_either_driver_and_bad_folders_are_named(local_theta, tmp_path):
    d = tmp_path / "local"
    cfg = dict(CONFIG, executor="local", threads=2)
    part = meta.train(cfg, runs=tmp_path, out=d, stop_after=1)
    assert part.summary["iterations"] == 1
    # `python -m metarl.meta --resume` (what `metarl meta-train --resume` hands over to).
    assert meta.main(["--resume", str(d), "--executor", "local", "--threads", "1", "-q"]) == 0
    s = json.loads((d / "summary.json").read_text())
    assert s["complete"] and s["theta_fingerprint"] == local_theta.summary["theta_fingerprint"]
    # metarl.resume knows a meta-training run and hands it to metarl.meta.resume.
    d2 = tmp_path / "local-2"
    meta.train(cfg, runs=tmp_path, out=d2, stop_after=1)
    r = metarl.resume(d2, executor="local")
    assert r.kind == "meta-train" and r.summary["complete"]
    assert r.summary["theta_fingerprint"] == local_theta.summary["theta_fingerprint"]
    with pytest.raises(ValueError, match="no such run folder"):
        meta.resume(tmp_path / "missing")
    assert meta.main(["--resume", str(d), "--seed", "3"]) == 2
    (d / "checkpoint.safetensors").write_bytes(b"not a checkpoint")
    # A damaged file is the CLI's exit code 1 (RuntimeError), naming the file.
    with pytest.raises(RuntimeError, match="checkpoint.safetensors"):
        meta.resume(d)


def test_the_cli_hands_over_to_ray_from_any_folder(metarl_bin, ray_cluster, tmp_path):
    """`metarl meta-train --executor ray` started outside the repository, with neither
    $METARL_PYTHON nor a virtualenv active, finds the venv of the workspace it was built in
    (issue 20: it used to fall back to the system python3, which has no metarl)."""
    env = {k: v for k, v in os.environ.items() if k not in ("METARL_PYTHON", "VIRTUAL_ENV")}
    address = ray_cluster.get_runtime_context().gcs_address
    res = subprocess.run(
        [metarl_bin, "meta-train", "--executor", "ray", "--ray-address", address,
         "--preset", "smoke", "--iterations", "1", "--format", "json", "-q",
         "--out", str(tmp_path / "run")],
        cwd=tmp_path, env=env, capture_output=True, text=True, check=False)
    assert res.returncode == 0, res.stderr
    summary = json.loads(res.stdout)
    assert summary["executor"] == "ray" and summary["complete"] and summary["iterations"] == 1
    assert (tmp_path / "run" / "checkpoint.safetensors").is_file()
