"""Expert demonstrations: run the scripted expert of ``social_party_v0`` and record it.

One ``.npz`` file per episode holds the RAW trajectory, not observation windows
(those are cut on the training device by :mod:`mgpi_agent.data`, with the env's own
observation function):

=================  ===================  =============================================
key                shape, dtype         meaning
=================  ===================  =============================================
``positions``      (T+1, n, 2) float32  metres, step 0 (the layout) .. T
``gazes``          (T+1, n, 2) float32  unit gaze vectors
``actions``        (T+1, n) int8        action taken at the last step (row 0: initial)
``group_ids``      (T+1, n) int16       ground-truth groups (evaluation only)
``expert_probs``   (T, n, A) float32    the expert's distribution of ``actions[t+1]``
                                        given the world at ``t`` (cross-entropy floor)
``expert_actions`` (T, n) int8          optional (DAgger rounds, where a learned policy
                                        acted): the expert's sampled action at ``t``,
                                        the hard label; absent: ``actions[1:]``
=================  ===================  =============================================

plus 0-d metadata arrays: ``scenario``, ``layout_source``, ``layout_index``, ``seed``,
``n_actions``, ``format_version``, ``episode`` and ``rules`` (the expert's rule set; a
file without it predates rule sets and holds the ``attentive`` rules).
Loading and resuming check each file's own metadata (and its number of steps) against
the manifest's plan; resuming simulates again any file that is missing, unreadable
(truncated, empty) or not the planned episode. :func:`simulate` holds a lock on the
folder while it writes: a second one into the same folder stops with a clear error.
Episodes are recorded by :func:`mgpi_agent.recorder.record_episode`.

A demonstration folder holds those files and a ``manifest.json`` (the
:class:`DemoConfig` and the planned episodes). Files are written atomically, so a
killed :func:`simulate` is resumed by running it again: finished episodes are
skipped. Episode ``i`` is seeded from ``np.random.SeedSequence([config.seed, i])``,
and the ``.npz`` files are written with fixed zip timestamps, so the same config
gives the same files byte for byte.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import os
import re
import zipfile
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import filelock
import numpy as np
from tqdm.auto import tqdm

from mgpi_agent.errors import OtherRunError
from mgpi_agent.recorder import Recording, record_expert_episodes
from social_party_env._io import atomic_write, write_json
from social_party_env.core.params import RULE_SETS, WorldParams

FORMAT = "mgpi-demonstrations"
FORMAT_VERSION = 1
MANIFEST = "manifest.json"
LOCK = ".simulate.lock"
#: The rule set of episode files that predate the ``rules`` field (v0.1).
LEGACY_RULES = "attentive"
#: The old name, still imported by ``mgpi_agent.groups.protocols``; new code uses ``write_json``.
write_json_atomic = write_json
ARRAY_KEYS = ("positions", "gazes", "actions", "group_ids", "expert_probs")
_ZIP_DATE = (1980, 1, 1, 0, 0, 0)  # fixed timestamp: identical runs give identical bytes


@dataclass(frozen=True)
class DemoConfig:
    """What to simulate. Every field but ``data_dir`` is part of the manifest."""

    layouts: tuple[tuple[str, int | None], ...] = (("procedural", 8),)
    """``(layout source, number of layouts)`` pairs. A source is a string of
    :func:`social_party_env.layouts.make_layout_source`: a name (``procedural``,
    ``synthetic``, ``coffee_break``, ``cocktail_party``, ...) or a folder of ``.mat`` files,
    in metres or as ``"FOLDER@UNITS_PER_METRE"`` (``@100``: centimetres; ``@auto``); ``k``
    layouts are taken evenly spaced over the source's indices (``None``: all of them)."""

    scenarios: tuple[str, ...] = ("static", "dynamic")
    """Scenarios to simulate; every layout is run once in each."""

    steps: int = 600
    """``T``, steps per episode (the paper: 600)."""

    seed: int = 0
    """Root seed; episode ``i`` resets the env with a seed drawn from
    ``SeedSequence([seed, i])``."""

    rules: str = "paper"
    """The expert's rule set: ``paper`` (the authors' simulator) or ``attentive``."""

    data_dir: str | None = None
    """Folder of the public data sets (default ``$SOCIAL_PARTY_DATA``); not recorded."""

    def __post_init__(self) -> None:
        layouts = tuple((str(name), None if k is None else int(k)) for name, k in self.layouts)
        object.__setattr__(self, "layouts", layouts)
        object.__setattr__(self, "scenarios", tuple(self.scenarios))
        if not layouts:
            raise ValueError("DemoConfig.layouts is empty: name at least one layout source")
        for name, k in layouts:
            if k is not None and k < 1:
                raise ValueError(f"DemoConfig.layouts: {name!r} asks for {k} layouts, need >= 1")
        if self.rules not in RULE_SETS:
            raise ValueError(f"unknown rules {self.rules!r}: expected one of {RULE_SETS}")
        for scenario in self.scenarios:
            if scenario not in ("static", "dynamic"):
                raise ValueError(f"unknown scenario {scenario!r}: expected 'static' or 'dynamic'")
        if not self.scenarios:
            raise ValueError("DemoConfig.scenarios is empty")
        if int(self.steps) < 1:
            raise ValueError(f"DemoConfig.steps must be >= 1, got {self.steps}")
        if int(self.seed) < 0:
            raise ValueError(f"DemoConfig.seed must be >= 0, got {self.seed}")

    def to_manifest(self) -> dict[str, Any]:
        """The fields that define the demonstrations (JSON types)."""
        return {
            "layouts": [[name, k] for name, k in self.layouts],
            "scenarios": list(self.scenarios),
            "steps": int(self.steps),
            "seed": int(self.seed),
            "rules": self.rules,
        }


