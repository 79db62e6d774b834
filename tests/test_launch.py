"""The launcher (local pool, Ray) of the grids, spread demonstrations, and DDP training."""

from __future__ import annotations

import dataclasses
import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mgpi_agent.cli import main as cli_main
from mgpi_agent.config import TrainConfig
from mgpi_agent.demonstrations import DemoConfig, simulate
from mgpi_agent.errors import OtherRunError
from mgpi_agent.experiments import TablesConfig, table_cells, tables
from mgpi_agent.grids import run_tables, simulate_spread
from mgpi_agent.launch import GridError, LaunchConfig, Task, import_ray, run_tasks

REPO = Path(__file__).resolve().parents[1]
DEMOS = DemoConfig(layouts=(("procedural", 4),), scenarios=("static",), steps=40, seed=5)
HAS_RAY = importlib.util.find_spec("ray") is not None

#: the tiny grid of the Ray test and the benchmark: 2 models x 1 J x 1 epoch
GRID = ["--scenarios", "static", "--architectures", "sso,mgpi", "--neighbours", "2", "--history", "4",
        "--appendix-histories", "", "--epochs", "1", "--batch-size", "256", "--samples-per-epoch", "512",
        "--device", "cpu", "--cpus-per-task", "1"]


@pytest.fixture(scope="module")
def demos(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return simulate(DEMOS, tmp_path_factory.mktemp("demos"), progress=False)


def tiny_tables(**changes: object) -> TablesConfig:
    train = TrainConfig(history=4, epochs=1, batch_size=256, samples_per_epoch=512, device="cpu", progress=False)
    values: dict[str, object] = dict(
        train=train, scenarios=("static",), architectures=("sso", "mgpi"), n_neighbours=(2,), appendix_histories=(),
    )
    values.update(changes)
    return TablesConfig(**values)  # type: ignore[arg-type]


def _fail_if(value: int) -> int:
    if value == 2:
        raise RuntimeError("cell two is broken")
    return value * 10


# --------------------------------------------------------------------------- the launcher


def test_failed_tasks_are_reported_and_the_others_finish() -> None:
    tasks = [Task(f"cell{i}", _fail_if, (i,)) for i in range(4)]
    outcomes = run_tasks(tasks, LaunchConfig())  # the pool's failures: the grid test below
    assert list(outcomes) == ["cell0", "cell1", "cell2", "cell3"]
    assert [o.value for o in outcomes.values() if o.ok] == [0, 10, 30]
    assert "cell two is broken" in outcomes["cell2"].error
    with pytest.raises(ValueError, match="unique"):
        run_tasks([tasks[0], tasks[0]], LaunchConfig())


def _kill_own_worker(value: int) -> int:
    if value == 3:
        os.kill(os.getpid(), 9)  # as the kernel's out-of-memory killer would
    return value * 10


def test_a_worker_that_dies_fails_its_own_task_only() -> None:
    """A dead worker breaks a process pool and every task pending in it; the launcher runs the
    suspects again one at a time and the rest in a new pool: only the killing task fails."""
    tasks = [Task(f"cell{i}", _kill_own_worker, (i,)) for i in range(7)]
    outcomes = run_tasks(tasks, LaunchConfig(workers=2), log=lambda _message: None)
    assert [key for key, o in outcomes.items() if not o.ok] == ["cell3"]
    assert "its worker process died" in outcomes["cell3"].error
    assert [o.value for o in outcomes.values() if o.ok] == [0, 10, 20, 40, 50, 60]


_GRID_OF_SLEEPS = """
import sys, time
from mgpi_agent.launch import LaunchConfig, Task, run_tasks
run_tasks([Task(f"nap{i}", time.sleep, (60,)) for i in range(6)], LaunchConfig(workers=2))
"""


def _default_sigint() -> None:
    """In the child, Ctrl-C as a terminal gives it: a process started with SIGINT ignored (a
    shell's background job; here, whatever in the test session ignores it) keeps ignoring it."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def _pool_workers(driver: int) -> list[int]:
    """Live processes whose parent is ``driver`` and that are multiprocessing's spawned workers."""
    found = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
            cmdline = (stat.parent / "cmdline").read_bytes()
        except OSError:
            continue
        if int(fields[1]) == driver and fields[0] != "Z" and b"spawn_main" in cmdline:
            found.append(int(stat.parent.name))
    return found


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
@pytest.mark.parametrize("signal_number", [2, 9])  # Ctrl-C; the driver killed outright
def test_an_interrupted_or_killed_driver_leaves_no_workers_running(signal_number: int) -> None:
    """Ctrl-C stops a pool grid in seconds (not after every queued task), and a killed
    driver takes its workers with it instead of leaving them training, orphaned."""
    import time

    driver = subprocess.Popen([sys.executable, "-c", _GRID_OF_SLEEPS], cwd=REPO, preexec_fn=_default_sigint,
                              env={**os.environ, "PYTHONPATH": str(REPO)})
    try:
        for _ in range(200):  # the two workers up
            if len(_pool_workers(driver.pid)) == 2:
                break
            time.sleep(0.1)
        workers = _pool_workers(driver.pid)
        assert len(workers) == 2
        os.kill(driver.pid, signal_number)
        driver.wait(timeout=30)  # the tasks would sleep for three minutes
        for _ in range(100):  # PR_SET_PDEATHSIG acts at once; the fallback looks every second
            if not any(_alive(pid) for pid in workers):
                break
            time.sleep(0.1)
        assert [pid for pid in workers if _alive(pid)] == []
    finally:
        if driver.poll() is None:
            driver.kill()
        for pid in _pool_workers(driver.pid):
            os.kill(pid, 9)


def test_launch_options_are_checked(monkeypatch: pytest.MonkeyPatch) -> None:
    with pytest.raises(ValueError, match="workers"):
        LaunchConfig(workers=0)
    with pytest.raises(ValueError, match="unknown launcher"):
        LaunchConfig(launcher="slurm")
    with pytest.raises(ValueError, match="--gpus-per-task needs --launcher ray"):
        LaunchConfig(gpus_per_task=1)
    monkeypatch.setitem(sys.modules, "ray", None)  # as if Ray were not installed
    with pytest.raises(ValueError, match=r'pip install -e "\.\[ray\]"'):
        import_ray()


# --------------------------------------------------------------------------- demonstrations


def test_spread_recording_gives_the_sequential_files(demos: Path, tmp_path: Path) -> None:
    spread = simulate_spread(DEMOS, tmp_path / "spread", LaunchConfig(workers=2), progress=False)
    names = sorted(p.name for p in demos.iterdir() if not p.name.startswith("."))  # not the lock file
    assert names == sorted(p.name for p in spread.iterdir() if not p.name.startswith(".")) and len(names) == 5
    for name in names:  # byte for byte, manifest included
        assert (demos / name).read_bytes() == (spread / name).read_bytes(), name


# --------------------------------------------------------------------------- mgpi tables


def test_grid_resumes_only_unfinished_cells_and_reports_failures(
    demos: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    config = tiny_tables(appendix_histories=(200,), appendix_source="all")  # H=200 > T=40: fails
    with pytest.raises(GridError, match=r"(?s)2 cells of the grid failed.*H=200 exceeds") as failed:
        run_tables(str(demos), config, tmp_path, LaunchConfig(workers=2), log=lambda _: None)
    assert set(failed.value.failures) == {"static_appendix_sso_J2_H200_seed0", "static_appendix_mgpi_J2_H200_seed0"}
    first = json.loads((tmp_path / "tables.json").read_text())["runs"]
    assert {(r["table"], r["architecture"]) for r in first} == {("main", "sso"), ("main", "mgpi")}

    config = tiny_tables()
    # a cell killed after its first fold: only that cell runs again, and ends as before
    (tmp_path / "runs" / "static_main_mgpi_J2_H4_seed0" / "fold1" / "result.json").unlink()
    again = run_tables(str(demos), config, tmp_path, LaunchConfig(), log=lambda _: None)
    assert again["launch"]["submitted"] == ["static_main_mgpi_J2_H4_seed0"]
    assert again["runs"] == first

    # tables() runs the same cells: its own pass finds every cell cached
    import mgpi_agent.experiments

    def refuse(*_: object, **__: object) -> None:
        raise AssertionError("tables() trained a cell the launcher had run")

    monkeypatch.setattr(mgpi_agent.experiments, "train", refuse)
    assert tables(str(demos), config, tmp_path)["runs"] == first
    assert [c.key for c in table_cells(config, tmp_path)] == ["static_main_sso_J2_H4_seed0",
                                                             "static_main_mgpi_J2_H4_seed0"]
    monkeypatch.undo()

    # the grid rerun with another option: refused before any cell runs, the tables kept as they were
    tables_md = (tmp_path / "tables.md").read_text()
    other = dataclasses.replace(config, train=dataclasses.replace(config.train, learning_rate=0.01))
    with pytest.raises(OtherRunError, match=r"2 of the grid's 2 cells hold runs of other options.*learning_rate"):
        run_tables(str(demos), other, tmp_path, LaunchConfig(workers=2), log=lambda _: None)
    assert (tmp_path / "tables.md").read_text() == tables_md


def test_cli_reports_failed_cells_without_a_traceback(
    demos: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    grid = [a if a != "4" else "200" for a in GRID]  # H=200 > T=40 in every cell
    assert cli_main(["tables", "--demos", str(demos), "--out", str(tmp_path), *grid]) == 2
    error = capsys.readouterr().err
    assert "2 cells of the grid failed" in error and "static_main_sso_J2_H200_seed0" in error
    assert "Traceback" not in error
    # with cells that finished (the main table) and cells that failed (the appendix): the tables of
    # the finished ones are printed and saved to --json too, and the command still fails
    out = tmp_path / "part"
    partial = [*GRID[: GRID.index("--appendix-histories")], "--appendix-histories", "200",
               *GRID[GRID.index("--appendix-histories") + 2:], "--appendix-source", "all"]
    assert cli_main(["tables", "--demos", str(demos), "--out", str(out), *partial, "--json", str(out / "t.json")]) == 2
    captured = capsys.readouterr()
    assert "## Table 1: static scenario" in captured.out and "2 cells of the grid failed" in captured.err
    assert {r["table"] for r in json.loads((out / "t.json").read_text())["runs"]} == {"main"}


@pytest.fixture(scope="module")
def local_ray() -> object:
    ray = pytest.importorskip("ray", reason='Ray is not installed (pip install -e ".[ray]")')
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, object_store_memory=100 * 2**20,
             runtime_env={"env_vars": {"PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")])}})
    yield ray
    ray.shutdown()


