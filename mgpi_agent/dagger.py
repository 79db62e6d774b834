"""DAgger (Ross, Gordon and Bagnell, 2011) on the scripted expert: ``mgpi dagger``.

Behaviour cloning trains on the expert's states and is then tested on its own; the
policy's small mistakes take it to states the expert never visits, where it was never
taught. This env can label any state: the world is defined for any joint action and
the expert gives its ``action_probs`` everywhere. So, for rounds ``k = 1 .. K``:

1. roll out the mixture ``beta_k * expert + (1 - beta_k) * policy_{k-1}`` (every guest
   decentrally from its own observation, sampling from its softmax; each guest at each
   step takes the expert's sampled action with probability ``beta_k = beta_decay ** k``)
   on the training layouts, recording every visited state with the expert's
   distribution and sampled action there (:func:`mgpi_agent.recorder.record_episode`);
2. aggregate: the demonstrations plus every round so far;
3. retrain, warm-started from ``policy_{k-1}``, for ``round_epochs`` epochs (on the
   training fold's demonstrations and the rounds; the last round is also tested on the
   held-out fold's demonstrations).

Round 0 is behaviour cloning (``beta_0 = 1``: the demonstrations alone), trained here
or given (``initial_checkpoint``, e.g. the main job's MGpi run).

A DAgger folder holds ``dagger.json`` (the config and the demonstrations it extends)
and one folder per round: ``round_KK/data`` -- episode files and a manifest of the
demonstration format (:mod:`mgpi_agent.demonstrations`, with the expert's sampled
actions as ``expert_actions``), so ``load_demonstrations`` reads a round like any
demonstrations --, ``round_KK/run`` (a training run) and ``round_KK/round.json``
(written last: a round with it is finished). Running again with the same folder and
options resumes: finished rounds are reused, an unfinished round's episode files are
kept if they are the planned ones and its training resumes from its checkpoint.
Episode ``i`` of round ``k`` is seeded from ``SeedSequence([seed, k, i])``, the policy's
sampling from the same seed, so a round is reproducible.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from tqdm.auto import tqdm

from mgpi_agent import _cli
from mgpi_agent.config import HOW_IT_RAN, SMALL, TrainConfig, resolve_device
from mgpi_agent.data import two_fold_split
from mgpi_agent.demonstrations import (
    FORMAT,
    FORMAT_VERSION,
    MANIFEST,
    DemoSet,
    finished_episode,
    folder_lock,
    load_demonstrations,
    write_episode,
)
from mgpi_agent.errors import OtherRunError, describe_differences
from mgpi_agent.launch import (
    GridError,
    Task,
    add_launch_options,
    launch_config,
    run_tasks,
    stderr_log,
)
from mgpi_agent.metrics import evaluate
from mgpi_agent.policy import MGpiPolicy
from mgpi_agent.recorder import record_episode
from mgpi_agent.run import checkpoint_fingerprint, demo_fingerprint, load_run
from mgpi_agent.train import model_config_of, train
from social_party_env._io import folder_relative, write_json
from social_party_env.core.params import WorldParams

__all__ = ["DaggerConfig", "add_dagger", "beta", "dagger", "record_round", "round_seed"]

CONFIG_NAME = "dagger.json"
ROUND_NAME = "round.json"


@dataclass(frozen=True)
class DaggerConfig:
    """DAgger's options; ``train`` trains round 0 (behaviour cloning) and every retraining."""

    train: TrainConfig = SMALL
    """Training options (model, J, H, scenario, seed, batch, soft labels, device)."""

    rounds: int = 3
    """K, rounds of roll out, label, aggregate, retrain after behaviour cloning."""

    beta_decay: float = 0.5
    """Round k rolls out the expert with probability beta_decay**k per guest and step (0: the policy alone)."""

    round_epochs: int = 2
    """Epochs of each round's retraining (warm-started from the previous round's weights)."""

    episodes_per_round: int | None = None
    """Episodes recorded per round, cycling over the training layouts (unset: one per training layout)."""

    steps: int | None = None
    """Steps per recorded episode (unset: the demonstrations' steps)."""

    fold: int | None = 0
    """Train on this fold of the two-fold split by layout, test on the other (unset: every layout)."""

    visit_layouts: str | None = None
    """A demonstration folder whose layouts the rounds visit instead of the training fold's:
    episode i of round k on its layout number ``(k - 1) * n + i`` in turn (``n`` episodes a
    round), so that the policy's own states, and the simulator's groups in them, come from many
    scenes. Its layouts that the demonstrations also hold (either fold) are left out, so the
    held-out ones are never visited (unset: the training fold's layouts, every round)."""

    rollout_device: str = "cpu"
    """Torch device of the policy while recording (a few rows per step: the CPU is faster)."""

    def __post_init__(self) -> None:
        for name in ("rounds", "round_epochs"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < (0 if name == "rounds" else 1):
                raise ValueError(f"DaggerConfig.{name} must be an integer >= {0 if name == 'rounds' else 1}, "
                                 f"got {value!r}")
        if not 0.0 <= self.beta_decay <= 1.0:
            raise ValueError(f"DaggerConfig.beta_decay must be in [0, 1], got {self.beta_decay!r}")
        for name in ("episodes_per_round", "steps"):
            value = getattr(self, name)
            if value is not None and (isinstance(value, bool) or not isinstance(value, int) or value < 1):
                raise ValueError(f"DaggerConfig.{name} must be unset or an integer >= 1, got {value!r}")
        if self.fold not in (None, 0, 1):
            raise ValueError(f"DaggerConfig.fold must be unset, 0 or 1, got {self.fold!r}")

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def beta(config: DaggerConfig, round_index: int) -> float:
    """``beta_k``: the expert's share of the mixture in round ``k`` (1 in round 0)."""
    return float(config.beta_decay ** round_index)


def round_seed(seed: int, round_index: int, episode: int) -> int:
    """The env seed of episode ``episode`` of round ``round_index``."""
    return int(np.random.SeedSequence([int(seed), int(round_index), int(episode)]).generate_state(1, np.uint64)[0])


# --------------------------------------------------------------------------- recording


def _training_layouts(config: DaggerConfig, demo_set: DemoSet) -> list[tuple[str, int]]:
    """The training fold's layouts (never the held-out ones)."""
    episodes = demo_set.episodes if config.fold is None else two_fold_split(demo_set, config.train.split_seed)[
        config.fold].episodes
    return sorted({e.layout_key for e in episodes})


def visited_layouts(config: DaggerConfig, demo_set: DemoSet) -> list[tuple[str, int]]:
    """The layouts of ``config.visit_layouts`` that DAgger may visit: none of the demonstrations'."""
    assert config.visit_layouts is not None
    own = {e.layout_key for e in demo_set.episodes}
    pool = sorted({e.layout_key for e in load_demonstrations(config.visit_layouts).episodes} - own)
    if not pool:
        raise ValueError(f"DaggerConfig.visit_layouts {config.visit_layouts}: it holds no layout that the "
                         "demonstrations do not: record other layouts for DAgger to visit")
    return pool


def plan_round(config: DaggerConfig, demo_set: DemoSet, round_index: int) -> list[dict[str, Any]]:
    """The episodes of round ``round_index``, as rows of a demonstration manifest."""
    training = _training_layouts(config, demo_set)
    count = config.episodes_per_round or len(training)
    layouts, first = training, 0
    if config.visit_layouts is not None:
        layouts, first = visited_layouts(config, demo_set), (round_index - 1) * count
    plan = []
    for i in range(count):
        source, index = layouts[(first + i) % len(layouts)]
        episode = round_index * 100_000 + i  # unique over the demonstrations and every round
        plan.append({"episode": episode, "scenario": config.train.scenario, "layout_source": source,
                     "layout_index": index, "seed": round_seed(config.train.seed, round_index, i),
                     "rules": demo_set.rules, "file": f"ep{episode:07d}_{config.train.scenario}_{source}_{index:05d}.npz"})
    return plan


def _steps(config: DaggerConfig, demo_set: DemoSet) -> int:
    return config.steps or min(e.steps for e in demo_set.episodes)


def record_round(config: DaggerConfig, demo_set: DemoSet, round_index: int, checkpoint: str | os.PathLike[str],
                 folder: Path, data_dir: str | None = None, progress: bool = False) -> DemoSet:
    """Record round ``round_index`` into ``folder`` (resumable) and return its episodes.

    The policy of ``checkpoint`` drives every guest, mixed with the expert at
    ``beta(config, round_index)``; every visited state keeps the expert's probabilities
    and sampled action.
    """
    from social_party_env.env import checked_layout_source

    steps = _steps(config, demo_set)
    plan = plan_round(config, demo_set, round_index)
    folder.mkdir(parents=True, exist_ok=True)
    manifest = {"format": FORMAT, "format_version": FORMAT_VERSION, "episodes": plan,
                "config": {"steps": steps, "dagger_round": round_index, "beta": beta(config, round_index),
                           "policy": str(checkpoint), "scenarios": [config.train.scenario], "rules": demo_set.rules,
                           "seed": config.train.seed}}
    policy = MGpiPolicy.from_checkpoint(checkpoint, device=config.rollout_device, sample=True)
    params = WorldParams(scenario=config.train.scenario, rules=demo_set.rules)
    sources: dict[str, Any] = {}
    with folder_lock(folder, command="mgpi dagger"):
        write_json(folder / MANIFEST, manifest)
        for item in tqdm(plan, desc=f"dagger round {round_index}", unit="episode", disable=not progress):
            path = folder / item["file"]
            if finished_episode(path, item, steps):
                continue
            name = item["layout_source"]
            if name not in sources:
                sources[name] = checked_layout_source(name, data_dir=data_dir)
            policy.reset(item["seed"] % (2**63))
            recording = record_episode(sources[name][item["layout_index"]], params, item["seed"], steps, policy,
                                       policy.layout, expert_share=beta(config, round_index))
            write_episode(path, recording, item, params.n_actions, expert_actions=True)
    return load_demonstrations(folder)


# --------------------------------------------------------------------------- rounds


def _round_config(config: DaggerConfig, out: Path, round_index: int, epochs: int) -> TrainConfig:
    return dataclasses.replace(config.train, epochs=epochs, out_dir=str(out / f"round_{round_index:02d}" / "run"))


def _check_folder(out: Path, config: DaggerConfig, demo_set: DemoSet, initial: str | None, rules: str) -> None:
    """Write ``dagger.json``, or refuse a folder of another DAgger run, naming what differs.

    The demonstrations and the initial checkpoint are identified by content (fingerprints),
    not by the paths they were given as: the same data typed another way, or a copied folder,
    is the same run.
    """
    values = json.loads(json.dumps(config.to_dict()))
    for name in HOW_IT_RAN:  # they do not change the rounds
        values["train"].pop(name)
    values.pop("rollout_device")
    values.pop("rounds")  # round k never depends on K: a longer run extends a shorter one
    # folders by what they hold, not by where they are: a copied job is the same run
    if config.visit_layouts is not None:
        values["visit_layouts"] = [list(key) for key in visited_layouts(config, demo_set)]
    if config.train.gate_pretraining is not None:
        values["train"]["gate_pretraining"] = demo_fingerprint(load_demonstrations(config.train.gate_pretraining))
    # the expert's constants label every recorded state: a folder labelled under others is another run
    expert = dataclasses.asdict(WorldParams(scenario=config.train.scenario, rules=rules))
    wanted = {"config": values, "demos": demo_fingerprint(demo_set),
              "initial_checkpoint": None if initial is None else checkpoint_fingerprint(initial), "expert": expert}
    path = out / CONFIG_NAME
    if not path.is_file():
        write_json(path, wanted)
        return
    try:
        saved = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        raise ValueError(f"{path} is not readable JSON ({error}): delete the folder {out} (or this file) "
                         "to start the DAgger run again") from None
    saved.get("config", {}).pop("rounds", None)  # written by versions that kept K in the identity
    if isinstance(saved.get("config"), dict) and isinstance(saved["config"].get("train"), dict):
        # an option newer than the folder is missing from it: its rounds ran at the option's default
        defaults = json.loads(json.dumps(TrainConfig().to_dict()))
        for name, value in defaults.items():
            if name in values["train"]:
                saved["config"]["train"].setdefault(name, value)
    if _legacy_paths_match(saved, wanted):  # written by versions that kept the paths as typed
        saved.update(demos=wanted["demos"], initial_checkpoint=wanted["initial_checkpoint"])
        write_json(path, saved)
    if saved != wanted:
        raise OtherRunError(f"{out} holds another DAgger run ({describe_differences(saved, wanted)}): use "
                            "another --out, or the same options")


def _legacy_paths_match(saved: dict[str, Any], wanted: dict[str, Any]) -> bool:
    """Whether a ``dagger.json`` that names its demonstrations and initial checkpoint by path
    names the data this run has (then it is rewritten with their fingerprints)."""
    demos, initial = saved.get("demos"), saved.get("initial_checkpoint")
    if not (isinstance(demos, str) and Path(demos).is_dir()):
        return False
    try:
        same_demos = demo_fingerprint(load_demonstrations(demos)) == wanted["demos"]
        same_initial = (initial is None and wanted["initial_checkpoint"] is None) or (
            isinstance(initial, str) and Path(initial).is_file()
            and checkpoint_fingerprint(initial) == wanted["initial_checkpoint"])
    except (OSError, ValueError):
        return False
    return same_demos and same_initial


def _stored_path(path: str, out: Path) -> str:
    """A round's checkpoint as ``round.json`` keeps it: relative to the DAgger folder when it
    lies inside (a copied or moved folder then points into itself), else as given."""
    relative = folder_relative(path, out)
    return str(path) if relative is None else relative


def _resolved_path(path: str, out: Path) -> str:
    """The inverse of :func:`_stored_path`: a relative path is the DAgger folder's."""
    return str(out / path) if not Path(path).is_absolute() and (out / path).is_file() else path


def _check_initial(path: str, config: DaggerConfig, rules: str) -> None:
    """``ValueError`` unless the given round-0 policy is the model, J, H, scenario and rule set of ``config``."""
    run = load_run(path)
    t = config.train
    # the network as a run of this config builds it (train.model_config_of), field by field
    wanted = dataclasses.asdict(model_config_of(t, run.model_config.n_actions))
    found = dataclasses.asdict(run.model_config)
    wanted.update(J=t.n_neighbours, H=t.history, scenario=t.scenario, rules=rules)
    found.update(J=run.n_neighbours, H=run.history, scenario=run.spec.scenario, rules=run.spec.rules)
    wrong = [f"{k} {found[k]!r} (this DAgger run: {wanted[k]!r})" for k in wanted if found[k] != wanted[k]]
    if wrong:
        raise ValueError(f"--initial-checkpoint {path} is another model: {', '.join(wrong)}")


def _round_summary(round_index: int, beta_k: float, checkpoint: str, data: DemoSet | None, aggregate: DemoSet,
                   test: dict[str, Any] | None) -> dict[str, Any]:
    return {"round": round_index, "beta": beta_k, "checkpoint": checkpoint,
            "recorded_episodes": 0 if data is None else len(data), "aggregate_episodes": len(aggregate),
            "aggregate_samples": aggregate.n_samples,
            "test": None if test is None else {k: test[k] for k in ("map", "cross_entropy", "accuracy", "gap_to_expert")}}


def _folds(config: DaggerConfig, demo_set: DemoSet) -> tuple[DemoSet, DemoSet | None]:
    """(the demonstrations DAgger trains on, the held-out ones or ``None``)."""
    if config.fold is None:
        return demo_set, None
    folds = two_fold_split(demo_set, config.train.split_seed)
    return folds[config.fold], folds[1 - config.fold]


def _retrain(config: DaggerConfig, out: Path, k: int, aggregate: DemoSet, warm_start: str,
             held_out: DemoSet | None) -> tuple[str, dict[str, Any] | None]:
    """Round ``k``'s training on ``aggregate``; tested on ``held_out`` in the last round only (time)."""
    run = train(_round_config(config, out, k, config.round_epochs), aggregate, warm_start=warm_start)
    return run.checkpoint, _last_round_test(config, k, run.model, held_out)


def _last_round_test(config: DaggerConfig, k: int, model: Any, held_out: DemoSet | None) -> dict[str, Any] | None:
    """The held-out metrics of round ``k`` if it is the last one (``None`` otherwise: time)."""
    if held_out is None or k != config.rounds:
        return None
    t = config.train
    return evaluate(model, held_out, t.n_neighbours, t.history, batch_size=t.batch_size,
                    device=next(model.parameters()).device)


def _read_round(path: Path) -> dict[str, Any] | None:
    try:
        return json.loads(path.read_text()) if path.is_file() else None
    except json.JSONDecodeError:
        return None


def dagger(config: DaggerConfig, demos: str | os.PathLike[str], out_dir: str | os.PathLike[str],
           initial_checkpoint: str | os.PathLike[str] | None = None, data_dir: str | None = None,
           on_round: Any = None) -> list[dict[str, Any]]:
    """Run (or resume) ``config.rounds`` DAgger rounds in ``out_dir``; one summary per round, 0 .. K.

    Args:
        config: the rounds and their training.
        demos: the demonstration folder (round 0's data, aggregated into every round).
        out_dir: the DAgger folder.
        initial_checkpoint: round 0's policy (behaviour cloning, of the same model, J,
            H and scenario); unset: trained here for ``config.train.epochs`` epochs.
        data_dir: folder of the data-set layouts (for layout sources other than procedural).
        on_round: called with each round's summary as it finishes (or is reused).
    """
    resolve_device(config.rollout_device)  # before any round is trained: a clear error for CUDA without a GPU
    resolve_device(config.train.device)
    out = Path(out_dir)
    demo_set = load_demonstrations(demos, scenario=config.train.scenario)
    checkpoint = None if initial_checkpoint is None else str(initial_checkpoint)
    if checkpoint is not None:  # before the folder is made: a wrong file leaves nothing behind
        _check_initial(checkpoint, config, demo_set.rules)
    out.mkdir(parents=True, exist_ok=True)
    _check_folder(out, config, demo_set, checkpoint, demo_set.rules)
    summaries: list[dict[str, Any]] = []
    aggregate, held_out = _folds(config, demo_set)
    for k in range(config.rounds + 1):
        folder = out / f"round_{k:02d}"
        saved = _read_round(folder / ROUND_NAME)
        if saved is not None and isinstance(saved.get("checkpoint"), str):
            saved["checkpoint"] = _resolved_path(saved["checkpoint"], out)
        if k == 0 and checkpoint is not None:
            summary = {"round": 0, "beta": 1.0, "checkpoint": checkpoint, "recorded_episodes": 0,
                       "aggregate_episodes": len(demo_set), "aggregate_samples": demo_set.n_samples, "test": None}
        elif k == 0:
            run = train(_round_config(config, out, 0, config.train.epochs), demo_set, fold=config.fold)
            summary = _round_summary(0, 1.0, run.checkpoint, None, aggregate, run.test_metrics)
        else:
            data = record_round(config, demo_set, k, checkpoint, folder / "data", data_dir, config.train.progress)
            aggregate = DemoSet(aggregate.episodes + data.episodes, demo_set.config, demo_set.path)
            if saved is not None and Path(saved.get("checkpoint") or "").is_file():
                summary = saved
                if saved["test"] is not None and k < config.rounds:  # the last round of a shorter run
                    summary = {**saved, "test": None}  # a run of these rounds tests its last one only
                elif saved["test"] is None and k == config.rounds and held_out is not None:  # a longer run's round
                    test = _last_round_test(config, k, load_run(saved["checkpoint"]).model, held_out)
                    summary = _round_summary(k, saved["beta"], saved["checkpoint"], data, aggregate, test)
            else:
                trained, test = _retrain(config, out, k, aggregate, checkpoint, held_out)
                summary = _round_summary(k, beta(config, k), trained, data, aggregate, test)
        if k > 0 or initial_checkpoint is None:
            write_json(folder / ROUND_NAME, {**summary, "checkpoint": _stored_path(summary["checkpoint"], out)})
        checkpoint = summary["checkpoint"]
        summaries.append(summary)
        if on_round is not None:
            on_round(summary)
    return summaries


# --------------------------------------------------------------------------- command


def add_dagger(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "dagger", formatter_class=_cli.Formatter,
        help="DAgger on the expert: roll out, label with the expert, aggregate, retrain (resumable)",
        description="Behaviour cloning (or --initial-checkpoint), then K rounds: roll out the beta-mixture of "
        "the expert and the current policy on the training layouts, label every visited state with the "
        "expert's action probabilities, aggregate with the demonstrations and earlier rounds, retrain "
        "warm-started. Rerunning with the same --out resumes. Option defaults shown are the small preset's.",
    )
    parser.add_argument("--demos", required=True, help="demonstration folder (from `mgpi simulate`)")
    parser.add_argument("--out", required=True, help="DAgger folder (dagger.json, round_KK/)")
    parser.add_argument("--initial-checkpoint", default=None,
                        help="round 0's policy (a behaviour-cloning checkpoint); default: train it here")
    parser.add_argument("--data-dir", default=None, help="folder of the data sets (default: $SOCIAL_PARTY_DATA)")
    parser.add_argument("--seeds", type=_cli.distinct(_cli.csv_ints), default=None,
                        help="a seed sweep: one DAgger per training seed, in OUT/seedS, each an independent "
                        "task of the launcher (default: the one run of --seed, in OUT)")
    _cli.add_options(parser, DaggerConfig, DaggerConfig(), exclude=("train.out_dir",))
    add_launch_options(parser)
    _cli.add_json_option(parser)
    parser.set_defaults(func=run_dagger)


def _dagger_task(config: DaggerConfig, demos: str, out: str, initial: str | None,
                 data_dir: str | None) -> list[dict[str, Any]]:
    return dagger(config, demos, out, initial, data_dir)


def _seed_sweep(args: argparse.Namespace, config: DaggerConfig) -> dict[str, list[dict[str, Any]]]:
    """One DAgger per seed of ``args.seeds`` through the launcher; ``{seedS: summaries}``."""
    tasks = [
        Task(f"seed{seed}", _dagger_task,
             (dataclasses.replace(config, train=dataclasses.replace(config.train, seed=seed)), str(args.demos),
              str(Path(args.out) / f"seed{seed}"), args.initial_checkpoint, args.data_dir))
        for seed in args.seeds
    ]
    outcomes = run_tasks(tasks, launch_config(args), stderr_log)
    failures = {key: outcome.error for key, outcome in outcomes.items() if not outcome.ok}
    if failures:
        raise GridError("DAgger seeds", failures)
    return {key: outcome.value for key, outcome in outcomes.items()}


def run_dagger(args: argparse.Namespace) -> int:
    config = _cli.from_args(args, DaggerConfig())
    if args.initial_checkpoint is not None and not Path(args.initial_checkpoint).is_file():
        raise FileNotFoundError(f"no checkpoint file at {args.initial_checkpoint}")
    if args.seeds is None and (args.launcher != "local" or args.workers > 1):
        raise ValueError("the launcher spreads the seeds of --seeds (one DAgger each); one DAgger's rounds run "
                         "in order: give --seeds, or leave --launcher and --workers out")
    if args.seeds is not None and config.train.seed != DaggerConfig().train.seed:
        raise ValueError(f"--seed {config.train.seed} and --seeds: each DAgger of --seeds takes its seed from it; "
                         "give one of them")
    if args.seeds is not None:
        sweep = _seed_sweep(args, config)
        for key, summaries in sweep.items():
            print(f"{key}: {len(summaries) - 1} rounds, last {summaries[-1]['checkpoint']}")
        _cli.report_json(args, {"config": config.to_dict(), "seeds": sweep})
        return 0
    summaries = dagger(config, args.demos, args.out, args.initial_checkpoint, args.data_dir)
    for s in summaries:
        # only the last round is tested on the held-out fold: the others say so instead of "nan"
        test = f"test CE {s['test']['cross_entropy']:.4f}" if s["test"] else "not tested"
        print(f"round {s['round']}: beta {s['beta']:.3f}  {s['aggregate_episodes']} episodes  {test}  {s['checkpoint']}")
    _cli.report_json(args, {"config": config.to_dict(), "rounds": summaries})
    return 0


def round_checkpoints(summaries: Sequence[dict[str, Any]]) -> list[str]:
    """The checkpoint of every round, 0 .. K."""
    return [s["checkpoint"] for s in summaries]