#: Named presets of :func:`simulate`.
PRESETS: dict[str, DemoConfig] = {
    # the paper (Sec. 5, Training/Evaluation Scheme): 100 layouts of each data set, T=600
    "paper": DemoConfig(
        layouts=(("synthetic", 100), ("coffee_break", 100), ("cocktail_party", 100)),
        steps=600,
    ),
    # seconds on a laptop: for tests and smoke runs
    "small": DemoConfig(layouts=(("procedural", 6),), steps=120),
    # a moderate procedural set (no data sets needed): 2 x 60 episodes of 600 steps
    "procedural": DemoConfig(layouts=(("procedural", 60),), steps=600),
}


@dataclass(frozen=True)
class Episode:
    """One recorded episode (arrays as in the module docstring)."""

    positions: np.ndarray
    gazes: np.ndarray
    actions: np.ndarray
    group_ids: np.ndarray
    expert_probs: np.ndarray
    scenario: str
    layout_source: str
    layout_index: int
    seed: int
    n_actions: int
    episode: int = 0
    rules: str = "attentive"
    expert_actions: np.ndarray | None = None
    """``(T, n)`` the expert's sampled actions where another policy acted (DAgger); ``None``: the expert acted."""

    @property
    def labels(self) -> np.ndarray:
        """``(T, n)`` the expert's action at every state: the hard training targets."""
        return self.actions[1:] if self.expert_actions is None else self.expert_actions

    @property
    def steps(self) -> int:
        """``T``: number of transitions."""
        return int(self.expert_probs.shape[0])

    @property
    def n_agents(self) -> int:
        return int(self.actions.shape[1])

    @property
    def layout_key(self) -> tuple[str, int]:
        """Which initial layout this episode started from."""
        return (self.layout_source, self.layout_index)


@dataclass(frozen=True)
class DemoSet:
    """Episodes loaded from a demonstration folder (or a subset of them)."""

    episodes: tuple[Episode, ...]
    config: dict[str, Any] = field(default_factory=dict)
    path: str | None = None

    def __len__(self) -> int:
        return len(self.episodes)

    def __iter__(self) -> Iterator[Episode]:
        return iter(self.episodes)

    @property
    def scenarios(self) -> tuple[str, ...]:
        return tuple(sorted({e.scenario for e in self.episodes}))

    @property
    def rules(self) -> str:
        """The expert's rule set of every episode (``ValueError`` for a mix)."""
        rules = sorted({e.rules for e in self.episodes})
        if len(rules) != 1:
            raise ValueError(f"the demonstrations{_at(self.path)} mix rule sets {rules}: record each in its own folder")
        return rules[0]

    @property
    def layout_sources(self) -> tuple[str, ...]:
        return tuple(sorted({e.layout_source for e in self.episodes}))

    @property
    def n_samples(self) -> int:
        """Number of (episode, t, agent) training samples."""
        return sum(e.steps * e.n_agents for e in self.episodes)

    def select(
        self, scenario: str | None = None, layout_sources: Sequence[str] | None = None
    ) -> DemoSet:
        """The episodes of ``scenario`` (and of ``layout_sources``); error when none is left."""
        episodes = self.episodes
        if scenario is not None:
            episodes = tuple(e for e in episodes if e.scenario == scenario)
            if not episodes:
                raise ValueError(
                    f"the demonstrations{_at(self.path)} hold no {scenario!r} episodes "
                    f"(scenarios: {', '.join(self.scenarios) or 'none'})"
                )
        if layout_sources is not None:
            wanted = set(layout_sources)
            episodes = tuple(e for e in episodes if e.layout_source in wanted)
            if not episodes:
                raise ValueError(
                    f"the demonstrations{_at(self.path)} hold no episodes from layout sources "
                    f"{sorted(wanted)} (sources: {', '.join(self.layout_sources)})"
                )
        return DemoSet(episodes, self.config, self.path)