@pytest.mark.slow
@pytest.mark.skipif(not HAS_RAY, reason='Ray is not installed (pip install -e ".[ray]")')
def test_ray_grid_equals_the_local_one_cell_by_cell(demos: Path, tmp_path: Path, local_ray: object) -> None:
    payloads = {}
    for name, launcher in (("local", ["--launcher", "local"]), ("ray", ["--launcher", "ray"])):
        out = tmp_path / name
        assert cli_main(["tables", "--demos", str(demos), "--out", str(out), *GRID, *launcher,
                         "--json", str(tmp_path / f"{name}.json")]) == 0
        payloads[name] = json.loads((tmp_path / f"{name}.json").read_text())
    assert len(payloads["ray"]["runs"]) == 2
    assert payloads["ray"]["runs"] == payloads["local"]["runs"]  # every metric of every cell, exactly
    assert payloads["ray"]["launch"]["submitted"] == payloads["local"]["launch"]["submitted"]
    assert payloads["ray"]["markdown"] == payloads["local"]["markdown"]


# --------------------------------------------------------------------------- DDP


TRAIN = ["--scenario", "static", "--fold", "0", "-J", "2", "-H", "4", "--hidden-size", "8",
         "--batch-size", "256", "--epochs", "2", "--samples-per-epoch", "1024", "--lr", "3e-3",
         "--device", "cpu", "--no-progress"]


