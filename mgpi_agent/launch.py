"""Run independent tasks (grid cells, chunks of demonstration episodes) in parallel.

One interface, two engines:

- ``local`` (the default): ``--workers 1`` runs the tasks one after another in this
  process (the behaviour of the grids before this module existed); ``--workers N``
  runs them on a pool of ``N`` spawned processes
  (:class:`concurrent.futures.ProcessPoolExecutor`).
- ``ray``: every task is a Ray task (``--ray-address auto`` or ``HOST:PORT`` joins a
  running cluster; without an address a local Ray instance is started and stopped
  again), each asking for ``--cpus-per-task`` CPUs and ``--gpus-per-task`` GPUs. Ray
  is the optional extra ``pip install -e ".[ray]"``.

A task that raises is reported with its error (:class:`Outcome.error`, the
traceback's last lines) while the other tasks finish; callers turn the failures into
one :class:`GridError` once everything that could finish has.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import threading
import time
import traceback
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from multiprocessing import get_context
from pathlib import Path
from typing import Any

from tqdm.auto import tqdm

LAUNCHERS = ("local", "ray")
RAY_EXTRA_HINT = 'pip install -e ".[ray]"'  # the extra that brings Ray


@dataclass(frozen=True)
class LaunchConfig:
    """Where and how wide the tasks of a grid run."""

    launcher: str = "local"
    """``local`` (process pool) or ``ray``."""

    workers: int = 1
    """``local``: processes at once; 1 runs the tasks in this process, in order."""

    ray_address: str | None = None
    """``ray``: ``auto``, ``HOST:PORT`` or ``ray://HOST:PORT``; ``None`` starts a local instance."""

    cpus_per_task: float | None = None
    """CPUs reserved for each task; torch gets that many threads. ``None``: 1 on Ray and
    ``cores // workers`` on a local pool; torch's default in-process (``--workers 1``)."""

    gpus_per_task: float = 0.0
    """``ray``: GPUs reserved for each task (fractions share a GPU)."""

    def __post_init__(self) -> None:
        if self.launcher not in LAUNCHERS:
            raise ValueError(f"unknown launcher {self.launcher!r}: expected one of {LAUNCHERS}")
        if isinstance(self.workers, bool) or not isinstance(self.workers, int) or self.workers < 1:
            raise ValueError(f"--workers must be a positive int, got {self.workers!r}")
        if self.cpus_per_task is not None and not self.cpus_per_task > 0:
            raise ValueError(f"--cpus-per-task must be > 0, got {self.cpus_per_task!r}")
        if not self.gpus_per_task >= 0:
            raise ValueError(f"--gpus-per-task must be >= 0, got {self.gpus_per_task!r}")
        if self.gpus_per_task and self.launcher != "ray":
            raise ValueError("--gpus-per-task needs --launcher ray (a local pool shares this "
                             "machine's devices; pick one with --device)")
        if self.ray_address is not None and self.launcher != "ray":
            raise ValueError("--ray-address needs --launcher ray")
        if self.workers > 1 and self.launcher == "ray":
            raise ValueError("--workers is the local pool's size; on Ray every task is its own worker "
                             "(size them with --cpus-per-task): leave --workers out")

    @property
    def in_process(self) -> bool:
        """Tasks run here, one after another (no pool, no Ray)."""
        return self.launcher == "local" and self.workers == 1

    @property
    def threads_per_task(self) -> int | None:
        """Torch threads of each task (``None``: leave torch's default)."""
        if self.cpus_per_task is not None:
            return max(1, int(self.cpus_per_task))
        if self.launcher == "ray":
            return 1
        if self.workers > 1:
            return max(1, (os.cpu_count() or 1) // self.workers)
        return None

    def describe(self) -> str:
        if self.launcher == "ray":
            return (f"ray ({self.ray_address or 'local instance'}, {self.cpus_per_task or 1} CPU "
                    f"and {self.gpus_per_task:g} GPU per task)")
        return "in this process, one task at a time" if self.in_process else f"local pool of {self.workers}"


@dataclass(frozen=True)
class Task:
    """One independent unit of work: ``fn(*args)``, both picklable (``fn`` at module level)."""

    key: str
    fn: Callable[..., Any]
    args: tuple[Any, ...] = ()


@dataclass(frozen=True)
class Outcome:
    """What a task gave: its return value, or its error."""

    key: str
    value: Any = None
    error: str | None = None
    seconds: float = 0.0

    @property
    def ok(self) -> bool:
        return self.error is None


class GridError(ValueError):
    """Some tasks of a grid failed; the others finished (and are cached where the grid caches)."""

    def __init__(self, what: str, failures: Mapping[str, str]) -> None:
        self.failures = dict(failures)
        self.payload: dict[str, Any] | None = None  # what the finished tasks gave, where the grid has it
        lines = [f"{len(self.failures)} {what} failed (the others finished; rerun to retry these):"]
        lines += [f"  {key}: {error.strip().splitlines()[-1] if error.strip() else error}"
                  for key, error in self.failures.items()]
        super().__init__("\n".join(lines))


def _error_text(error: BaseException) -> str:
    return "".join(traceback.format_exception(type(error), error, error.__traceback__)[-3:])


def execute(key: str, fn: Callable[..., Any], args: tuple[Any, ...], threads: int | None) -> Outcome:
    """Run one task, catching its error (runs in the worker: a pool process or a Ray task)."""
    started = time.perf_counter()
    previous = None
    try:
        if threads is not None:
            import torch

            previous = torch.get_num_threads()
            torch.set_num_threads(threads)
        value = fn(*args)
    except Exception as error:  # a failing cell is reported, not fatal to the grid
        return Outcome(key, error=_error_text(error), seconds=time.perf_counter() - started)
    finally:
        if previous is not None:  # in-process runs leave the caller's setting as it was
            torch.set_num_threads(previous)
    return Outcome(key, value=value, seconds=time.perf_counter() - started)


def run_tasks(
    tasks: Sequence[Task], launch: LaunchConfig, log: Callable[[str], None] | None = None
) -> dict[str, Outcome]:
    """Run every task with ``launch``; ``{key: Outcome}`` in the order of ``tasks``."""
    keys = [task.key for task in tasks]
    if len(set(keys)) != len(keys):
        raise ValueError("task keys must be unique")
    if not tasks:
        return {}
    with _Reporter(log, len(tasks)) as report:
        if launch.in_process:
            done = {}
            for task in tasks:
                done[task.key] = execute(task.key, task.fn, task.args, launch.threads_per_task)
                report.finished(done[task.key], len(done))
        elif launch.launcher == "local":
            done = _run_pool(tasks, launch, report)
        else:
            done = _run_ray(tasks, launch, report)
    return {key: done[key] for key in keys}


class _Reporter:
    """A grid's messages, and a progress bar over its tasks below them (on a terminal, when
    there is a log); a line per finished task."""

    def __init__(self, log: Callable[[str], None] | None, total: int) -> None:
        self.log, self.total = log, total
        self.bar = tqdm(total=total, unit="task", desc="tasks", leave=False, disable=None if log else True)

    def __enter__(self) -> _Reporter:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.bar.close()

    def __call__(self, message: str) -> None:
        if self.log is not None:
            with self.bar.external_write_mode():
                self.log(message)

    def finished(self, outcome: Outcome, count: int) -> None:
        """Task ``outcome.key`` finished, the ``count``-th of the grid."""
        status = "done" if outcome.ok else f"FAILED: {outcome.error.strip().splitlines()[-1]}"
        self(f"[{count}/{self.total}] {outcome.key}: {status} ({outcome.seconds:.1f} s)")
        self.bar.update(1)


def _run_pool(tasks: Sequence[Task], launch: LaunchConfig, log: _Reporter) -> dict[str, Outcome]:
    """The tasks on a pool of ``launch.workers`` processes. A worker that dies (killed, out of
    memory) breaks a :class:`ProcessPoolExecutor` and every task still pending in it, so the
    tasks it may have been running are run again one at a time, each in a pool of its own (a
    task that kills its worker again fails, alone), and the others go on in a new pool."""
    done: dict[str, Outcome] = {}
    todo = list(tasks)
    while todo:
        suspects = _pool_round(todo, launch.workers, launch, log, done)
        if suspects is None:
            break
        log(f"a worker process died: the {len(suspects)} task(s) it may have been running run again one at a "
            "time, then the others")
        for task in [t for t in todo if t.key in suspects]:
            if _pool_round([task], 1, launch, log, done) is not None:
                done[task.key] = Outcome(task.key, error="its worker process died (killed, or out of memory)")
                log.finished(done[task.key], len(done))
        todo = [t for t in todo if t.key not in done]
    return done


def _pool_round(todo: Sequence[Task], workers: int, launch: LaunchConfig, log: _Reporter,
                done: dict[str, Outcome]) -> set[str] | None:
    """Run ``todo`` on a new pool, filling ``done``; ``None`` when every task finished, else
    (a worker died) the keys of the tasks that were running then. Ctrl-C, or any error of
    the driver, stops the pool's processes before it propagates."""
    # spawn, not fork: forking a process that holds torch's thread pools can deadlock
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn"), initializer=_worker_started,
                               initargs=(os.getpid(),))
    futures: dict[Any, str] = {}
    running: set[str] = set()
    try:  # submitting spawns the processes: a Ctrl-C then must stop them too
        for task in todo:
            futures[pool.submit(execute, task.key, task.fn, task.args, launch.threads_per_task)] = task.key
        pending = set(futures)
        while pending:
            finished, pending = wait(pending, timeout=0.5, return_when=FIRST_COMPLETED)
            for future in finished:
                key = futures[future]
                try:
                    done[key] = future.result()
                except BrokenProcessPool:
                    # every pending future breaks at once: the ones running a moment ago are the suspects
                    return running - set(done) or _first_unfinished(todo, workers, done)
                log.finished(done[key], len(done))
            running = {futures[f] for f in pending if f.running()}
        return None
    except BrokenProcessPool:  # a worker died while the tasks were being submitted
        _stop_pool(pool)
        return _first_unfinished(todo, workers, done)
    except BaseException:
        _stop_pool(pool)
        raise
    finally:
        pool.shutdown(wait=False, cancel_futures=True)