def _at(path: str | None) -> str:
    return f" in {path}" if path else ""


# --------------------------------------------------------------------------- planning


def resolve_config(preset_or_config: str | DemoConfig | Mapping[str, Any]) -> DemoConfig:
    """A preset name, a :class:`DemoConfig`, or a dict of its fields -> ``DemoConfig``."""
    if isinstance(preset_or_config, DemoConfig):
        return preset_or_config
    if isinstance(preset_or_config, str):
        if preset_or_config not in PRESETS:
            raise ValueError(
                f"unknown demonstration preset {preset_or_config!r}: expected one of {sorted(PRESETS)}"
            )
        return PRESETS[preset_or_config]
    if isinstance(preset_or_config, Mapping):
        known = {f.name for f in dataclasses.fields(DemoConfig)}
        unknown = sorted(set(preset_or_config) - known)
        if unknown:
            raise ValueError(f"unknown DemoConfig fields {unknown}; known: {sorted(known)}")
        values = dict(preset_or_config)
        values.setdefault("rules", LEGACY_RULES)  # a manifest from before rule sets
        if "layouts" in values:
            values["layouts"] = tuple(tuple(pair) for pair in values["layouts"])
        return DemoConfig(**values)
    raise TypeError(f"expected a preset name or a DemoConfig, got {type(preset_or_config).__name__}")


def episode_seed(seed: int, episode: int) -> int:
    """The int passed to ``env.reset(seed=...)`` for episode ``episode``."""
    return int(np.random.SeedSequence([int(seed), int(episode)]).generate_state(1, np.uint64)[0])


def layout_indices(n_available: int, count: int | None) -> list[int]:
    """``count`` indices evenly spaced over ``0 .. n_available-1`` (``None``: all)."""
    if count is None:
        return list(range(n_available))
    if count > n_available:
        raise ValueError(f"asked for {count} layouts but the source has only {n_available}")
    return [int(round(x)) for x in np.linspace(0, n_available - 1, count)] if count > 1 else [0]


def _episode_file(episode: int, scenario: str, source: str, index: int) -> str:
    return f"ep{episode:05d}_{scenario}_{_file_part(source)}_{index:05d}.npz"


def _file_part(source: str) -> str:
    """A layout source as part of a file name: a name as it is (``procedural``), a folder as
    its last part and a hash of the whole path (two folders of one name stay apart), never a
    path that would put the file in sub-folders."""
    if re.fullmatch(r"[A-Za-z0-9_.-]+", source):
        return source
    stem = re.sub(r"[^A-Za-z0-9_.-]+", "-", Path(source).name or "layouts").strip("-") or "layouts"
    return f"{stem}-{hashlib.sha1(source.encode()).hexdigest()[:8]}"


def plan_episodes(config: DemoConfig) -> list[dict[str, Any]]:
    """Every episode of ``config``: scenario, layout source and index, seed, file name."""
    from social_party_env.env import checked_layout_source

    plan: list[dict[str, Any]] = []
    sizes: dict[str, int] = {}
    for scenario in config.scenarios:
        for source, count in config.layouts:
            if source not in sizes:
                sizes[source] = len(checked_layout_source(source, data_dir=config.data_dir))
            for index in layout_indices(sizes[source], count):
                episode = len(plan)
                plan.append(
                    {
                        "episode": episode,
                        "scenario": scenario,
                        "layout_source": source,
                        "layout_index": index,
                        "seed": episode_seed(config.seed, episode),
                        "rules": config.rules,
                        "file": _episode_file(episode, scenario, source, index),
                    }
                )
    return plan


# --------------------------------------------------------------------------- simulation