def _one_window_left(demos: Path) -> int:
    """A --samples-per-epoch whose last batch holds ONE window: one process gets none of it."""
    from mgpi_agent.data import WindowDataset, two_fold_split
    from mgpi_agent.demonstrations import load_demonstrations

    dataset = WindowDataset(two_fold_split(load_demonstrations(demos, scenario="static"))[0], 2, 4)
    step = dataset.windows_per_batch(256)
    for samples in range(300, 2000):
        windows = min(dataset.windows.shape[0], max(1, round(samples / dataset.mean_people)))
        if windows % step == 1 and windows > step:
            return samples
    raise AssertionError("no such epoch size")


@pytest.mark.slow
@pytest.mark.parametrize("gate_options", [[], ["--history-gate", "--gate-supervision", "1"]], ids=["paper", "taught-gate"])
def test_two_gloo_processes_train_like_one(demos: Path, tmp_path: Path, gate_options: list[str]) -> None:
    import torch

    from mgpi_agent.models import load_checkpoint

    # the last batch counts; the gate's supervision is a second loss summed across the processes too
    options = [*TRAIN, "--samples-per-epoch", str(_one_window_left(demos)), *gate_options]
    assert cli_main(["train", "--demos", str(demos), "--out", str(tmp_path / "one"), *options]) == 0
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]),
           "OMP_NUM_THREADS": "1"}
    command = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc-per-node", "2",
               "-m", "mgpi_agent.cli", "train", "--distributed", "--demos", str(demos),
               "--out", str(tmp_path / "two"), *options]
    done = subprocess.run(command, env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    one, two = (json.loads((tmp_path / run / "result.json").read_text()) for run in ("one", "two"))
    for a, b in zip(one["epoch_log"], two["epoch_log"], strict=True):
        assert a["samples"] == b["samples"]
        assert a["loss"] == pytest.approx(b["loss"], rel=1e-5)
        assert a["accuracy"] == pytest.approx(b["accuracy"], abs=1e-3)
        assert a["map"] == pytest.approx(b["map"], abs=1e-3)
    for key in ("cross_entropy", "accuracy", "map"):
        assert one["test_metrics"][key] == pytest.approx(two["test_metrics"][key], abs=1e-3)
    weights = [load_checkpoint(tmp_path / run / "checkpoint.pt")[0].state_dict() for run in ("one", "two")]
    for name, value in weights[0].items():
        np.testing.assert_allclose(value.numpy(), weights[1][name].numpy(), atol=1e-5, err_msg=name)
    assert torch.distributed.is_initialized() is False


def test_distributed_outside_torchrun_is_a_clear_error(
    demos: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    for name in ("RANK", "WORLD_SIZE", "LOCAL_RANK", "MASTER_ADDR", "MASTER_PORT"):
        monkeypatch.delenv(name, raising=False)
    assert cli_main(["train", "--distributed", "--demos", str(demos), "--out", str(tmp_path), *TRAIN]) == 2
    assert "torchrun --nproc-per-node N" in capsys.readouterr().err


@pytest.mark.parametrize("rules", ["paper", "attentive"])
def test_groups_gates_through_the_launcher_are_the_tables_cache(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, datasets_dir: str, rules: str
) -> None:
    from mgpi_agent.grids import gate_cells, train_gates
    from mgpi_agent.groups import evaluation as ev
    from mgpi_agent.groups.protocols import ProtocolConfig, run_protocols

    monkeypatch.setattr(ev, "GATE_EPS_GRID", np.array([0.3, 0.5, 0.7]))
    monkeypatch.setattr(ev, "POSE_EPS_GRID", np.array([0.1, 0.2]))
    config = ProtocolConfig(
        protocols=("label-free",), scenarios=("static",), seeds=(0, 1), epochs=1, samples_per_epoch=64,
        batch_size=64, steps=16, procedural_layouts=2, eps_episodes=1, eps_steps=10, eps_stride=5,
        over_time_episodes=1, over_time_steps=4, data_dir=datasets_dir, rules=rules,
    )
    assert [c[0] for c in gate_cells(dataclasses.replace(config, protocols=("leave-one-out", "paper")))] == [
        "leave-out-synthetic", "leave-out-coffee_break", "leave-out-cocktail_party",
        "leave-out-synthetic", "leave-out-coffee_break", "leave-out-cocktail_party", "paper", "paper"]
    train_gates(config, tmp_path, LaunchConfig(), log=lambda _: None)
    # the launcher records the demonstrations the gates read: those of the table's rules, once
    suffix = "" if rules == "paper" else "_attentive"
    assert [p.name for p in (tmp_path / "demos").iterdir()] == [f"procedural_2x16_seed0{suffix}"]
    import mgpi_agent.train

    def refuse(*_: object, **__: object) -> None:
        raise AssertionError("run_protocols trained a gate the launcher had trained")

    monkeypatch.setattr(mgpi_agent.train, "train", refuse)
    results = run_protocols(config, tmp_path, log=lambda _: None)
    assert results["rows"]["KPM gate, label-free, static, eps on simulated episodes"]["T=1"]["mean"]["f1"]["n"] == 2


@pytest.mark.parametrize("signal_number, code, said", [(2, 130, "interrupted"), (15, 143, "terminated")])
def test_a_command_stopped_by_a_signal_says_so_in_one_line(tmp_path: Path, signal_number: int, code: int,
                                                          said: str) -> None:
    """Ctrl-C and SIGTERM (a scheduler's time limit) unwind the command: no traceback, one
    line, the shell's exit codes; a rerun resumes (the resume tests)."""
    import time

    command = [sys.executable, "-m", "mgpi_agent.cli", "simulate", "--out", str(tmp_path / "demos"),
               "--layouts-per-source", "40", "--steps", "600", "--no-progress"]
    process = subprocess.Popen(command, cwd=REPO, env={**os.environ, "PYTHONPATH": str(REPO)},
                               stderr=subprocess.PIPE, text=True, start_new_session=True, preexec_fn=_default_sigint)
    for _ in range(300):  # until it is recording
        if any((tmp_path / "demos").glob("*.npz")) or (tmp_path / "demos" / "manifest.json").exists():
            break
        time.sleep(0.1)
    process.send_signal(signal_number)
    _, err = process.communicate(timeout=60)
    assert process.returncode == code and err.strip().endswith(f"mgpi simulate: {said}"), err
    assert "Traceback" not in err


@pytest.mark.parametrize("argv, message", [
    (["tables", "--demos", "D", "--out", "O", "--seeds", "0,0"], "argument --seeds: 0 given more than once in '0,0'"),
    (["tables", "--demos", "D", "--out", "O", "--neighbours", "2,4,2"], "argument --neighbours: 2 given more than once"),
    (["dagger", "--demos", "D", "--out", "O", "--seeds", "1,1"], "argument --seeds: 1 given more than once"),
    (["groups", "table", "--scenarios", "static,static"], "argument --scenarios: static given more than once"),
])
def test_a_grid_axis_given_a_value_twice_is_refused(argv: list[str], message: str, capsys) -> None:
    """A repeated seed or J would count one run twice in a cell's mean and spread."""
    with pytest.raises(SystemExit):
        cli_main(argv)
    assert message in capsys.readouterr().err


@pytest.mark.parametrize("argv, message", [
    (["tables", "--demos", "D", "--out", "O", "--launcher", "ray", "--workers", "2"], "--workers is the local pool's"),
    (["dagger", "--demos", "D", "--out", "O", "--workers", "2"], "the launcher spreads the seeds of --seeds"),
    (["dagger", "--demos", "D", "--out", "O", "--seeds", "1,2", "--seed", "7"], "--seed 7 and --seeds"),
    (["evaluate", "--checkpoint", "C", "--demos", "D", "--batch-size", "0"], "--batch-size must be >= 1, got 0"),
])
def test_options_that_would_be_ignored_are_refused(argv: list[str], message: str, capsys) -> None:
    assert cli_main(argv) == 2
    assert message in capsys.readouterr().err


def test_a_ray_request_no_node_can_hold_is_refused_not_waited_for() -> None:
    from mgpi_agent.launch import _check_ray_resources

    resources = {"CPU": 2.0}
    _check_ray_resources(resources, LaunchConfig(launcher="ray", cpus_per_task=2), local=True)
    with pytest.raises(ValueError, match="--cpus-per-task 3 exceeds the 2 CPUs of the cluster"):
        _check_ray_resources(resources, LaunchConfig(launcher="ray", cpus_per_task=3), local=True)
    with pytest.raises(ValueError, match="--gpus-per-task 0.5 exceeds the 0 GPUs"):
        _check_ray_resources(resources, LaunchConfig(launcher="ray", gpus_per_task=0.5), local=True)
    _check_ray_resources(resources, LaunchConfig(launcher="ray", cpus_per_task=3), local=False)  # a cluster: warns


def test_tables_whose_layouts_the_demonstrations_lack_name_the_option(demos: Path, tmp_path: Path) -> None:
    with pytest.raises(ValueError, match=r"--appendix-source synthetic: the demonstrations hold no episodes from it "
                                         r"\(they hold procedural\)"):
        run_tables(str(demos), tiny_tables(appendix_histories=(2,)), tmp_path, LaunchConfig(), log=lambda _: None)
    with pytest.raises(ValueError, match="--layout-source coffee_break"):
        tables(str(demos), tiny_tables(layout_source="coffee_break"), tmp_path)
    assert not (tmp_path / "runs").exists()


def test_an_unreachable_ray_cluster_is_said_in_this_commands_terms(monkeypatch: pytest.MonkeyPatch) -> None:
    """Ray's own message names its flag (``--address``); ours says ``--ray-address`` and what to do."""
    import types

    from mgpi_agent import launch

    def init(**_options: object) -> None:
        raise ConnectionError("Could not find any running Ray instance. Please specify the one to connect to by "
                              "setting `--address` flag or `RAY_ADDRESS` environment variable.")

    fake = types.SimpleNamespace(is_initialized=lambda: False, init=init, shutdown=lambda: None)
    monkeypatch.setattr(launch, "import_ray", lambda: fake)
    config = launch.LaunchConfig(launcher="ray", ray_address="auto")
    with pytest.raises(ValueError, match=r"at 'auto'.*setting --ray-address or .*ray start --head") as error:
        launch.run_tasks([launch.Task("a", print)], config)
    assert "`--address`" not in str(error.value)
    monkeypatch.setenv("RAY_ADDRESS", "10.0.0.1:6379")  # no --ray-address: Ray read the variable
    with pytest.raises(ValueError, match=r"at \$RAY_ADDRESS \('10.0.0.1:6379'\).*unset RAY_ADDRESS"):
        launch.run_tasks([launch.Task("a", print)], launch.LaunchConfig(launcher="ray"))
