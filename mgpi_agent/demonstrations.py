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
=================  ===================  =============================================

plus 0-d metadata arrays: ``scenario``, ``layout_source``, ``layout_index``, ``seed``,
``n_actions``, ``format_version``, ``episode``.

A demonstration folder holds those files and a ``manifest.json`` (the
:class:`DemoConfig` and the planned episodes). Files are written atomically, so a
killed :func:`simulate` is resumed by running it again: finished episodes are
skipped. Episode ``i`` is seeded from ``np.random.SeedSequence([config.seed, i])``,
and the ``.npz`` files are written with fixed zip timestamps, so the same config
gives the same files byte for byte.
"""

from __future__ import annotations

import dataclasses
import json
import os
import tempfile
import zipfile
from collections.abc import Collection, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from tqdm.auto import tqdm

FORMAT = "mgpi-demonstrations"
FORMAT_VERSION = 1
MANIFEST = "manifest.json"
ARRAY_KEYS = ("positions", "gazes", "actions", "group_ids", "expert_probs")
_ZIP_DATE = (1980, 1, 1, 0, 0, 0)  # fixed timestamp: identical runs give identical bytes


@dataclass(frozen=True)
class DemoConfig:
    """What to simulate. Every field but ``data_dir`` is part of the manifest."""

    layouts: tuple[tuple[str, int | None], ...] = (("procedural", 8),)
    """``(layout source, number of layouts)`` pairs. A source is a name of
    :func:`social_party_env.layouts.make_layout_source` (``procedural``, ``synthetic``,
    ``coffee_break``, ``cocktail_party``); ``k`` layouts are taken evenly spaced over
    the source's indices (``None``: all of them)."""

    scenarios: tuple[str, ...] = ("static", "dynamic")
    """Scenarios to simulate; every layout is run once in each."""

    steps: int = 600
    """``T``, steps per episode (the paper: 600)."""

    seed: int = 0
    """Root seed; episode ``i`` resets the env with a seed drawn from
    ``SeedSequence([seed, i])``."""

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
    return f"ep{episode:05d}_{scenario}_{source}_{index:05d}.npz"


def plan_episodes(config: DemoConfig) -> list[dict[str, Any]]:
    """Every episode of ``config``: scenario, layout source and index, seed, file name."""
    from social_party_env.layouts import make_layout_source

    plan: list[dict[str, Any]] = []
    sizes: dict[str, int] = {}
    for scenario in config.scenarios:
        for source, count in config.layouts:
            if source not in sizes:
                sizes[source] = len(make_layout_source(source, data_dir=config.data_dir))
            for index in layout_indices(sizes[source], count):
                episode = len(plan)
                plan.append(
                    {
                        "episode": episode,
                        "scenario": scenario,
                        "layout_source": source,
                        "layout_index": index,
                        "seed": episode_seed(config.seed, episode),
                        "file": _episode_file(episode, scenario, source, index),
                    }
                )
    return plan


# --------------------------------------------------------------------------- simulation


def run_episode(env: Any, layout_index: int, seed: int, steps: int) -> dict[str, np.ndarray]:
    """Run the expert in ``env`` for ``steps`` steps and return the raw arrays."""
    _, infos = env.reset(seed=seed, options={"layout": layout_index})
    world = env.world
    n = world.n_agents
    positions = np.empty((steps + 1, n, 2), dtype=np.float32)
    gazes = np.empty((steps + 1, n, 2), dtype=np.float32)
    actions = np.empty((steps + 1, n), dtype=np.int8)
    group_ids = np.empty((steps + 1, n), dtype=np.int16)
    expert_probs = np.empty((steps, n, env.n_actions), dtype=np.float32)

    def record(t: int) -> None:
        positions[t], gazes[t] = env.world.positions, env.world.gazes
        actions[t], group_ids[t] = env.world.actions, env.world.group_ids

    record(0)
    for t in range(steps):
        expert_probs[t] = env.expert_action_probs()
        _, _, _, _, infos = env.step({a: infos[a]["expert_action"] for a in env.agents})
        record(t + 1)
    return {
        "positions": positions,
        "gazes": gazes,
        "actions": actions,
        "group_ids": group_ids,
        "expert_probs": expert_probs,
    }


def _write_npz(path: Path, arrays: Mapping[str, np.ndarray]) -> None:
    """Atomic, byte-reproducible ``.npz`` (fixed zip timestamps, no compression)."""
    descriptor, temporary_name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    temporary = Path(temporary_name)
    try:
        with os.fdopen(descriptor, "wb") as handle:
            with zipfile.ZipFile(handle, "w", compression=zipfile.ZIP_STORED) as archive:
                for key, value in arrays.items():
                    info = zipfile.ZipInfo(f"{key}.npy", date_time=_ZIP_DATE)
                    with archive.open(info, "w", force_zip64=True) as member:
                        np.lib.format.write_array(member, np.asarray(value), allow_pickle=False)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(temporary, path)
    finally:
        temporary.unlink(missing_ok=True)


