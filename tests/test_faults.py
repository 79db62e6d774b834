"""A user who makes mistakes: every bad input gets one clear line (no traceback), naming what is wrong.

The CLI cases run the real ``mgpi`` entry point (``cli.main``, and once a subprocess) on
damaged copies of a real demonstration folder in a temporary folder; the env cases go
through the env API.
"""

from __future__ import annotations

import importlib.util
import inspect
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from mgpi_agent import cli
from mgpi_agent.devices import DeviceError, resolve_device
from mgpi_agent.episode_checks import EpisodeFileError, check_episode_arrays
from social_party_env import Layout, social_party_v0
from social_party_env.env import MAX_CYCLES, POSITION_BOUND_M
from social_party_env.wrappers import PadAgents, pad_agents_v0

REPO = Path(__file__).resolve().parents[1]
EPISODE = "ep00000_static_procedural_00000.npz"
TRAIN = ["--epochs", "1", "-J", "2", "-H", "2", "--hidden-size", "4", "--samples-per-epoch", "64",
         "--batch-size", "64", "--no-progress"]


def run_cli(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str]:
    code = cli.main([str(a) for a in argv])
    return code, capsys.readouterr().err


def assert_user_error(code: int, err: str, *names: str) -> None:
    assert code == 2, err
    assert "Traceback" not in err
    assert len(err.strip().splitlines()) == 1, err
    for name in names:
        assert name in err, (name, err)