def _first_unfinished(todo: Sequence[Task], workers: int, done: Mapping[str, Outcome]) -> set[str]:
    """Suspects when no task was seen running: the first a pool of ``workers`` takes (it holds
    one more than its workers queued), else every unfinished one (never none: the loop ends)."""
    first = {t.key for t in todo[: workers + 1]} - set(done)
    return first or {t.key for t in todo if t.key not in done}


def _stop_pool(pool: ProcessPoolExecutor) -> None:
    """End a pool now: cancel what has not started and terminate its processes (a grid's
    Ctrl-C stops in seconds; finished tasks have been written where the grid caches them)."""
    processes = list(getattr(pool, "_processes", {}).values())  # the executor offers no public handle
    pool.shutdown(wait=False, cancel_futures=True)
    for process in processes:
        process.terminate()
    for process in processes:
        process.join(timeout=5)


def _worker_started(driver: int) -> None:
    """A pool worker of the process ``driver``: Ctrl-C is the driver's to handle (it stops the
    pool), and the worker dies with the driver, whatever ends it (SIGTERM, SIGKILL), instead
    of running on orphaned."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
        except (OSError, AttributeError):
            pass
    if os.getppid() != driver:  # the driver ended while this worker was starting
        os._exit(1)

    def watch() -> None:  # also where PR_SET_PDEATHSIG is not: look for the driver every second
        while os.getppid() == driver:
            time.sleep(1.0)
        os._exit(1)

    threading.Thread(target=watch, daemon=True, name="driver-watch").start()


def import_ray() -> Any:
    """The ``ray`` module, or a clear error naming the extra that installs it."""
    try:
        import ray
    except ImportError as error:
        raise ValueError(f"--launcher ray needs Ray, which is not installed: {RAY_EXTRA_HINT}") from error
    return ray


def _package_path() -> str:
    """PYTHONPATH for the workers of a local Ray instance: this checkout first, so they
    run the driver's code even where another copy of the package is installed."""
    here = str(Path(__file__).resolve().parents[1])
    rest = os.environ.get("PYTHONPATH")
    return here if not rest else os.pathsep.join([here, rest])