def episode_arrays(recording: Recording, expert_actions: bool = False) -> dict[str, np.ndarray]:
    """A :class:`~mgpi_agent.recorder.Recording` in the dtypes of an episode file
    (with ``expert_actions``: also the expert's labels, for episodes another policy drove)."""
    arrays = {
        "positions": recording.positions.astype(np.float32),
        "gazes": recording.gazes.astype(np.float32),
        "actions": recording.actions.astype(np.int8),
        "group_ids": recording.group_ids.astype(np.int16),
        "expert_probs": recording.expert_probs.astype(np.float32),
    }
    if expert_actions:
        arrays["expert_actions"] = recording.expert_actions.astype(np.int8)
    return arrays




def _episode_metadata(item: Mapping[str, Any], n_actions: int) -> dict[str, np.ndarray]:
    metadata = {
        "scenario": np.array(item["scenario"]),
        "layout_source": np.array(item["layout_source"]),
        "layout_index": np.array(item["layout_index"], dtype=np.int64),
        "seed": np.array(item["seed"], dtype=np.uint64),
        "n_actions": np.array(n_actions, dtype=np.int64),
        "format_version": np.array(FORMAT_VERSION, dtype=np.int64),
        "episode": np.array(item["episode"], dtype=np.int64),
    }
    metadata["rules"] = np.array(item["rules"])
    return metadata


def _write_npz(path: Path, arrays: Mapping[str, np.ndarray]) -> None:
    """Atomic, byte-reproducible ``.npz`` (fixed zip timestamps, no compression)."""
    with atomic_write(path) as handle, zipfile.ZipFile(handle, "w", compression=zipfile.ZIP_STORED) as archive:
        for key, value in arrays.items():
            info = zipfile.ZipInfo(f"{key}.npy", date_time=_ZIP_DATE)
            with archive.open(info, "w", force_zip64=True) as member:
                np.lib.format.write_array(member, np.asarray(value), allow_pickle=False)


def write_episode(path: Path, recording: Recording, item: Mapping[str, Any], n_actions: int,
                  expert_actions: bool = False) -> None:
    """Write one planned episode ``item`` (a row of :func:`plan_episodes`' form) atomically
    (with ``expert_actions``: the expert's labels too, for episodes another policy drove)."""
    _write_npz(path, {**episode_arrays(recording, expert_actions), **_episode_metadata(item, n_actions)})


def finished_episode(path: Path, item: Mapping[str, Any], steps: int) -> bool:
    """The planned episode ``item`` is on disk at ``path``, readable (else record it again)."""
    return _finished(path, item, steps)


@contextlib.contextmanager
def folder_lock(folder: Path, command: str = "mgpi simulate", name: str = LOCK) -> Iterator[None]:
    """Hold ``folder``'s write lock (the file ``name`` in it), or fail at once, naming ``command``
    (what writes there), if another process holds it."""
    lock = filelock.FileLock(folder / name, timeout=0)
    try:
        lock.acquire()
    except filelock.Timeout:
        raise ValueError(
            f"another `{command}` is writing into {folder} (it holds {folder / name}): "
            "wait for it to finish, or use another folder"
        ) from None
    try:
        yield
    finally:
        lock.release()


def _check_manifest(out: Path, config: DemoConfig) -> None:
    if not (out / MANIFEST).exists():
        return
    existing = _read_manifest(out)
    if existing["config"] != config.to_manifest():
        raise OtherRunError(
            f"{out} already holds demonstrations of another config:\n"
            f"  on disk:   {json.dumps(existing['config'], sort_keys=True)}\n"
            f"  requested: {json.dumps(config.to_manifest(), sort_keys=True)}\n"
            "use another folder, or delete this one to start over"
        )


def _finished(path: Path, item: Mapping[str, Any], steps: int) -> bool:
    """The episode file exists, reads, and is the planned episode (else it is simulated again)."""
    if not path.is_file():
        return False
    try:
        check_episode(load_episode(path), item, steps, path)
    except ValueError:
        return False
    return True