def write_json_atomic(path: str | os.PathLike[str], payload: Any) -> Path:
    """Write ``payload`` as JSON to ``path`` via a temporary file and ``os.replace``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    descriptor, temporary_name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    temporary = Path(temporary_name)
    try:
        with os.fdopen(descriptor, "w") as handle:
            json.dump(payload, handle, indent=2, sort_keys=True)
            handle.write("\n")
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(temporary, path)
    finally:
        temporary.unlink(missing_ok=True)
    return path


def simulate(
    preset_or_config: str | DemoConfig | Mapping[str, Any],
    out_dir: str | os.PathLike[str],
    progress: bool = True,
    episodes: Collection[int] | None = None,
) -> Path:
    """Simulate (or finish simulating) the demonstrations of a preset or config.

    ``episodes`` records only those episode numbers (``None``: all); the launcher of
    :func:`mgpi_agent.grids.simulate_spread` gives each task its share.

    Returns:
        ``out_dir`` as a :class:`~pathlib.Path`.

    Raises:
        ValueError: ``out_dir`` already holds demonstrations of another config, or
            something that is not a demonstration manifest.
    """
    from social_party_env import social_party_v0

    config = resolve_config(preset_or_config)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    manifest_path = out / MANIFEST
    if manifest_path.exists():
        existing = _read_manifest(out)
        if existing["config"] != config.to_manifest():
            raise ValueError(
                f"{out} already holds demonstrations of another config:\n"
                f"  on disk:   {json.dumps(existing['config'], sort_keys=True)}\n"
                f"  requested: {json.dumps(config.to_manifest(), sort_keys=True)}\n"
                "use another folder, or delete this one to start over"
            )
    plan = plan_episodes(config)
    write_json_atomic(
        manifest_path,
        {"format": FORMAT, "format_version": FORMAT_VERSION, "config": config.to_manifest(), "episodes": plan},
    )
    todo = [item for item in plan if not (out / item["file"]).exists()]
    if episodes is not None:  # issue 12 hook: this task's share of a spread recording
        todo = [item for item in todo if item["episode"] in episodes]
    envs: dict[tuple[str, str], Any] = {}
    bar = tqdm(total=len(plan), initial=len(plan) - len(todo), desc="simulate", unit="episode", disable=not progress)
    for item in todo:
        key = (item["scenario"], item["layout_source"])
        if key not in envs:
            # J=1, H=1: the env's observations are not recorded, so keep them cheap
            envs[key] = social_party_v0.parallel_env(
                scenario=item["scenario"],
                layouts=item["layout_source"],
                data_dir=config.data_dir,
                n_neighbours=1,
                history=1,
                max_cycles=config.steps,
                reward="none",
            )
        env = envs[key]
        arrays = run_episode(env, item["layout_index"], item["seed"], config.steps)
        metadata = {
            "scenario": np.array(item["scenario"]),
            "layout_source": np.array(item["layout_source"]),
            "layout_index": np.array(item["layout_index"], dtype=np.int64),
            "seed": np.array(item["seed"], dtype=np.uint64),
            "n_actions": np.array(env.n_actions, dtype=np.int64),
            "format_version": np.array(FORMAT_VERSION, dtype=np.int64),
            "episode": np.array(item["episode"], dtype=np.int64),
        }
        _write_npz(out / item["file"], {**arrays, **metadata})
        bar.update(1)
    bar.close()
    for env in envs.values():
        env.close()
    return out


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
    return manifest


def load_episode(path: str | os.PathLike[str]) -> Episode:
    """Read one episode file (``ValueError`` if it is not one of this format version)."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as data:
            values = {key: data[key] for key in data.files}
    except (OSError, ValueError, zipfile.BadZipFile) as error:
        raise ValueError(f"{path} is not a readable demonstration episode: {error}") from error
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
    )


def load_demonstrations(
    folder: str | os.PathLike[str], scenario: str | None = None, allow_partial: bool = False
) -> DemoSet:
    """Load a demonstration folder written by :func:`simulate`.

    Args:
        folder: the folder.
        scenario: keep only this scenario's episodes.
        allow_partial: load the finished episodes of an interrupted simulation
            instead of raising.

    Raises:
        FileNotFoundError: no such folder.
        ValueError: the folder is empty, is not a demonstration folder, has another
            format version, or (unless ``allow_partial``) misses episodes.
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
    plan = manifest.get("episodes", [])
    present = [item for item in plan if (path / item["file"]).is_file()]
    if len(present) < len(plan) and not allow_partial:
        raise ValueError(
            f"{path} is an unfinished simulation ({len(present)} of {len(plan)} episodes): "
            "run `mgpi simulate` with the same options again to finish it"
        )
    if scenario is not None:
        present = [item for item in present if item["scenario"] == scenario]
    episodes = tuple(load_episode(path / item["file"]) for item in present)
    if not episodes:
        raise ValueError(
            f"{path} holds no episodes" + (f" of scenario {scenario!r}" if scenario else "")
        )
    return DemoSet(episodes, manifest["config"], str(path))