def _run_ray(tasks: Sequence[Task], launch: LaunchConfig, log: _Reporter) -> dict[str, Outcome]:
    ray = import_ray()
    started_here = not ray.is_initialized()
    if started_here:
        options: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False}
        if launch.ray_address is None and "RAY_ADDRESS" not in os.environ:  # a local instance
            options["runtime_env"] = {"env_vars": {"PYTHONPATH": _package_path()}}
        try:
            ray.init(address=launch.ray_address, **options)
        except ConnectionError as error:  # Ray's own text names its own flag (--address): say ours
            said = str(error).replace("`--address` flag", "--ray-address").replace("--address", "--ray-address")
            if launch.ray_address is None:  # Ray read $RAY_ADDRESS
                where, what = (f"$RAY_ADDRESS ({os.environ.get('RAY_ADDRESS')!r})",
                               "start it with `ray start --head`, or unset RAY_ADDRESS to start a local instance")
            else:
                where, what = (repr(launch.ray_address),
                               "start one with `ray start --head`, or leave --ray-address out to start a local instance")
            raise ValueError(f"cannot reach the Ray cluster at {where}: {said} ({what})") from error
    try:
        _check_ray_resources(ray.cluster_resources(), launch, local=started_here and launch.ray_address is None)
        remote = ray.remote(execute).options(
            num_cpus=launch.cpus_per_task or 1, num_gpus=launch.gpus_per_task, max_retries=0)
        refs = {remote.remote(t.key, t.fn, t.args, launch.threads_per_task): t.key for t in tasks}
        done: dict[str, Outcome] = {}
        pending = list(refs)
        while pending:
            finished, pending = ray.wait(pending, num_returns=1)
            key = refs[finished[0]]
            try:
                done[key] = ray.get(finished[0])
            except ray.exceptions.RayError as error:  # the worker or its node died
                done[key] = Outcome(key, error=f"Ray task failed: {error}")
            log.finished(done[key], len(done))
        return done
    finally:
        if started_here:
            ray.shutdown()


