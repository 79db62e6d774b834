"""Closed-loop rollouts: the learned policy drives ``social_party_v0``, compared with the expert.

:func:`rollout` runs a policy (an :class:`~mgpi_agent.policy.MGpiPolicy`, any callable
``observations -> actions``, or the string ``"expert"``) for N episodes and returns
statistics of the conversation it produces; :func:`compare` runs a checkpoint's policy
and the scripted expert on the SAME layouts and env seeds (episode ``i``: layout
``layouts[i]``, ``reset(seed=episode_seed(seed, i))``) and measures how far apart the
two conversations are. ``mgpi rollout`` is its command.

Statistics (over all episodes; step 0, the layout's initial actions, is excluded from
the frequencies and included in runs):

- ``action_frequencies``: share of (step, agent) samples taking each action;
- ``one_talker_fraction``: among (step, group) pairs of groups with >= 2 participants
  (agents not MOVING, by ground-truth group), the share with exactly one talker
  (SPEAKING, STRONGLY/WEAKLY_ADDRESSING or RESPONDING); ``no_talker_fraction`` and
  ``many_talkers_fraction`` are the other two cases;
- ``one_talker_fraction_by_group_size``: the one-talker fraction of each group size
  (``{"2": ..., "3": ...}``, participants per group);
- ``mean_turn_length``: mean length (steps) of the SPEAKING runs that end in an
  addressing action (a turn handed over);
- ``mean_response_delay``: mean length (steps) of the addressing runs (consecutive
  STRONGLY/WEAKLY_ADDRESSING steps, i.e. addressing until the addressee responds);
- ``moves_per_episode`` / ``joins_per_episode``: runs of MOVING started, and changes of
  ground-truth group (a mover arriving), per episode (dynamic scenario);
- ``mean_expert_reward``: the env's ``reward="expert"``, the probability the expert gives
  to the action taken;
- ``transitions``: the ``(A, A)`` row-normalised matrix of ``action[t] -> action[t+1]``.

- ``turn_length_counts`` / ``response_delay_counts``: histograms of those runs' lengths
  (the last bin: :data:`LONGEST_BIN` steps or more);
- ``group_size_distribution``: per quarter of the episodes (:data:`TIME_BINS`), the share
  of (step, person) samples in a group of size 0 (moving), 1 (alone), 2, ...

Runs cut by the start or the end of an episode are left out. Distances of
:func:`stats_distance`: total variation of the action frequencies, of the turn-length and
response-delay histograms and of the group-size distributions (mean over the quarters),
and the mean row-wise total variation of the transition matrices over the actions both
visit. :func:`closed_loop` runs the expert and several policies over several seeds and
gives every statistic as mean and std (``mgpi rollout --policy NAME=CKPT --seeds ...``).
"""

from __future__ import annotations

import argparse
import os
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from tqdm.auto import tqdm

from mgpi_agent import _cli
from mgpi_agent.config import check_window
from mgpi_agent.demonstrations import episode_seed, layout_indices
from mgpi_agent.policy import MGpiPolicy, check_policy_actions
from mgpi_agent.recorder import record_episode
from mgpi_agent.run import load_run
from social_party_env._io import check_figure_path
from social_party_env.core.actions import SCENARIO_ACTIONS, TALKING_ACTIONS, Action
from social_party_env.core.observation import ObservationLayout
from social_party_env.core.params import WorldParams
from social_party_env.env import MAX_CYCLES

__all__ = ["EXPERT", "add_rollout", "closed_loop", "closed_loop_lines", "compare", "group_size_lines", "rollout", "stats_distance",
           "total_variation", "trajectory_stats"]

EXPERT = "expert"
#: The one-talker fraction of each group size: a table's extra rows, not a scalar statistic.
BY_GROUP_SIZE = "one_talker_fraction_by_group_size"
_TALKING = np.array([a in TALKING_ACTIONS for a in Action])
_ADDRESSING = np.isin(np.arange(len(Action)), (Action.STRONGLY_ADDRESSING, Action.WEAKLY_ADDRESSING))

Policy = Callable[[Mapping[str, Any]], Mapping[str, int]]


# --------------------------------------------------------------------------- statistics


