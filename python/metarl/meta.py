"""Meta-training from Python, with the inner loops on a Ray cluster.

The meta-learner (Reptile, multi-headed Reptile, first-order MAML) runs in Rust on the
driver; each meta-iteration's inner loops are pure jobs (``metarl_meta::Job``: theta, task,
inner config, seed) that :class:`RayExecutor` ships as JSON bytes to Ray tasks, which call
:func:`run_job` (the Rust inner loop) in the worker process and send the result bytes back.
Jobs are seeded and floats travel as bit patterns, so a Ray run gives bit-identical
meta-parameters to a local one, and a job retried after its worker died gives the same
result as an undisturbed one.

Command line (``metarl meta-train --executor ray`` hands over to this)::

    python -m metarl.meta --config meta.toml --executor ray --ray-address HOST:6379
    python -m metarl.meta --resume runs/meta-train-mh-reptile/<stamp> --executor ray

:func:`resume` (``--resume RUN_DIR``) continues a run from its ``checkpoint.safetensors``
(theta, outer Adam state, iteration, counts) with theta bit-identical to an uninterrupted
run, on either executor.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
import tomllib
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from . import _core


def run_job(job: bytes) -> bytes:
    """Runs one inner loop: ``metarl_meta::Job`` JSON bytes in, ``JobResult`` JSON bytes out."""
    return _core.run_job(job)


def _run_job_task(job: bytes) -> bytes:
    # The body of the Ray task (a module-level function, so workers import it by name).
    return _core.run_job(job)


def _error_text(e: BaseException) -> str:
    cause = getattr(e, "cause", None)
    if isinstance(cause, BaseException):
        e = cause
    text = str(e).strip()
    # Ray's task errors carry a traceback; the last line names what went wrong.
    lines = [ln for ln in text.splitlines() if ln.strip()]
    last = lines[-1] if lines else ""
    return f"{type(e).__name__}: {last}" if last else type(e).__name__


class RayExecutor:
    """Runs batches of jobs as Ray tasks. A job whose worker died (killed, out of memory, a
    lost node) is retried up to ``max_retries`` times; a job that raised is not retried: jobs
    are pure functions of their bytes, so an exception in one (a non-finite loss, a bad
    config that got past validation) would only repeat, and is reported at once.

    Ray workers' output (their prints and Rust's messages on stderr) is forwarded to the
    driver's terminal by default, so a failing job's messages are seen where the run started;
    ``log_to_driver=False`` (``metarl meta-train --quiet-workers``) turns that off.

    ``RayExecutor(address="HOST:6379")`` connects to a running cluster; with no address and
    no Ray started yet, it starts a local one (``ray.init()``), which it shuts down on
    :meth:`close`. Called by the Rust meta-learner with a list of job bytes; returns the
    result bytes in job order, or raises ``RuntimeError`` naming the lowest failing job's
    task and error once its retries are used up.
    """

    def __init__(self, address: str | None = None, max_retries: int = 3, **init_options: Any):
        import ray

        if isinstance(max_retries, bool) or not isinstance(max_retries, int) or max_retries < 0:
            raise ValueError(f"invalid value for `max_retries`: {max_retries!r} (allowed: an integer >= 0)")
        self._ray = ray
        self._owns = False
        if not ray.is_initialized():
            opts = {"include_dashboard": False, "log_to_driver": True}
            opts.update(init_options)
            ray.init(address=address or None, **opts)
            self._owns = True
        self.max_retries = max_retries
        # `max_retries` counts system failures (a dead worker) only; with `retry_exceptions`
        # off an exception raised by the job fails it at the first attempt.
        self._task = ray.remote(
            max_retries=max_retries, retry_exceptions=False, num_cpus=1
        )(_run_job_task)
        self.name = "ray"
        self.batches = 0
        self.seconds = 0.0

    def __call__(self, jobs: Sequence[bytes]) -> list[bytes]:
        ray = self._ray
        t0 = time.perf_counter()
        refs = [self._task.remote(bytes(j)) for j in jobs]
        results: list[bytes | None] = [None] * len(refs)
        first_error: tuple[int, BaseException] | None = None
        for i, ref in enumerate(refs):
            try:
                results[i] = ray.get(ref)
            except Exception as e:  # noqa: BLE001 - reported with the job's task below
                if first_error is None:
                    first_error = (i, e)
        self.batches += 1
        self.seconds += time.perf_counter() - t0
        if first_error is not None:
            i, e = first_error
            done = sum(r is not None for r in results)
            if isinstance(e, ray.exceptions.RayTaskError):
                how = "failed on Ray (an error in the job itself: not retried, it would repeat)"
            else:
                how = f"failed after {self.max_retries + 1} attempts on Ray"
            raise RuntimeError(
                f"job {i} ({_core.describe_job(bytes(jobs[i]))}) {how} ({done} of {len(jobs)} "
                f"jobs of the batch finished): {_error_text(e)}"
            )
        return results  # type: ignore[return-value]

    def close(self) -> None:
        """Shuts Ray down if this executor started it."""
        if self._owns and self._ray.is_initialized():
            self._ray.shutdown()
            self._owns = False


def is_meta_config(config: Any, set: Sequence[str] = ()) -> bool:
    """Whether a config dict or TOML path names ``study = "meta-train"``."""
    study = None
    if isinstance(config, dict):
        study = config.get("study")
    elif isinstance(config, (str, os.PathLike)):
        try:
            with open(config, "rb") as f:
                study = tomllib.load(f).get("study")
        except (OSError, ValueError):  # TOMLDecodeError and UnicodeDecodeError are ValueErrors
            return False  # the Rust side reports the file's problem with the CLI's message
    for s in set:
        k, _, v = s.partition("=")
        if k.strip() == "study":
            study = v.strip().strip('"')
    return study == "meta-train"


def train(
    config: dict[str, Any] | str | os.PathLike,
    *,
    runs: str | os.PathLike = "runs",
    out: str | os.PathLike | None = None,
    quiet: bool = True,
    set: Sequence[str] = (),
    executor: str | None = None,
    ray_address: str | None = None,
    ray_init: dict[str, Any] | None = None,
    stop_after: int | None = None,
):
    """Meta-training (``study = "meta-train"``): ``executor`` (``"local"`` or ``"ray"``) and
    ``ray_address`` override the config's keys. Returns a :class:`metarl.RunResult` whose
    ``load()`` gives theta. ``stop_after=k`` stops after k iterations as if interrupted (for
    trying :func:`resume`)."""
    from . import result

    cfg: Any = config if isinstance(config, dict) else os.fspath(config)
    if isinstance(cfg, dict):
        cfg = dict(cfg)
        cfg.setdefault("study", "meta-train")
    sets = list(set)
    if executor is not None:
        sets.append(f'executor="{executor}"')
    if ray_address is not None:
        sets.append(f'ray_address="{ray_address}"')
    resolved = json.loads(_core.resolve_meta_config(cfg, sets))
    if isinstance(cfg, str) and not is_meta_config(cfg, sets):
        sets.append('study="meta-train"')
    common = dict(
        runs=os.fspath(runs),
        out=None if out is None else os.fspath(out),
        quiet=quiet,
        set=sets,
        stop_after=stop_after,
    )
    if resolved["executor"] != "ray":
        kind, summary, run_dir = _core.train(cfg, **common)
        return result(kind, summary, run_dir)
    ex = RayExecutor(resolved["ray_address"] or None, resolved["max_retries"], **(ray_init or {}))
    try:
        kind, summary, run_dir = _core.train(cfg, executor=ex, executor_name=ex.name, **common)
    finally:
        ex.close()
    return result(kind, summary, run_dir)


def resume(
    run_dir: str | os.PathLike,
    *,
    executor: str | None = None,
    ray_address: str | None = None,
    threads: int | None = None,
    quiet: bool = True,
    ray_init: dict[str, Any] | None = None,
    stop_after: int | None = None,
):
    """Continues the meta-training run in ``run_dir`` from its checkpoint (``metarl
    meta-train --resume``). Only how it is driven may change: ``executor`` (``"local"`` or
    ``"ray"``), ``ray_address``, ``threads``; the run's config stays. Returns a
    :class:`metarl.RunResult`. As in the CLI, a missing folder or an edited config raises
    ``ValueError`` (exit code 2), a corrupted checkpoint ``RuntimeError`` naming the file."""
    from . import result

    rd = os.fspath(run_dir)
    resolved = json.loads(_core.resume_meta_config(rd, threads, executor, ray_address))
    common = dict(
        threads=threads,
        executor_kind=executor,
        ray_address=ray_address,
        quiet=quiet,
        stop_after=stop_after,
    )
    if resolved["executor"] != "ray":
        kind, summary, out = _core.resume_meta(rd, **common)
        return result(kind, summary, out)
    ex = RayExecutor(resolved["ray_address"] or None, resolved["max_retries"], **(ray_init or {}))
    try:
        kind, summary, out = _core.resume_meta(rd, executor=ex, executor_name=ex.name, **common)
    finally:
        ex.close()
    return result(kind, summary, out)


def theta_arrays(theta_json: str) -> dict[str, Any]:
    """Meta-parameters from ``theta.json`` (floats stored as bit patterns) as numpy arrays,
    with the run summary's fingerprint (``metarl_nn::params::Fingerprint``: FNV-1a over the
    little-endian bytes of the policy, value, observation mean, variance and count)."""
    t = json.loads(theta_json)
    policy = np.array(t["policy"], dtype=np.uint32).view(np.float32)
    value = np.array(t["value"], dtype=np.uint32).view(np.float32)
    stats = t["obs_stats"]
    mean = np.array(stats["mean"], dtype=np.uint64).view(np.float64)
    var = np.array(stats["var"], dtype=np.uint64).view(np.float64)
    count = np.array([stats["count"]], dtype=np.uint64).view(np.float64)[0]
    h = 0xCBF29CE484222325
    parts = (
        np.array(t["policy"], dtype="<u4"),
        np.array(t["value"], dtype="<u4"),
        np.array(stats["mean"], dtype="<u8"),
        np.array(stats["var"], dtype="<u8"),
        np.array([stats["count"]], dtype="<u8"),
    )
    for byte in b"".join(p.tobytes() for p in parts):
        h = ((h ^ byte) * 0x100000001B3) & 0xFFFFFFFFFFFFFFFF
    return {
        "policy": policy,
        "value": value,
        "obs_mean": mean,
        "obs_var": var,
        "obs_count": float(count),
        "fingerprint": f"{h:016x}",
    }


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m metarl.meta``: the CLI's ``meta-train`` with Ray as the executor."""
    p = argparse.ArgumentParser(prog="python -m metarl.meta", description=__doc__.split("\n\n")[0])
    p.add_argument("--config", help="config file (TOML); default: the quick preset")
    p.add_argument("--preset", help="smoke or quick")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--method", help="reptile, mh-reptile, maml-fo")
    p.add_argument("--seed", type=int)
    p.add_argument("--iterations", type=int)
    p.add_argument("--executor", choices=["local", "ray"])
    p.add_argument("--ray-address", help="Ray cluster address (HOST:PORT or auto); default: a local cluster")
    p.add_argument("--threads", type=int)
    p.add_argument("--out")
    p.add_argument("--runs", default="runs")
    p.add_argument("--quiet", "-q", action="store_true")
    p.add_argument("--quiet-workers", action="store_true", help="do not forward the Ray workers' output")
    p.add_argument("--format", choices=["text", "json"], default="text")
    p.add_argument("--resume", metavar="RUN_DIR", help="continue this run from its checkpoint")
    a = p.parse_args(argv)
    ray_init = {"log_to_driver": False} if a.quiet_workers else None
    if a.resume is not None:
        given = [
            flag
            for flag, v in (
                ("--config", a.config),
                ("--preset", a.preset),
                ("--method", a.method),
                ("--seed", a.seed),
                ("--iterations", a.iterations),
                ("--out", a.out),
                ("--set", a.set or None),
            )
            if v is not None
        ]
        if given:
            print(
                "error: --resume continues a run with its saved config; only --threads, "
                f"--executor, --ray-address, --quiet and --format may be given with it (got {', '.join(given)})",
                file=sys.stderr,
            )
            return 2
        try:
            r = resume(
                a.resume,
                executor=a.executor,
                ray_address=a.ray_address,
                threads=a.threads,
                quiet=a.quiet,
                ray_init=ray_init,
            )
        except ValueError as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
        except RuntimeError as e:
            print(f"error: {e}", file=sys.stderr)
            return 1
        _print_summary(r, a.format)
        return 0
    sets = list(a.set)
    for key, v in (("preset", a.preset), ("method", a.method)):
        if v is not None:
            sets.append(f'{key}="{v}"')
    for key, v in (("seed", a.seed), ("iterations", a.iterations), ("threads", a.threads)):
        if v is not None:
            sets.append(f"{key}={v}")
    config: Any = a.config if a.config else {"study": "meta-train"}
    try:
        r = train(
            config,
            runs=a.runs,
            out=a.out,
            quiet=a.quiet,
            set=sets,
            executor=a.executor,
            ray_address=a.ray_address,
            ray_init=ray_init,
        )
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except RuntimeError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    _print_summary(r, a.format)
    return 0


def _print_summary(r, fmt: str) -> None:
    s = r.summary
    if fmt == "json":
        print(json.dumps(s, indent=2))
    else:
        print(f"run folder:       {r.run_dir}")
        print(
            f"{s['method']} on {s['executor']} (seed {s['seed']}): {s['iterations']} iterations, "
            f"{s['jobs']} inner loops, {s['env_steps']} env steps, {s['wall_seconds']:.1f} s "
            f"({s['seconds_per_iteration']:.2f} s per iteration)"
        )
        print(f"theta:            fingerprint {s['theta_fingerprint']}")


if __name__ == "__main__":
    sys.exit(main())