@pytest.fixture(scope="module")
def demos(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("faults") / "demos"
    code = cli.main(["simulate", "--out", str(out), "--steps", "12", "--layouts-per-source", "2",
                     "--scenarios", "static", "--no-progress"])
    assert code == 0
    return out


def damaged_copy(demos: Path, tmp_path: Path, change) -> Path:
    """A copy of ``demos`` whose first episode's arrays went through ``change``."""
    folder = tmp_path / "damaged"
    shutil.copytree(demos, folder)
    with np.load(demos / EPISODE) as data:
        arrays = {key: data[key] for key in data.files}
    change(arrays)
    np.savez(folder / EPISODE, **arrays)
    return folder


# --------------------------------------------------------------------------- episode files


def test_empty_episode_file_is_named(demos: Path, tmp_path: Path, capsys) -> None:
    folder = tmp_path / "d"
    shutil.copytree(demos, folder)
    (folder / EPISODE).write_bytes(b"")
    code, err = run_cli(capsys, "train", "--demos", folder, "--out", tmp_path / "run", *TRAIN)
    assert_user_error(code, err, EPISODE)
    assert not (tmp_path / "run" / "result.json").exists()


def test_truncated_episode_file_is_named(demos: Path, tmp_path: Path, capsys) -> None:
    folder = tmp_path / "d"
    shutil.copytree(demos, folder)
    data = (demos / EPISODE).read_bytes()
    (folder / EPISODE).write_bytes(data[: len(data) // 2])
    code, err = run_cli(capsys, "train", "--demos", folder, "--out", tmp_path / "run", *TRAIN)
    assert_user_error(code, err, EPISODE)


@pytest.mark.parametrize(
    ("change", "words"),
    [
        (lambda a: a["actions"].__setitem__((3, 1), 9), "outside 0 .. 5"),
        (lambda a: a["actions"].__setitem__((3, 1), -1), "outside 0 .. 5"),
        (lambda a: a["positions"].__setitem__((4, 0, 1), np.nan), "non-finite"),
        (lambda a: a["expert_probs"].__setitem__((2, 0, 0), np.inf), "non-finite"),
        (lambda a: a.__setitem__("gazes", a["gazes"][:-1]), "shape"),
        (lambda a: a.__setitem__("expert_probs", a["expert_probs"][..., :3]), "shape"),
    ],
    ids=["action-too-large", "action-negative", "nan-position", "inf-probability", "short-gazes", "narrow-probs"],
)
def test_damaged_arrays_are_reported_at_load(demos: Path, tmp_path: Path, capsys, change, words: str) -> None:
    folder = damaged_copy(demos, tmp_path, change)
    code, err = run_cli(capsys, "train", "--demos", folder, "--out", tmp_path / "run", *TRAIN)
    assert_user_error(code, err, EPISODE, words)
    assert not (tmp_path / "run" / "log.jsonl").exists()  # stopped before any epoch


def test_check_episode_arrays_accepts_a_real_episode(demos: Path) -> None:
    with np.load(demos / EPISODE) as data:
        arrays = {key: data[key] for key in data.files}
    check_episode_arrays(arrays, 6, EPISODE)
    arrays["group_ids"] = arrays["group_ids"].astype(np.float32)
    with pytest.raises(EpisodeFileError, match="group_ids have dtype float32"):
        check_episode_arrays(arrays, 6, EPISODE)
    assert issubclass(EpisodeFileError, ValueError)


def test_manifest_without_config(demos: Path, tmp_path: Path, capsys) -> None:
    folder = tmp_path / "d"
    shutil.copytree(demos, folder)
    manifest = json.loads((folder / "manifest.json").read_text())
    del manifest["config"]
    (folder / "manifest.json").write_text(json.dumps(manifest))
    code, err = run_cli(capsys, "train", "--demos", folder, "--out", tmp_path / "run", *TRAIN)
    assert_user_error(code, err, "no config", str(folder / "manifest.json"))


# --------------------------------------------------------------------------- folders


def test_out_is_a_file(demos: Path, tmp_path: Path, capsys) -> None:
    blocker = tmp_path / "taken"
    blocker.write_text("not a folder")
    code, err = run_cli(capsys, "simulate", "--out", blocker, "--steps", "5", "--no-progress")
    assert_user_error(code, err, str(blocker))
    code, err = run_cli(capsys, "train", "--demos", demos, "--out", blocker, *TRAIN)
    assert_user_error(code, err, str(blocker))
    code, err = run_cli(capsys, "simulate", "--out", blocker / "inside", "--steps", "5", "--no-progress")
    assert_user_error(code, err, str(blocker))
    assert blocker.read_text() == "not a folder"


def test_permission_denied_names_the_folder(tmp_path: Path, capsys, monkeypatch) -> None:
    """A folder the user may not write (injected: the tests may run as root, who may write anywhere)."""
    locked = tmp_path / "locked"
    real_mkdir = Path.mkdir

    def mkdir(self: Path, *args, **kwargs) -> None:
        if locked in (self, *self.parents):
            raise PermissionError(13, "Permission denied", str(self))
        real_mkdir(self, *args, **kwargs)

    monkeypatch.setattr(Path, "mkdir", mkdir)
    code, err = run_cli(capsys, "simulate", "--out", locked / "demos", "--steps", "5", "--no-progress")
    assert_user_error(code, err, str(locked), "Permission denied")


@pytest.mark.skipif(not hasattr(os, "geteuid") or os.geteuid() == 0, reason="root may write into read-only folders")
def test_read_only_folder(tmp_path: Path, capsys) -> None:
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o555)
    try:
        code, err = run_cli(capsys, "simulate", "--out", locked / "demos", "--steps", "5", "--no-progress")
    finally:
        locked.chmod(0o755)
    assert_user_error(code, err, str(locked))


def test_groups_detect_on_a_folder(tmp_path: Path, capsys) -> None:
    folder = tmp_path / "scene.csv"
    folder.mkdir()
    code, err = run_cli(capsys, "groups", "detect", folder)
    assert_user_error(code, err, str(folder))


# --------------------------------------------------------------------------- devices


@pytest.mark.skipif(torch.cuda.is_available(), reason="this machine has CUDA")
def test_cuda_without_cuda(demos: Path, tmp_path: Path, capsys) -> None:
    code, err = run_cli(capsys, "train", "--demos", demos, "--out", tmp_path / "run", *TRAIN, "--device", "cuda")
    assert_user_error(code, err, "--device 'cuda'", "no CUDA")
    assert not (tmp_path / "run").exists()  # refused before anything was written
    with pytest.raises(DeviceError, match="cuda:3"):
        resolve_device("cuda:3")


@pytest.mark.parametrize("name", ["bogus", "gpu", "cdua", ""])
def test_bogus_device(demos: Path, tmp_path: Path, capsys, name: str) -> None:
    code, err = run_cli(capsys, "evaluate", "--checkpoint", tmp_path / "none.pt", "--demos", demos, "--device", name)
    assert_user_error(code, err, f"--device {name!r}", "available here: auto, cpu")


def test_resolve_device() -> None:
    assert resolve_device("cpu") == torch.device("cpu")
    assert resolve_device("auto").type in ("cpu", "cuda")
    with pytest.raises(DeviceError, match="not supported"):
        resolve_device("meta")


# --------------------------------------------------------------------------- --debug


def test_debug_shows_the_traceback(demos: Path, tmp_path: Path, capsys) -> None:
    folder = tmp_path / "d"
    shutil.copytree(demos, folder)
    (folder / EPISODE).write_bytes(b"")
    with pytest.raises(ValueError, match="not a readable demonstration episode"):
        cli.main(["--debug", "train", "--demos", str(folder), "--out", str(tmp_path / "run"), *TRAIN])
    with pytest.raises(ValueError, match="not a readable demonstration episode"):  # also accepted after the command
        cli.main(["train", "--demos", str(folder), "--out", str(tmp_path / "run"), *TRAIN, "--debug"])


def test_real_entry_point(tmp_path: Path) -> None:
    """The command-line path (a new process): exit status 2, one line, no traceback."""
    blocker = tmp_path / "taken"
    blocker.write_text("")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")])}
    command = [sys.executable, "-m", "mgpi_agent.cli", "simulate", "--out", str(blocker), "--no-progress"]
    plain = subprocess.run(command, capture_output=True, text=True, env=env, check=False)
    assert plain.returncode == 2
    assert "Traceback" not in plain.stderr and str(blocker) in plain.stderr


# --------------------------------------------------------------------------- the env


def test_negative_seed_names_the_argument() -> None:
    env = social_party_v0.parallel_env()
    for seed in (-1, 1.5, True):
        with pytest.raises(ValueError, match="seed"):
            env.reset(seed=seed)
    env.reset(seed=0)  # still usable


def test_max_cycles_bound() -> None:
    with pytest.raises(ValueError, match=r"max_cycles must be an integer in \[1, 100000\]"):
        social_party_v0.parallel_env(max_cycles=10**9)
    social_party_v0.parallel_env(max_cycles=MAX_CYCLES)


def test_zero_d_integer_tensors_and_arrays_are_actions() -> None:
    env = social_party_v0.parallel_env(max_cycles=10)
    env.reset(seed=0)
    for value in (torch.tensor(1), np.array(2), np.int8(3), torch.tensor([1]), 4):
        env.step({a: value for a in env.agents})
    for value in (torch.tensor(1.0), torch.tensor(True), np.float32(1.0), torch.tensor([1, 2])):
        with pytest.raises(TypeError, match="must be an integer"):
            env.step({a: value for a in env.agents})


def test_space_dicts() -> None:
    env = social_party_v0.parallel_env()
    assert set(env.observation_spaces) == set(env.possible_agents) == set(env.action_spaces)
    assert env.observation_spaces["guest_0"] == env.observation_space("guest_0")
    assert env.action_spaces["guest_3"] == env.action_space("guest_3")


def test_position_bounds_are_realistic() -> None:
    env = social_party_v0.parallel_env(observation_format="dict")
    box = env.observation_space("guest_0")["rel_pos"]
    assert np.all(box.high == POSITION_BOUND_M) and POSITION_BOUND_M <= 50
    observations, _ = env.reset(seed=1)
    assert all(env.observation_space(a).contains(o) for a, o in observations.items())


class _Source:
    """A user's own LayoutSource (not a list): its layouts are checked as they are drawn."""

    name = "mine"

    def __init__(self, layouts, max_agents=None):
        self.layouts = layouts
        self.max_agents = max(lay.n_agents for lay in layouts) if max_agents is None else max_agents

    def __len__(self):
        return len(self.layouts)

    def __getitem__(self, index):
        return self.layouts[index]


def test_layout_in_millimetres_is_refused() -> None:
    people = np.array([[0.0, 0.0], [0.8, 0.1], [3.0, 2.5]])
    layout = Layout(people * 1000.0, np.zeros(3), np.array([0, 0, 1]), source="mm")
    with pytest.raises(ValueError, match=r"layout mm\[0\] spans 3,9\d\d\.\d m.*metres"):
        social_party_v0.parallel_env(layouts=[layout])  # a list: every layout checked when the env is built
    env = social_party_v0.parallel_env(layouts=_Source([layout]))
    with pytest.raises(ValueError, match=r"layout mm\[0\] spans 3,9\d\d\.\d m.*metres"):
        env.reset(seed=0)  # a source of the user's own: when drawn
    with pytest.raises(ValueError, match=r"layout mm\[0\] spans"):
        social_party_v0.vector_env(2, layouts=_Source([layout])).reset(seed=0)


def test_folder_in_millimetres_read_at_scale_one_fails_clearly(tmp_path: Path) -> None:
    from test_layouts import write_scene  # the data sets' .mat format

    frame = np.array([[1, 0.0, 0.0, 0.0], [2, 800.0, 0.0, np.pi], [3, 4000.0, 3000.0, 1.0]])
    folder = write_scene(tmp_path / "mm", [frame], [[[1, 2]]])
    with pytest.warns(UserWarning, match="suggests millimetres"), \
            pytest.raises(ValueError, match="its spacing suggests millimetres: DatasetLayouts\\(path, scale=1000\\)"):
        social_party_v0.parallel_env(layouts=str(folder))
    from social_party_env.layouts.datasets import DatasetLayouts

    metres = social_party_v0.parallel_env(layouts=DatasetLayouts(folder, scale=1000.0))
    metres.reset(seed=0)


def test_a_folder_some_of_whose_frames_are_too_wide_is_refused_with_the_count(tmp_path: Path) -> None:
    """A slightly wrong scale refuses some layouts only: the env says how many when it is
    built, instead of failing at random resets (perhaps mid-training)."""
    from test_layouts import write_scene

    small = np.array([[1, 0.0, 0.0, 0.0], [2, 0.8, 0.0, np.pi], [3, 2.0, 2.0, 1.0]])
    wide = np.array([[1, 0.0, 0.0, 0.0], [2, 0.8, 0.0, np.pi], [3, 30.0, 2.0, 1.0]])
    folder = write_scene(tmp_path / "mixed", [small, wide, small, wide, wide], [[[1, 2]]] * 5)
    with pytest.raises(ValueError, match=r"3 of its 5 layouts are refused; the first:\) layout mixed\[1\] spans"):
        social_party_v0.parallel_env(layouts=str(folder))


def test_a_source_no_episode_can_start_from_is_refused_when_the_env_is_built(tmp_path: Path) -> None:
    from test_layouts import write_scene

    one = Layout(np.zeros((1, 2)), np.zeros(1), [0])
    with pytest.raises(ValueError, match="'mine' has no layouts"):
        social_party_v0.parallel_env(layouts=_Source([], max_agents=3))
    with pytest.raises(ValueError, match="max_agents must be a positive integer.*got 0"):
        social_party_v0.parallel_env(layouts=_Source([one], max_agents=0))
    with pytest.raises(ValueError, match="max_agents must be a positive integer.*got 2.5"):
        social_party_v0.vector_env(2, layouts=_Source([one], max_agents=2.5))
    lonely = write_scene(tmp_path / "lonely", [np.array([[1, 0.0, 0.0, 0.0]])], [[[1]]])
    with pytest.raises(ValueError, match=r"has no layouts \(lonely: 1 of 1 annotated frames have fewer than 2"):
        social_party_v0.parallel_env(layouts=str(lonely))


def test_a_layout_with_more_people_than_max_agents_is_refused_at_reset() -> None:
    five = Layout(np.array([[0, 0], [0.9, 0], [0.45, 0.7], [3, 3], [3.8, 3]]), np.zeros(5), [0, 0, 0, 1, 1])
    env = social_party_v0.parallel_env(layouts=_Source([five], max_agents=3))
    with pytest.raises(ValueError, match=r"custom\[0\] has 5 people, but its source 'mine' says max_agents = 3"):
        env.reset(seed=0)
    with pytest.raises(ValueError, match="has 5 people, but its source 'mine' says max_agents = 3"):
        social_party_v0.vector_env(2, layouts=_Source([five], max_agents=3)).reset(seed=0)


# --------------------------------------------------------------------------- the shim and padding


def test_shim_signatures_and_docs() -> None:
    for function in (social_party_v0.parallel_env, social_party_v0.env, social_party_v0.raw_env):
        parameters = inspect.signature(function).parameters
        assert "scenario" in parameters and "max_cycles" in parameters
        assert not any(p.kind is inspect.Parameter.VAR_KEYWORD for p in parameters.values())
        assert function.__doc__ and "parallel_env" in (function.__doc__ + function.__name__)
    from pettingzoo.utils.conversions import parallel_to_aec_wrapper

    assert type(social_party_v0.raw_env()) is parallel_to_aec_wrapper  # as documented: bare
    for function in (social_party_v0.parallel_env, social_party_v0.env, social_party_v0.raw_env):
        assert "pad_agents" in inspect.signature(function).parameters  # the AEC envs take it too
    assert len(social_party_v0.env(pad_agents=True).possible_agents) == len(social_party_v0.env().possible_agents)


@pytest.mark.parametrize("observation_format", ["flat", "dict"])
def test_pad_agents(observation_format: str) -> None:
    env = social_party_v0.parallel_env(max_cycles=3, pad_agents=True, observation_format=observation_format)
    assert isinstance(env, PadAgents)
    observations, infos = env.reset(seed=0)
    assert env.agents == env.possible_agents
    absent = [a for a in env.agents if infos[a]["present"] == 0]
    assert absent, "seed 0 has a scene smaller than the largest"
    for a in env.agents:
        assert env.observation_space(a).contains(observations[a])
    while env.agents:
        observations, rewards, _, _, infos = env.step({a: 0 for a in env.agents})
        assert all(rewards[a] == 0.0 for a in absent)


def test_pad_agents_refuses_an_aec_env() -> None:
    with pytest.raises(TypeError, match="pad_agents_v0 wraps a parallel env"):
        pad_agents_v0(social_party_v0.env())


# --------------------------------------------------------------------------- tools


def test_bench_env_without_its_reference_is_an_error(monkeypatch) -> None:
    spec = importlib.util.spec_from_file_location("bench_env", REPO / "benchmarks" / "bench_env.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    monkeypatch.setitem(sys.modules, "mpe2", None)  # as if mpe2 were not installed
    with pytest.raises(SystemExit, match=r"pip install -e '\.\[bench\]'"):
        bench.main(["--steps", "10"])


def test_statistics_help_shows_defaults(capsys) -> None:
    from social_party_env.layouts import statistics

    with pytest.raises(SystemExit):
        statistics.main(["--help"])
    assert "(default: 2000)" in capsys.readouterr().out


def test_result_files_are_atomic_with_ordinary_permissions(tmp_path: Path) -> None:
    import stat

    from social_party_env.files import FILE_MODE, atomic_path, write_text
    from social_party_env.video import save_video

    written = [write_text(tmp_path / "a.json", "{}"),
               save_video([np.zeros((16, 16, 3), np.uint8)] * 2, tmp_path / "b.gif")]
    for path in written:
        assert stat.S_IMODE(path.stat().st_mode) == FILE_MODE == 0o644  # not mkstemp's 0600
    with pytest.raises(RuntimeError, match="killed"):
        with atomic_path(tmp_path / "a.json") as temporary:
            temporary.write_text("half a fi")
            raise RuntimeError("killed while writing")
    assert (tmp_path / "a.json").read_text() == "{}"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.json", "b.gif"]


def test_errors_naming_a_config_field_name_its_option_too(capsys: pytest.CaptureFixture[str], tmp_path) -> None:
    from mgpi_agent.cli import main

    assert main(["dagger", "--demos", str(tmp_path), "--out", str(tmp_path / "d"), "--rounds", "-1"]) == 2
    assert "DaggerConfig.rounds (--rounds) must be an integer >= 0, got -1" in capsys.readouterr().err


def test_a_simulation_that_cannot_start_leaves_no_folder(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                         capsys) -> None:
    """No data sets for the paper preset: the error names the fix, and the folder the command
    would have made is not left behind holding a lock file."""
    from mgpi_agent.cli import main

    monkeypatch.delenv("SOCIAL_PARTY_DATA", raising=False)
    out = tmp_path / "never"
    assert main(["simulate", "--preset", "paper", "--out", str(out), "--no-progress"]) == 2
    assert "(on the command line --data-dir)" in capsys.readouterr().err
    assert not out.exists()