def _runs(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Runs of True along axis 0 of ``mask (T, n)``: (agent, start, end exclusive)."""
    padded = np.zeros((mask.shape[0] + 2, mask.shape[1]), dtype=np.int8)
    padded[1:-1] = mask
    diff = np.diff(padded, axis=0)
    starts_t, starts_a = np.nonzero(diff == 1)
    ends_t, ends_a = np.nonzero(diff == -1)
    order_s = np.lexsort((starts_t, starts_a))
    order_e = np.lexsort((ends_t, ends_a))
    return starts_a[order_s], starts_t[order_s], ends_t[order_e]


def _episode_counts(actions: np.ndarray, group_ids: np.ndarray, n_actions: int) -> dict[str, Any]:
    """Raw counts of one episode: ``actions``/``group_ids`` are ``(T+1, n)``."""
    T1, n = actions.shape
    taken = actions[1:]
    freq = np.bincount(taken.reshape(-1), minlength=n_actions)[:n_actions].astype(np.int64)
    transitions = np.zeros((n_actions, n_actions), dtype=np.int64)
    np.add.at(transitions, (actions[:-1].reshape(-1), actions[1:].reshape(-1)), 1)

    # talkers per (step, group) among participants
    participant = taken != Action.MOVING
    talking = _TALKING[taken] & participant
    n_groups = int(group_ids.max()) + 1 if group_ids.size else 0
    size = np.zeros((T1 - 1, n_groups), dtype=np.int64)
    talkers = np.zeros((T1 - 1, n_groups), dtype=np.int64)
    rows = np.broadcast_to(np.arange(T1 - 1)[:, None], taken.shape)
    gids = group_ids[1:]
    np.add.at(size, (rows[participant], gids[participant]), 1)
    np.add.at(talkers, (rows[talking], gids[talking]), 1)
    scored = size >= 2

    def complete_runs(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        agent, start, end = _runs(mask)
        keep = (start > 0) & (end < T1)
        return agent[keep], start[keep], end[keep]

    agent, start, end = complete_runs(actions == Action.SPEAKING)
    handed = _ADDRESSING[actions[end, agent]] if agent.size else np.zeros(0, dtype=bool)
    turns = (end - start)[handed]
    _, a_start, a_end = complete_runs(_ADDRESSING[actions])
    moving = actions == Action.MOVING
    moves = int((moving[1:] & ~moving[:-1]).sum())
    # every participant's group size at every step (0: moving), for the group-size distribution
    member_size = np.where(participant, size[rows, gids], 0)
    joins = int((group_ids[1:] != group_ids[:-1]).sum())
    return {
        "freq": freq,
        "transitions": transitions,
        "group_steps": int(scored.sum()),
        "one_talker": int((scored & (talkers == 1)).sum()),
        "no_talker": int((scored & (talkers == 0)).sum()),
        "scored_sizes": size[scored],  # participants of each scored (step, group), and whether one talked
        "scored_one_talker": talkers[scored] == 1,
        "turns": turns.astype(np.int64),
        "response_delays": (a_end - a_start).astype(np.int64),
        "moves": moves,
        "joins": joins,
        "member_size": member_size,
    }


def _mean(values: np.ndarray) -> float | None:
    return float(values.mean()) if values.size else None


#: Run lengths of this many steps or more share the last bin of a length histogram.
LONGEST_BIN = 60
#: The group-size distribution is kept per this many equal parts of an episode (over time).
TIME_BINS = 4


def _histogram(lengths: np.ndarray) -> list[int]:
    """Counts of run lengths 0 .. LONGEST_BIN (the last bin: that long or longer)."""
    return np.bincount(np.minimum(lengths, LONGEST_BIN), minlength=LONGEST_BIN + 1).tolist()


def _group_size_distribution(member_sizes: Sequence[np.ndarray]) -> list[list[float]]:
    """Per time bin (``TIME_BINS`` equal parts of the episodes), the share of (step, person)
    samples in a group of size s = 0 (moving), 1 (alone), 2, ..."""
    largest = max(int(m.max()) if m.size else 0 for m in member_sizes)
    out = np.zeros((TIME_BINS, largest + 1))
    for sizes in member_sizes:
        for part, chunk in enumerate(np.array_split(sizes, TIME_BINS, axis=0)):
            out[part] += np.bincount(chunk.reshape(-1), minlength=largest + 1)
    return (out / np.maximum(out.sum(axis=1, keepdims=True), 1)).tolist()


def _one_talker_by_group_size(counts: Sequence[Mapping[str, Any]]) -> dict[str, float]:
    """``{size: one-talker fraction}`` over the (step, group) pairs of groups of that many
    participants (the sizes that occur; keys are strings, for JSON)."""
    sizes = np.concatenate([c["scored_sizes"] for c in counts])
    one = np.concatenate([c["scored_one_talker"] for c in counts])
    steps, ones = np.bincount(sizes), np.bincount(sizes[one], minlength=sizes.max(initial=0) + 1)
    return {str(size): float(ones[size] / steps[size]) for size in np.flatnonzero(steps).tolist()}


def total_variation(p: Sequence[float], q: Sequence[float]) -> float | None:
    """TV between two histograms or distributions (normalised here; zero-padded to one length)."""
    a, b = np.asarray(p, dtype=float), np.asarray(q, dtype=float)
    n = max(a.size, b.size)
    a, b = np.pad(a, (0, n - a.size)), np.pad(b, (0, n - b.size))
    if a.sum() == 0 or b.sum() == 0:
        return None
    return 0.5 * float(np.abs(a / a.sum() - b / b.sum()).sum())


def trajectory_stats(
    episodes: Sequence[Mapping[str, np.ndarray]], n_actions: int, rewards: Sequence[float] | None = None
) -> dict[str, Any]:
    """Statistics of recorded episodes, each with ``actions`` and ``group_ids`` of shape ``(T+1, n)``.

    ``rewards``: per episode, the mean expert reward (optional).
    """
    if not episodes:
        raise ValueError("trajectory_stats needs at least one episode")
    counts = [_episode_counts(np.asarray(e["actions"], np.int64), np.asarray(e["group_ids"], np.int64), n_actions)
              for e in episodes]
    freq = np.sum([c["freq"] for c in counts], axis=0)
    transitions = np.sum([c["transitions"] for c in counts], axis=0)
    row_sums = transitions.sum(axis=1, keepdims=True)
    group_steps = sum(c["group_steps"] for c in counts)
    one = sum(c["one_talker"] for c in counts)
    none = sum(c["no_talker"] for c in counts)
    turns = np.concatenate([c["turns"] for c in counts])
    delays = np.concatenate([c["response_delays"] for c in counts])
    names = [a.name.lower() for a in SCENARIO_ACTIONS["dynamic"][:n_actions]]
    by_size = _one_talker_by_group_size(counts)
    sizes = _group_size_distribution([c["member_size"] for c in counts])
    stats: dict[str, Any] = {
        "episodes": len(episodes),
        "samples": int(freq.sum()),
        "action_names": names,
        "action_counts": freq.tolist(),
        "action_frequencies": (freq / max(int(freq.sum()), 1)).tolist(),
        "group_steps": group_steps,
        "one_talker_fraction": one / group_steps if group_steps else None,
        "no_talker_fraction": none / group_steps if group_steps else None,
        "many_talkers_fraction": (group_steps - one - none) / group_steps if group_steps else None,
        "several_talkers_fraction": (group_steps - one - none) / group_steps if group_steps else None,
        BY_GROUP_SIZE: by_size,
        "turns": int(turns.size),
        "mean_turn_length": _mean(turns),
        "turn_length_counts": _histogram(turns),
        "addressing_runs": int(delays.size),
        "mean_response_delay": _mean(delays),
        "response_delay_counts": _histogram(delays),
        "group_size_distribution": sizes,
        "moves_per_episode": float(np.mean([c["moves"] for c in counts])),
        "joins_per_episode": float(np.mean([c["joins"] for c in counts])),
        "transition_counts": transitions.tolist(),
        "transitions": np.where(row_sums > 0, transitions / np.maximum(row_sums, 1), 0.0).tolist(),
    }
    if rewards is not None:
        stats["mean_expert_reward"] = float(np.mean(rewards))
    return stats


def stats_distance(a: Mapping[str, Any], b: Mapping[str, Any]) -> dict[str, Any]:
    """Total variation between two stats' action frequencies, turn-length and response-delay
    histograms, group-size distributions (mean over the time bins), and the mean row-wise
    TV of their transition matrices (over the actions both ever leave)."""
    p, q = np.asarray(a["action_frequencies"]), np.asarray(b["action_frequencies"])
    if p.shape != q.shape:
        raise ValueError(f"stats of different action sets: {p.size} vs {q.size} actions")
    tv = 0.5 * float(np.abs(p - q).sum())
    ta, tb = np.asarray(a["transitions"]), np.asarray(b["transitions"])
    both = (np.asarray(a["transition_counts"]).sum(axis=1) > 0) & (np.asarray(b["transition_counts"]).sum(axis=1) > 0)
    rows = 0.5 * np.abs(ta - tb).sum(axis=1)
    sizes = [total_variation(x, y) for x, y in zip(a["group_size_distribution"], b["group_size_distribution"])]
    sizes = [v for v in sizes if v is not None]
    return {
        "action_tv": tv,
        "turn_length_tv": total_variation(a["turn_length_counts"], b["turn_length_counts"]),
        "response_delay_tv": total_variation(a["response_delay_counts"], b["response_delay_counts"]),
        "group_size_tv": float(np.mean(sizes)) if sizes else None,
        "transition_tv": float(rows[both].mean()) if both.any() else None,
        "transition_tv_per_action": [float(r) if k else None for r, k in zip(rows, both)],
        "transition_rows_compared": int(both.sum()),
    }


# --------------------------------------------------------------------------- rollouts


#: ``env_kwargs`` a rollout reads (those of ``social_party_v0.parallel_env`` that shape an episode).
ROLLOUT_KWARGS = ("scenario", "rules", "layouts", "data_dir", "max_cycles", "n_neighbours", "history", "params")


@dataclass(frozen=True)
class _Setup:
    """What every episode of a rollout shares."""

    params: WorldParams
    layout_source: Any
    steps: int
    observation: ObservationLayout | None


def _setup(env_kwargs: Mapping[str, Any], policy: Any) -> _Setup:
    """The scenario, layouts and steps of ``env_kwargs`` (the env's names and defaults); J and H
    are the policy's unless ``env_kwargs`` gives them."""
    from social_party_env.env import checked_layout_source

    kwargs = {k: v for k, v in env_kwargs.items() if k not in ("reward", "observation_format", "render_mode")}
    unknown = sorted(set(kwargs) - set(ROLLOUT_KWARGS))
    if unknown:
        raise ValueError(f"unknown env_kwargs {unknown} for a rollout; known: {list(ROLLOUT_KWARGS)}")
    scenario = kwargs.get("scenario", "static")
    # the world a learned policy acts in follows the rule set it imitated (its run's spec)
    rules = kwargs.get("rules", getattr(policy, "rules", None) or "paper")
    params = kwargs.get("params") or WorldParams(scenario=scenario, rules=rules)
    steps = kwargs.get("max_cycles", 600)
    if isinstance(steps, bool) or not isinstance(steps, int) or not 1 <= steps <= 10**7:
        raise ValueError(f"max_cycles must be an integer in [1, 10000000], got {steps!r}")
    observation = None
    if policy is not None:
        layout = getattr(policy, "layout", None)
        J = kwargs.get("n_neighbours", getattr(layout, "n_neighbours", None))
        H = kwargs.get("history", getattr(layout, "history", None))
        if J is None or H is None:
            raise ValueError("a policy without a .layout needs n_neighbours (J) and history (H) in env_kwargs")
        check_window(J, H)
        observation = ObservationLayout(J, H, params.n_actions)
        if hasattr(policy, "n_actions"):
            check_policy_actions(int(policy.n_actions), params.n_actions, params.scenario)
    source = checked_layout_source(kwargs.get("layouts", "procedural"), data_dir=kwargs.get("data_dir"))
    return _Setup(params, source, steps, observation)


def episode_layouts(n_layouts: int, episodes: int, layouts: Sequence[int] | None = None) -> list[int]:
    """Layout index of each episode: ``layouts`` as given, else evenly spaced over the ``n_layouts``."""
    if layouts is not None:
        chosen = [int(k) for k in layouts]
        if len(chosen) != episodes:
            raise ValueError(f"{episodes} episodes but {len(chosen)} layouts given")
        bad = [k for k in chosen if not 0 <= k < n_layouts]
        if bad:
            raise ValueError(f"layout indices {bad} out of range 0 .. {n_layouts - 1}")
        return chosen
    count = min(episodes, n_layouts)
    return [layout_indices(n_layouts, count)[i % count] for i in range(episodes)]


class _Video:
    """Frames of one episode's first ``steps`` steps."""

    def __init__(self, scenario: str, layout: Any, size_px: int, steps: int) -> None:
        from social_party_env import rendering

        self.renderer = rendering.FrameRenderer(scenario=scenario, size_px=size_px)
        self.bounds = rendering.episode_bounds([layout.positions], margin_m=1.5)
        self.steps = steps
        self.frames: list[np.ndarray] = []

    def __call__(self, world: Any) -> None:
        if world.t <= self.steps:
            self.frames.append(self.renderer.render(world, bounds=self.bounds))


def rollout(
    policy_or_expert: Policy | str,
    env_kwargs: Mapping[str, Any] | None = None,
    episodes: int = 2,
    seed: int = 0,
    *,
    layouts: Sequence[int] | None = None,
    video_episode: int | None = None,
    video_steps: int = 150,
    frame_size_px: int = 640,
    progress: bool = False,
    label: str = "",
) -> dict[str, Any]:
    """Run ``policy_or_expert`` for ``episodes`` episodes of ``max_cycles`` steps.

    Episodes are recorded by :func:`mgpi_agent.recorder.record_episode`, which runs what
    ``social_party_v0`` runs (same seeds, same observations, same expert reward).

    Args:
        policy_or_expert: ``"expert"`` (act as ``infos[a]["expert_action"]``), or a callable
            ``observations -> {agent: action}`` on the env's flat observations; if it has
            ``reset(seed)`` it is called at each episode with the episode's seed.
        env_kwargs: ``social_party_v0.parallel_env`` arguments (:data:`ROLLOUT_KWARGS`;
            ``max_cycles`` = steps per episode; J and H default to the policy's).
        episodes: number of episodes.
        seed: root seed; episode ``i`` resets with ``episode_seed(seed, i)``.
        layouts: layout index per episode (default evenly spaced over the source).
        video_episode: record frames of this episode (its first ``video_steps`` steps).
        frame_size_px: side of a recorded frame.

    Returns:
        :func:`trajectory_stats` plus ``layouts``, ``seeds``, ``seconds``,
        ``scenario`` and, with ``video_episode``, ``frames`` (a list of RGB arrays).
    """
    is_expert = isinstance(policy_or_expert, str)
    if is_expert and policy_or_expert != EXPERT:
        raise ValueError(f"policy_or_expert must be a callable or {EXPERT!r}, got {policy_or_expert!r}")
    policy = None if is_expert else policy_or_expert
    setup = _setup(env_kwargs or {}, policy)
    chosen = episode_layouts(len(setup.layout_source), episodes, layouts)
    seeds = [episode_seed(seed, i) for i in range(episodes)]
    recorded, rewards, frames = [], [], []
    started = time.perf_counter()
    bar = tqdm(total=episodes * setup.steps, desc=f"rollout {label}".strip(), unit="step",
               leave=False, disable=not progress)
    for i, (index, episode_seed_i) in enumerate(zip(chosen, seeds)):
        if policy is not None and hasattr(policy, "reset"):
            policy.reset(episode_seed_i % (2**63))
        layout = setup.layout_source[index]
        video = _Video(setup.params.scenario, layout, frame_size_px, video_steps) if video_episode == i else None
        recording = record_episode(layout, setup.params, episode_seed_i, setup.steps, policy,
                                   setup.observation, on_step=video)
        recorded.append({"actions": recording.actions, "group_ids": recording.group_ids})
        # summed step by step as the env's rewards would be
        reward_sum = sum(float(sum(row.tolist())) for row in recording.rewards)
        rewards.append(reward_sum / max(recording.rewards.size, 1))
        frames += video.frames if video is not None else []
        bar.update(setup.steps)
    bar.close()
    stats = trajectory_stats(recorded, setup.params.n_actions, rewards)
    stats.update({
        "scenario": setup.params.scenario,
        "steps_per_episode": setup.steps,
        "layouts": chosen,
        "seeds": [str(s) for s in seeds],
        "seconds": time.perf_counter() - started,
    })
    if video_episode is not None:
        stats["frames"] = frames
    return stats


def compare(
    checkpoint: str | os.PathLike[str] | Any,
    env_kwargs: Mapping[str, Any] | None = None,
    episodes: int = 2,
    seed: int = 0,
    *,
    layouts: Sequence[int] | None = None,
    sample: bool = True,
    temperature: float = 1.0,
    device: str = "cpu",
    video: str | os.PathLike[str] | None = None,
    video_steps: int = 150,
    fps: int = 10,
    progress: bool = False,
) -> dict[str, Any]:
    """The learned policy of ``checkpoint`` (a path, or an :class:`MGpiPolicy`) vs the expert.

    Both run the same layouts and env seeds. ``env_kwargs`` default to the run's
    scenario, J and H (:func:`~mgpi_agent.run.load_run`). With ``video`` the first
    ``video_steps`` steps of episode 0 are written side by side (expert left, learned
    right) as a GIF. ``temperature``: the learned policy samples from
    ``softmax(logits / temperature)`` (:class:`MGpiPolicy`; a path's policy only: an
    :class:`MGpiPolicy` given keeps its own ``sample``, ``temperature`` and device). Both
    sides run under the rule set the policy imitated (its run's), unless ``env_kwargs``
    names another, which is an error.

    Returns:
        ``{"learned": stats, "expert": stats, "distance": stats_distance, "video": path}``.
    """
    kwargs = dict(env_kwargs or {})
    if video is not None:
        from social_party_env.video import check_video_path

        check_video_path(video)  # before the rollouts, not after them
    if isinstance(checkpoint, MGpiPolicy):
        policy, source = checkpoint, "policy"
        if policy.scenario is None and "scenario" not in kwargs:
            raise ValueError("this MGpiPolicy carries no scenario (built from a bare model): "
                             "give env_kwargs['scenario']")
        kwargs.setdefault("scenario", policy.scenario)
    else:
        run = load_run(checkpoint, map_location=device)
        kwargs.setdefault("scenario", run.spec.scenario)
        if kwargs["scenario"] != run.spec.scenario:
            raise ValueError(f"{checkpoint} imitated the {run.spec.scenario} scenario, not {kwargs['scenario']}: "
                             "roll it out in its own scenario (leave --scenario out)")
        layout = ObservationLayout(kwargs.get("n_neighbours", run.n_neighbours), kwargs.get("history", run.history),
                                   run.model_config.n_actions)
        policy = MGpiPolicy(run.model, layout, device=device, sample=sample, seed=seed, scenario=run.spec.scenario,
                            temperature=temperature)
        policy.rules = run.spec.rules
        source = str(checkpoint)
    kwargs = _with_policies_rules(kwargs, {"learned": policy})  # the world the policy imitated, both sides
    kwargs.setdefault("n_neighbours", policy.layout.n_neighbours)
    kwargs.setdefault("history", policy.layout.history)
    video_episode = 0 if video is not None else None
    common = {"episodes": episodes, "seed": seed, "layouts": layouts, "video_episode": video_episode,
              "video_steps": video_steps, "progress": progress}
    expert = rollout(EXPERT, kwargs, label="expert", **common)
    learned = rollout(policy, kwargs, label="learned", **common)
    result: dict[str, Any] = {
        "checkpoint": source,
        "env_kwargs": {k: v for k, v in kwargs.items() if isinstance(v, (str, int, float, bool))},
        "sample": policy.sample,  # the policy's own (an MGpiPolicy given keeps its settings)
        "temperature": policy.temperature if policy.sample else None,
        "expert": expert,
        "learned": learned,
        "distance": stats_distance(expert, learned),
        "video": None,
    }
    if video is not None:
        from social_party_env.rendering import save_video, side_by_side

        frames = side_by_side(expert.pop("frames"), learned.pop("frames"), labels=("expert", "learned (MGpi)"))
        result["video"] = str(save_video(frames, video, fps=fps))
    return result


def summary_lines(result: Mapping[str, Any]) -> list[str]:
    """A short plain-text table of :func:`compare`'s result."""
    e, m, d = result["expert"], result["learned"], result["distance"]

    def fmt(value: Any, spec: str = ".3f") -> str:
        return "-" if value is None else format(value, spec)

    rows = [
        ("mean expert reward", "mean_expert_reward"),
        ("one-talker fraction", "one_talker_fraction"),
        ("no-talker fraction", "no_talker_fraction"),
        ("mean turn length (steps)", "mean_turn_length"),
        ("mean response delay (steps)", "mean_response_delay"),
        ("moves per episode", "moves_per_episode"),
        ("joins per episode", "joins_per_episode"),
    ]
    lines = [f"{'':30s} {'expert':>9s} {'learned':>9s}"]
    lines += [f"{name:30s} {fmt(e.get(key)):>9s} {fmt(m.get(key)):>9s}" for name, key in rows]
    sizes = sorted({*e.get(BY_GROUP_SIZE, {}), *m.get(BY_GROUP_SIZE, {})}, key=int)
    lines += [f"{'  one talker, groups of ' + size:30s} {fmt(e.get(BY_GROUP_SIZE, {}).get(size)):>9s} "
              f"{fmt(m.get(BY_GROUP_SIZE, {}).get(size)):>9s}" for size in sizes]
    for k, name in enumerate(e["action_names"]):
        lines.append(f"{'freq ' + name:30s} {e['action_frequencies'][k]:9.3f} {m['action_frequencies'][k]:9.3f}")
    lines.append(f"TV(action frequencies) {d['action_tv']:.4f}   mean row TV(transitions) {fmt(d['transition_tv'], '.4f')}")
    return lines


def json_ready(result: Mapping[str, Any]) -> dict[str, Any]:
    """``result`` without frames (JSON-able)."""
    out: dict[str, Any] = {}
    for key, value in result.items():
        if isinstance(value, Mapping):
            out[key] = {k: v for k, v in value.items() if k != "frames"}
        else:
            out[key] = value
    return out


# --------------------------------------------------------------------------- several seeds

#: The rows of a closed-loop table: (name, key in the stats, or in the distance to the expert).
TABLE_ROWS = (
    ("one-talker fraction", "one_talker_fraction", "stats"),
    ("several-talkers fraction", "several_talkers_fraction", "stats"),
    ("no-talker fraction", "no_talker_fraction", "stats"),
    ("action-frequency TV", "action_tv", "distance"),
    ("transition-matrix TV", "transition_tv", "distance"),
    ("turn-length TV", "turn_length_tv", "distance"),
    ("response-delay TV", "response_delay_tv", "distance"),
    ("group-size TV (over time)", "group_size_tv", "distance"),
    ("mean turn length (steps)", "mean_turn_length", "stats"),
    ("mean response delay (steps)", "mean_response_delay", "stats"),
    ("moves per episode", "moves_per_episode", "stats"),
    ("joins per episode", "joins_per_episode", "stats"),
    ("mean expert reward", "mean_expert_reward", "stats"),
)
#: The names a table uses for the distances (``action_tv`` is ``action_frequency_tv`` there).
_TABLE_KEY = {"action_tv": "action_frequency_tv"}
#: The expert's own row is a second, independent expert run (its sampling noise) against the reference.
EXPERT_REPEAT_OFFSET = 1_000_003


def _table_row(stats: Mapping[str, Any], distance: Mapping[str, Any]) -> dict[str, float | None]:
    source = {"stats": stats, "distance": distance}
    return {_TABLE_KEY.get(key, key): source[where].get(key) for _, key, where in TABLE_ROWS}


def _mean_std(rows: Sequence[Mapping[str, float | None]]) -> tuple[dict[str, float | None], dict[str, float | None]]:
    mean: dict[str, float | None] = {}
    std: dict[str, float | None] = {}
    for key in rows[0]:
        values = np.array([r[key] for r in rows if r[key] is not None], dtype=float)
        mean[key] = float(values.mean()) if values.size else None
        std[key] = float(values.std()) if values.size else None
    return mean, std


def closed_loop(
    policies: Mapping[str, Any],
    env_kwargs: Mapping[str, Any],
    episodes: int = 2,
    seeds: Sequence[int] = (0, 1, 2),
    *,
    layouts: Sequence[int] | None = None,
    device: str = "cpu",
    progress: bool = False,
    temperature: float = 1.0,
) -> dict[str, Any]:
    """The expert and each policy side by side, every statistic as mean and std over ``seeds``.

    For each seed the expert's reference run (episodes ``episode_seed(seed, i)`` on
    ``layouts``) is what every distance is taken against; each policy (a checkpoint path
    or an :class:`MGpiPolicy`, sampling) runs the same layouts and env seeds; the
    ``expert`` row is the expert run again with other seeds (``seed +``
    :data:`EXPERT_REPEAT_OFFSET`), so its distances are the expert's own sampling noise.
    ``temperature``: the checkpoints' policies sample from ``softmax(logits / temperature)``.

    Returns:
        ``{"seeds", "episodes", "layouts", "policies": {name: {statistic: mean, ...,
        "std": {statistic: std}, "per_seed": [...]}}}``, ``expert`` first.
    """
    if not seeds:
        raise ValueError("closed_loop needs at least one seed")
    loaded = {name: p if not isinstance(p, (str, os.PathLike)) else
              MGpiPolicy.from_checkpoint(p, device=device, sample=True, temperature=temperature)
              for name, p in policies.items()}
    env_kwargs = _with_policies_rules(env_kwargs, loaded)
    env_kwargs = _with_policies_scenario(env_kwargs, loaded)  # checked before the expert's rollouts
    rows: dict[str, list[dict[str, Any]]] = {"expert": [], **{name: [] for name in loaded}}
    by_size: dict[str, list[dict[str, float]]] = {name: [] for name in rows}
    common = {"episodes": episodes, "layouts": layouts, "progress": progress}
    chosen: list[int] = []
    for seed in seeds:
        reference = rollout(EXPERT, env_kwargs, seed=seed, label=f"expert seed {seed}", **common)
        chosen = reference["layouts"]
        again = rollout(EXPERT, env_kwargs, seed=seed + EXPERT_REPEAT_OFFSET, label=f"expert again, seed {seed}",
                        **common)
        rows["expert"].append(_table_row(again, stats_distance(reference, again)))
        by_size["expert"].append(again[BY_GROUP_SIZE])
        for name, policy in loaded.items():
            stats = rollout(policy, env_kwargs, seed=seed, label=f"{name} seed {seed}", **common)
            rows[name].append(_table_row(stats, stats_distance(reference, stats)))
            by_size[name].append(stats[BY_GROUP_SIZE])
    out: dict[str, Any] = {"seeds": [int(s) for s in seeds], "episodes": episodes, "layouts": chosen,
                           "temperature": float(temperature), "policies": {}}
    for name, per_seed in rows.items():
        mean, std = _mean_std(per_seed)
        size_mean, size_std = _mean_std_by_size(by_size[name])
        out["policies"][name] = {**mean, BY_GROUP_SIZE: size_mean, "std": {**std, BY_GROUP_SIZE: size_std},
                                 "per_seed": per_seed}
    return out


def _mean_std_by_size(per_seed: Sequence[Mapping[str, float]]) -> tuple[dict[str, float], dict[str, float]]:
    """Mean and std over the seeds of each group size's one-talker fraction (the seeds where it
    occurs; the std is ``None`` for a size only one seed has)."""
    sizes = sorted({size for row in per_seed for size in row}, key=int)
    values = {size: np.array([row[size] for row in per_seed if size in row]) for size in sizes}
    return ({size: float(v.mean()) for size, v in values.items()},
            {size: float(v.std()) if v.size > 1 else None for size, v in values.items()})  # one seed: no spread


def _with_policies_scenario(env_kwargs: Mapping[str, Any], policies: Mapping[str, Any]) -> dict[str, Any]:
    """``env_kwargs`` with the scenario the policies imitated (when it names none); ``ValueError``
    naming the policies of another scenario than the table's."""
    kwargs = dict(env_kwargs)
    imitated = {name: s for name, p in policies.items() if (s := getattr(p, "scenario", None))}
    if "scenario" not in kwargs and len(set(imitated.values())) == 1:
        kwargs["scenario"] = next(iter(imitated.values()))
    scenario = kwargs.get("scenario", "static")
    other = {name: s for name, s in imitated.items() if s != scenario}
    if other:
        listed = ", ".join(f"--policy {name}: {s}" for name, s in other.items())
        raise ValueError(f"policies of another scenario than the table's {scenario!r} ({listed}): a table compares "
                         "policies of one scenario")
    return kwargs


def _with_policies_rules(env_kwargs: Mapping[str, Any], policies: Mapping[str, Any]) -> dict[str, Any]:
    """``env_kwargs`` with the rule set the policies imitated, so that the expert's reference
    runs under the rules each policy acts in (a policy's world follows its run's rules);
    ``ValueError`` for policies of different rule sets, or ones other than ``env_kwargs``'s."""
    kwargs = dict(env_kwargs)
    imitated = {name: rules for name, p in policies.items() if (rules := getattr(p, "rules", None))}
    found = sorted(set(imitated.values()))
    given = kwargs.get("rules") or (kwargs["params"].rules if kwargs.get("params") is not None else None)
    if len(found) > 1 or (found and given is not None and found != [given]):
        listed = ", ".join(f"{name}: {rules}" for name, rules in imitated.items())
        raise ValueError(f"closed-loop policies imitated different rule sets ({listed}"
                         f"{'' if given is None else f'; env: {given}'}): compare policies of one rule set")
    if found and given is None:
        kwargs["rules"] = found[0]
    return kwargs


def closed_loop_lines(result: Mapping[str, Any]) -> list[str]:
    """A Markdown table of :func:`closed_loop`'s result: mean +/- std over its seeds."""
    names = list(result["policies"])
    lines = ["| statistic | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]
    for label, key, _ in TABLE_ROWS:
        key = _TABLE_KEY.get(key, key)
        cells = []
        for name in names:
            row = result["policies"][name]
            mean, std = row.get(key), row["std"].get(key)
            cells.append("–" if mean is None else f"{mean:.3f} ± {std:.3f}")
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return lines + group_size_lines(result["policies"])


def group_size_lines(rows: Mapping[str, Mapping[str, Any]]) -> list[str]:
    """Markdown rows of the one-talker fraction of each group size, one cell (mean +/- std
    over the seeds) per row of ``rows`` (name -> a :func:`closed_loop` policy row); none for
    rows without it (a report of an older version)."""
    sizes = sorted({size for row in rows.values() for size in row.get(BY_GROUP_SIZE, {})}, key=int)

    def cell(row: Mapping[str, Any], size: str) -> str:
        mean = row.get(BY_GROUP_SIZE, {}).get(size)
        std = row["std"].get(BY_GROUP_SIZE, {}).get(size)
        if mean is None:
            return "–"
        return f"{mean:.3f} (one seed)" if std is None else f"{mean:.3f} ± {std:.3f}"

    return [f"| one-talker fraction, groups of {size} | " + " | ".join(cell(row, size) for row in rows.values()) + " |"
            for size in sizes]


#: The statistics a figure of :func:`save_table_figure` draws.
FIGURE_KEYS = ("one_talker_fraction", "several_talkers_fraction", "no_talker_fraction", "action_frequency_tv",
               "transition_tv", "turn_length_tv")


def save_table_figure(result: Mapping[str, Any], path: str | os.PathLike[str], title: str = "") -> Path:
    """A figure (``.png``, ``.pdf`` or ``.svg``) of :func:`closed_loop`'s statistics against its policies in order (e.g. DAgger
    rounds 0 .. K), mean +/- std over the seeds, with the expert's mean and std as a band."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from social_party_env._io import save_figure

    names = [n for n in result["policies"] if n != EXPERT]
    expert = result["policies"][EXPERT]
    figure, axes = plt.subplots(2, 3, figsize=(11, 6), constrained_layout=True)
    x = np.arange(len(names))
    for axis, key in zip(axes.ravel(), FIGURE_KEYS):
        rows = [result["policies"][n] for n in names]
        mean = np.array([np.nan if r.get(key) is None else r[key] for r in rows], dtype=float)
        std = np.array([np.nan if r["std"].get(key) is None else r["std"][key] for r in rows], dtype=float)
        axis.errorbar(x, mean, yerr=std, marker="o", capsize=3, label="learned")
        if expert.get(key) is not None:
            e, es = expert[key], expert["std"][key]
            axis.axhspan(e - es, e + es, color="tab:green", alpha=0.2)
            axis.axhline(e, color="tab:green", linestyle="--", label="expert")
        axis.set_title(key.replace("_", " "))
        axis.set_xticks(x, names, rotation=30)
        axis.set_ylim(bottom=0)
    axes[0, 0].legend()
    if title:
        figure.suptitle(title)
    try:
        return save_figure(figure, path, dpi=90, what="--figure")
    finally:
        plt.close(figure)


# --------------------------------------------------------------------------- command


def add_rollout(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "rollout", formatter_class=_cli.Formatter,
        help="closed-loop rollouts of a checkpoint vs the expert (stats, side-by-side GIF)",
        description="Run the checkpoint's policy decentrally in social_party_v0 for N episodes and the "
        "scripted expert on the same layouts and seeds; print conversation statistics of both and "
        "their distances (total variation of action frequencies, mean row-wise TV of transitions).",
    )
    parser.add_argument("--checkpoint", default=None, help="checkpoint.pt of a training run (one policy vs the expert)")
    parser.add_argument("--policy", action="append", default=[], metavar="NAME=CHECKPOINT",
                        help="a policy of the side-by-side table (repeat: --policy bc=A.pt --policy dagger=B.pt); "
                        "with --seeds every statistic is mean +/- std over the seeds")
    parser.add_argument("--seeds", type=_cli.distinct(_cli.csv_ints), default=None,
                        help="root seeds of the side-by-side table (default: --seed alone)")
    parser.add_argument("--figure", default=None, metavar="FIGURE",
                        help="with --policy: draw the statistics against the policies in order (e.g. DAgger rounds) "
                        "into this .png, .pdf or .svg")
    parser.add_argument("--layout-indices", type=_cli.csv_ints, default=None,
                        help="layout index of each episode, e.g. held-out layouts (default: evenly spaced)")
    parser.add_argument("--episodes", type=int, default=None,
                        help="episodes of each policy (default: one per --layout-indices, else 2); more than the "
                        "layouts given take them in turn")
    parser.add_argument("--steps", type=int, default=600, help="steps per episode (max_cycles)")
    parser.add_argument("--scenario", choices=("static", "dynamic"), default=None,
                        help="env scenario (default: the checkpoint's)")
    parser.add_argument("--layouts", default="procedural", help="layout source of the env")
    parser.add_argument("--data-dir", default=None, help="folder of the data sets (default: $SOCIAL_PARTY_DATA)")
    parser.add_argument("-J", "--neighbours", type=int, default=None, help="J (default: the training J)")
    parser.add_argument("-H", "--history", type=int, default=None, help="H (default: the training H)")
    parser.add_argument("--seed", type=int, default=0, help="root seed of the episodes and of sampling")
    parser.add_argument("--greedy", action="store_true", help="arg-max actions instead of sampling (--checkpoint)")
    parser.add_argument("--temperature", type=float, default=1.0,
                        help="sample from softmax(logits / T): below 1 sharper, toward --greedy (docs/closed_loop.md)")
    parser.add_argument("--device", default="cpu", help="torch device of the policy")
    parser.add_argument("--video", default=None,
                        help="with --checkpoint: write expert | learned side by side (episode 0) to this .gif")
    parser.add_argument("--video-steps", type=int, default=None, help="steps of the video (default 150)")
    parser.add_argument("--fps", type=int, default=None, help="frames per second of the video (default 10)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")
    _cli.add_json_option(parser)
    parser.set_defaults(func=run_rollout)


def _named_policies(values: Sequence[str]) -> dict[str, str]:
    policies: dict[str, str] = {}
    for value in values:
        name, sep, path = value.partition("=")
        if not sep or not name or not path:
            raise ValueError(f"--policy {value!r}: expected NAME=CHECKPOINT (e.g. bc=runs/mgpi/checkpoint.pt)")
        if name == EXPERT or name in policies:
            raise ValueError(f"--policy {value!r}: the name {name!r} is taken (the expert, or given twice)")
        if not Path(path).is_file():
            raise FileNotFoundError(f"--policy {name}: no checkpoint file at {path}")
        policies[name] = path
    return policies


def _run_table(args: argparse.Namespace, kwargs: dict[str, Any]) -> int:
    policies = _named_policies(args.policy)
    first = load_run(next(iter(policies.values())))
    kwargs.setdefault("scenario", first.spec.scenario)
    seeds = args.seeds if args.seeds else (args.seed,)
    layouts = _layouts_in_turn(args)
    result = closed_loop(policies, kwargs, episodes=args.episodes, seeds=seeds, layouts=layouts,
                         device=args.device, progress=not args.no_progress, temperature=args.temperature)
    _cli.report_json(args, result)  # first: a closed pipe (`| head`) must not lose the file
    print(f"{args.episodes} episode(s) of {args.steps} steps per seed, seeds {list(seeds)}, layouts "
          f"{result['layouts']} ({kwargs['scenario']}); TVs against the expert's run of the same seed")
    print("\n".join(closed_loop_lines(result)))
    if args.figure:
        title = f"{kwargs['scenario']} scenario, seeds {list(seeds)}"
        print(f"figure: {save_table_figure(result, args.figure, title)}")
    return 0


def _layouts_in_turn(args: argparse.Namespace) -> list[int] | None:
    """Each episode's layout: ``--layout-indices`` in turn (``args.episodes`` already checked)."""
    layouts = args.layout_indices
    return None if layouts is None else [layouts[i % len(layouts)] for i in range(args.episodes)]


#: Options that only one mode reads: given in the other, they are refused rather than ignored.
_TABLE_ONLY = {"seeds": "--seeds", "figure": "--figure"}
_CHECKPOINT_ONLY = {"greedy": "--greedy", "video": "--video", "video_steps": "--video-steps", "fps": "--fps"}


def _check_rollout_args(args: argparse.Namespace) -> None:
    """Every option checked before any rollout: ranges, the mode's own options, the output paths."""
    if (args.checkpoint is None) == (not args.policy):
        raise ValueError("give either --checkpoint (one policy vs the expert) or --policy NAME=CHECKPOINT (a table)")
    others = _CHECKPOINT_ONLY if args.policy else _TABLE_ONLY
    given = [flag for name, flag in others.items() if getattr(args, name) not in (None, False)]
    if given:
        mode = "--policy (a table)" if args.policy else "--checkpoint (one policy)"
        raise ValueError(f"{', '.join(given)}: not read with {mode}; leave {'it' if len(given) == 1 else 'them'} out")
    layouts = args.layout_indices
    if args.episodes is None:
        args.episodes = len(layouts) if layouts else 2
    elif layouts and args.episodes < len(layouts):
        raise ValueError(f"--layout-indices gives {len(layouts)} layouts but --episodes {args.episodes} would roll out "
                         f"only the first {args.episodes}: leave --episodes out (one episode per layout) or give as "
                         "many as the layouts")
    for flag, value in (("--episodes", args.episodes), ("--steps", args.steps), ("--video-steps", args.video_steps),
                        ("--fps", args.fps)):
        if value is not None and value < 1:
            raise ValueError(f"{flag} must be >= 1, got {value}")
    if args.steps > MAX_CYCLES:
        raise ValueError(f"--steps must be <= {MAX_CYCLES:,} (an episode's longest), got {args.steps:,}")
    if not args.temperature > 0:
        raise ValueError(f"--temperature must be > 0, got {args.temperature}")
    if args.seed < 0 or any(seed < 0 for seed in args.seeds or ()):
        raise ValueError(f"--seed and --seeds must be >= 0, got {args.seeds or args.seed}")
    if args.seeds == ():
        raise ValueError("--seeds: no seed given (e.g. --seeds 0,1)")
    if args.video is not None:
        from social_party_env.video import check_video_path

        check_video_path(args.video)  # before the rollouts, not after them
    if args.figure is not None:
        check_figure_path(args.figure, "--figure")


def run_rollout(args: argparse.Namespace) -> int:
    _check_rollout_args(args)
    kwargs: dict[str, Any] = {"max_cycles": args.steps, "layouts": args.layouts}
    if args.data_dir is not None:
        kwargs["data_dir"] = args.data_dir
    for key, value in (("scenario", args.scenario), ("n_neighbours", args.neighbours), ("history", args.history)):
        if value is not None:
            kwargs[key] = value
    if args.policy:
        return _run_table(args, kwargs)
    if not Path(args.checkpoint).is_file():
        raise FileNotFoundError(f"no checkpoint file at {args.checkpoint}")
    result = compare(args.checkpoint, kwargs, episodes=args.episodes, seed=args.seed, layouts=_layouts_in_turn(args),
                     sample=not args.greedy, temperature=args.temperature, device=args.device, video=args.video,
                     video_steps=args.video_steps or 150, fps=args.fps or 10, progress=not args.no_progress)
    _cli.report_json(args, json_ready(result))  # first: a closed pipe (`| head`) must not lose the file
    print("\n".join(summary_lines(result)))
    if result["video"]:
        print(f"video: {result['video']}")
    return 0