def simulate(
    preset_or_config: str | DemoConfig | Mapping[str, Any],
    out_dir: str | os.PathLike[str],
    progress: bool = True,
) -> Path:
    """Simulate (or finish simulating) the demonstrations of a preset or config.

    Episodes already on disk are kept only if they read back and their own metadata
    (seed, steps, scenario, rule set, layout) is the plan's; others (truncated, empty, of
    another run) are simulated again. The folder is locked while it is written.

    Returns:
        ``out_dir`` as a :class:`~pathlib.Path`.

    Raises:
        ValueError: ``out_dir`` already holds demonstrations of another config, or
            something that is not a demonstration manifest, or another simulation is
            writing into it.
    """
    config, fresh = resolve_config(preset_or_config), not Path(out_dir).exists()
    out = demo_folder(out_dir)
    try:
        with folder_lock(out):
            record_planned(config, out, planned_todo(config, out), progress)
    except BaseException:
        # a folder this call made and nothing was written in (no data set found, say): leave no trace
        if fresh and all(path.name == LOCK for path in out.iterdir()):
            (out / LOCK).unlink(missing_ok=True)
            out.rmdir()
        raise
    return out


def demo_folder(out_dir: str | os.PathLike[str]) -> Path:
    """``out_dir``, created; ``ValueError`` if it is a file."""
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out} is a file, not a folder")
    out.mkdir(parents=True, exist_ok=True)
    return out


def planned_todo(config: DemoConfig, out: Path) -> list[dict[str, Any]]:
    """Check ``out``'s manifest against ``config``, write it, and return the planned
    episodes not yet on disk as planned (call it holding :func:`folder_lock`)."""
    _check_manifest(out, config)
    plan = plan_episodes(config)
    write_json(out / MANIFEST, {"format": FORMAT, "format_version": FORMAT_VERSION,
                                "config": config.to_manifest(), "episodes": plan})
    return [item for item in plan if not _finished(out / item["file"], item, config.steps)]


def record_planned(config: DemoConfig, out: Path, items: Sequence[Mapping[str, Any]], progress: bool = False) -> None:
    """Record the planned episodes ``items`` into ``out`` (each file written atomically).

    It takes no lock: :func:`simulate` holds the folder's, and so does a spread recording
    (``mgpi_agent.grids.simulate_spread``) while its tasks call this in other processes."""
    from social_party_env.env import checked_layout_source

    sources: dict[str, Any] = {}
    with tqdm(total=len(items), desc="simulate", unit="episode", disable=not progress) as bar:
        for chunk in _batches(items):
            for item in chunk:
                name = item["layout_source"]
                if name not in sources:
                    sources[name] = checked_layout_source(name, data_dir=config.data_dir)
            params = WorldParams(scenario=chunk[0]["scenario"], rules=chunk[0]["rules"])
            layouts = [sources[item["layout_source"]][item["layout_index"]] for item in chunk]
            recordings = record_expert_episodes(layouts, params, [item["seed"] for item in chunk], config.steps)
            for item, recording in zip(chunk, recordings):
                _write_npz(out / item["file"], {**episode_arrays(recording), **_episode_metadata(item, params.n_actions)})
            bar.update(len(chunk))


#: Episodes stepped as one batch of parties when demonstrations are recorded: enough for
#: NumPy's per-call overhead to vanish, few enough that a killed run loses little.
SIMULATE_BATCH = 32


def _batches(items: Sequence[Mapping[str, Any]]) -> list[list[Mapping[str, Any]]]:
    """``items`` in order, cut into batches of one scenario and rule set, at most ``SIMULATE_BATCH`` each."""
    batches: list[list[Mapping[str, Any]]] = []
    for item in items:
        key = (item["scenario"], item["rules"])
        if batches and len(batches[-1]) < SIMULATE_BATCH and (batches[-1][0]["scenario"], batches[-1][0]["rules"]) == key:
            batches[-1].append(item)
        else:
            batches.append([item])
    return batches


# --------------------------------------------------------------------------- loading


def _read_manifest(folder: Path) -> dict[str, Any]:
    path = folder / MANIFEST
    try:
        manifest = json.loads(path.read_text())
    except json.JSONDecodeError as error:
        raise ValueError(f"{path} is not valid JSON: not a demonstration folder? ({error})") from error
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
        raise ValueError(f"{path} is not a demonstration manifest (no format={FORMAT!r} entry)")
    if manifest.get("format_version") != FORMAT_VERSION:
        raise ValueError(
            f"{folder} holds demonstrations of format version {manifest.get('format_version')!r}; "
            f"this code reads version {FORMAT_VERSION}: simulate them again"
        )
    if not isinstance(manifest.get("config"), dict) or not isinstance(manifest.get("episodes"), list):
        raise ValueError(f"{path} is not a complete demonstration manifest (no config or episodes): "
                         "simulate the folder again")
    return manifest