def _check_ray_resources(resources: Mapping[str, float], launch: LaunchConfig, local: bool) -> None:
    """Ray waits forever, silently, for a task no node can hold: refuse it (a local instance is
    all there will be) or say so (a cluster may still scale up)."""
    asked = {"CPU": launch.cpus_per_task or 1, "GPU": launch.gpus_per_task}
    short = [f"--{name.lower()}s-per-task {value:g} exceeds the {resources.get(name, 0):g} {name}s of the cluster"
             for name, value in asked.items() if value > resources.get(name, 0)]
    if short and local:
        raise ValueError(f"{'; '.join(short)} (a local Ray instance of this machine): no task could start")
    if short:
        stderr_log(f"warning: {'; '.join(short)} now: tasks wait until nodes that hold them join")


# --------------------------------------------------------------------------- command line


def add_launch_options(parser: argparse.ArgumentParser) -> None:
    """``--launcher``, ``--workers``, ``--ray-address``, ``--cpus-per-task``, ``--gpus-per-task``."""
    group = parser.add_argument_group("launcher (every cell is an independent task)")
    group.add_argument("--launcher", choices=LAUNCHERS, default="local",
                       help="local: a process pool of --workers; ray: Ray tasks (pip install -e \".[ray]\")")
    group.add_argument("--workers", type=int, default=1,
                       help="local: processes at once (1: one task at a time, in this process)")
    group.add_argument("--ray-address", default=None,
                       help="ray: 'auto' or HOST:PORT of a running cluster (default: start a local instance)")
    group.add_argument("--cpus-per-task", type=float, default=None,
                       help="CPUs (and torch threads) per task (default: 1 on Ray, cores/workers locally)")
    group.add_argument("--gpus-per-task", type=float, default=0.0, help="ray: GPUs per task")


def launch_config(args: argparse.Namespace) -> LaunchConfig:
    return LaunchConfig(launcher=args.launcher, workers=args.workers, ray_address=args.ray_address,
                        cpus_per_task=args.cpus_per_task, gpus_per_task=args.gpus_per_task)


def stderr_log(message: str) -> None:
    print(message, file=sys.stderr, flush=True)