def load_episode(path: str | os.PathLike[str]) -> Episode:
    """Read one episode file (``ValueError`` if it is not one of this format version)."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as data:
            values = {key: data[key] for key in data.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as error:
        # NumPy's own text suggests allow_pickle=True (running the file's code): not ours to give
        detail = type(error).__name__ if "allow_pickle" in str(error) else str(error)
        raise ValueError(f"{path} is not a readable demonstration episode ({detail}): delete it and run "
                         "`mgpi simulate` again (it records the missing episodes)") from error
    missing = [k for k in (*ARRAY_KEYS, "format_version", "scenario") if k not in values]
    if missing:
        raise ValueError(f"{path} is not a demonstration episode (lacks {missing})")
    version = int(values["format_version"])
    if version != FORMAT_VERSION:
        raise ValueError(
            f"{path} has format version {version}; this code reads version {FORMAT_VERSION}"
        )
    return Episode(
        positions=values["positions"],
        gazes=values["gazes"],
        actions=values["actions"],
        group_ids=values["group_ids"],
        expert_probs=values["expert_probs"],
        scenario=str(values["scenario"]),
        layout_source=str(values["layout_source"]),
        layout_index=int(values["layout_index"]),
        seed=int(values["seed"]),
        n_actions=int(values["n_actions"]),
        episode=int(values["episode"]),
        rules=str(values["rules"]) if "rules" in values else LEGACY_RULES,
        expert_actions=values.get("expert_actions"),
    )


def check_episode(episode: Episode, item: Mapping[str, Any], steps: int, path: Path) -> None:
    """``ValueError`` unless ``episode`` (read from ``path``) is the planned ``item`` of ``steps`` steps."""
    found = {"episode": episode.episode, "scenario": episode.scenario, "layout_source": episode.layout_source,
             "layout_index": episode.layout_index, "seed": episode.seed, "rules": episode.rules,
             "steps": episode.steps}
    planned = {**{k: item[k] for k in found if k in item}, "rules": item.get("rules", LEGACY_RULES),
               "steps": steps}
    wrong = [f"{k} {found[k]!r} (planned {planned[k]!r})" for k in found if found[k] != planned[k]]
    if wrong:
        raise ValueError(
            f"{path} is not the episode the manifest plans: it holds {', '.join(wrong)}; the folder mixes "
            "two simulations: run `mgpi simulate` with the folder's options again to re-simulate it"
        )


def load_demonstrations(
    folder: str | os.PathLike[str], scenario: str | None = None, allow_partial: bool = False
) -> DemoSet:
    """Load a demonstration folder written by :func:`simulate`.

    Every episode file's own metadata is checked against the manifest's plan.

    Args:
        folder: the folder.
        scenario: keep only this scenario's episodes.
        allow_partial: load the finished episodes of an interrupted simulation
            instead of raising.

    Raises:
        FileNotFoundError: no such folder.
        ValueError: the folder is empty, is not a demonstration folder, has another
            format version, holds episodes that are not the planned ones, or (unless
            ``allow_partial``) misses episodes.
    """
    path = Path(folder)
    if not path.is_dir():
        raise FileNotFoundError(f"no demonstration folder at {path}")
    if not (path / MANIFEST).is_file():
        if not any(path.iterdir()):
            raise ValueError(f"{path} is empty: run `mgpi simulate --out {path}` first")
        raise ValueError(
            f"{path} is not a demonstration folder (no {MANIFEST}); it holds "
            f"{sorted(p.name for p in path.iterdir())[:5]}"
        )
    manifest = _read_manifest(path)
    plan = manifest["episodes"]
    present = [item for item in plan if (path / item["file"]).is_file()]
    if len(present) < len(plan) and not allow_partial:
        raise ValueError(
            f"{path} is an unfinished simulation ({len(present)} of {len(plan)} episodes): "
            "run `mgpi simulate` with the same options again to finish it"
        )
    if scenario is not None:
        present = [item for item in present if item["scenario"] == scenario]
    episodes = []
    for item in present:
        episode = load_episode(path / item["file"])
        check_episode(episode, item, int(manifest["config"]["steps"]), path / item["file"])
        episodes.append(episode)
    if not episodes:
        raise ValueError(
            f"{path} holds no episodes" + (f" of scenario {scenario!r}" if scenario else "")
        )
    return DemoSet(tuple(episodes), manifest["config"], str(path))
