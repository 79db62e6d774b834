"""Training windows cut from recorded trajectories, on the training device.

:class:`WindowDataset` stacks the episodes of a :class:`~mgpi_agent.demonstrations.DemoSet`
into padded tensors on one device and builds each mini-batch of observations with
the env's own :func:`~social_party_env.core.observation.observe`, by tensor indexing
only (no per-sample Python loop), so what the learner sees is exactly what the env
would have given the agent at that step.

A sample is ``(episode, t, agent)`` with ``t in 0 .. T-1``: the observation at step
``t`` (the window ``t-H+1 .. t``, padded with the initial state), the target
``labels[t]`` (the expert's action there: ``actions[t+1]`` in a demonstration, the
recorded expert action in a DAgger round) and the expert's distribution of that
action, ``expert_probs[t]``.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from mgpi_agent.demonstrations import DemoSet, Episode, _episode_file
from mgpi_agent.episode_checks import EpisodeFileError as EpisodeFileError  # re-exported
from mgpi_agent.episode_checks import check_episode_arrays
from social_party_env.core.observation import (
    Observation,
    observe,
    observe_with_neighbours,
    window_times,
)


@dataclass(frozen=True)
class Batch:
    """One mini-batch of observations and their targets.

    Either samples (leading dim ``(B,)``, ``valid`` and ``neighbour_index`` None),
    or whole windows (leading dims ``(K, Nmax)``: every slot of ``K`` (episode, t)
    windows observes; ``valid`` marks the real people and ``neighbour_index`` lets
    the model encode each person's action history once, see
    :meth:`~mgpi_agent.models.ConversationPolicy.forward`).
    """

    observation: Observation
    target: torch.Tensor  # the expert's next action
    expert_probs: torch.Tensor  # (..., A) the expert's distribution of that action
    index: torch.Tensor  # sample indices (sample batches) or window indices
    valid: torch.Tensor | None = None  # (K, Nmax) bool
    neighbour_index: torch.Tensor | None = None  # (K, Nmax, J)
    same_group: torch.Tensor | None = None  # (K, Nmax, J) bool: the neighbour is in the observer's group

    def logits(self, model: torch.nn.Module) -> torch.Tensor:
        """``(S, A)`` the model's logits for the batch's real samples."""
        logits = model(self.observation, neighbour_index=self.neighbour_index)
        return logits if self.valid is None else logits[self.valid]

    def logits_and_gate_logits(self, model: torch.nn.Module) -> tuple[torch.Tensor, torch.Tensor | None]:
        """:meth:`logits`, and the KPM gate's logits of every slot's neighbours as the model
        returns them (leading dims those of the observation; ``None`` without a gate)."""
        logits, gate_logits = model(self.observation, neighbour_index=self.neighbour_index, with_gate_logits=True)
        return (logits if self.valid is None else logits[self.valid]), gate_logits

    @property
    def real_target(self) -> torch.Tensor:
        return self.target if self.valid is None else self.target[self.valid]

    @property
    def real_expert_probs(self) -> torch.Tensor:
        return self.expert_probs if self.valid is None else self.expert_probs[self.valid]

    @property
    def size(self) -> int:
        return int(self.real_target.numel())


class WindowDataset:
    """Every ``(episode, t, agent)`` sample of a demonstration set, on ``device``.

    Attributes:
        positions: ``(E, T+1, Nmax, 2)`` float32, zeros in padded slots.
        gazes: ``(E, T+1, Nmax, 2)`` float32.
        actions: ``(E, T+1, Nmax)`` int64.
        group_ids: ``(E, T+1, Nmax)`` int64, the simulator's groups (-1 in padded slots).
        expert_probs: ``(E, T, Nmax, A)`` float32.
        present: ``(E, Nmax)`` bool, which slots are real people.
        samples: ``(S, 3)`` int64 rows ``(episode, t, agent)``.
    """

    def __init__(
        self,
        demo_set: DemoSet,
        n_neighbours: int,
        history: int,
        device: str | torch.device = "cpu",
    ) -> None:
        episodes = list(demo_set.episodes)
        if not episodes:
            raise ValueError("cannot build a WindowDataset from an empty demonstration set")
        n_actions = {e.n_actions for e in episodes}
        if len(n_actions) != 1:
            raise ValueError(
                f"the episodes mix scenarios {sorted({e.scenario for e in episodes})} "
                f"(A = {sorted(n_actions)}): select one scenario first (DemoSet.select)"
            )
        if int(n_neighbours) < 1 or int(history) < 1:
            raise ValueError(f"need n_neighbours >= 1 and history >= 1, got J={n_neighbours}, H={history}")
        self.n_actions = n_actions.pop()
        for e in episodes:
            check_episode(e, demo_set.path)
        self.scenario = episodes[0].scenario
        self.n_neighbours = int(n_neighbours)
        self.history = int(history)
        self.device = torch.device(device)
        self.episodes = tuple((e.layout_source, e.layout_index, e.episode) for e in episodes)

        E = len(episodes)
        T = max(e.steps for e in episodes)
        N = max(e.n_agents for e in episodes)
        positions = np.zeros((E, T + 1, N, 2), dtype=np.float32)
        gazes = np.zeros((E, T + 1, N, 2), dtype=np.float32)
        gazes[..., 0] = 1.0  # padded slots: any unit vector (they are masked out)
        actions = np.zeros((E, T + 1, N), dtype=np.int64)
        group_ids = np.full((E, T + 1, N), -1, dtype=np.int64)
        labels = np.zeros((E, T, N), dtype=np.int64)
        expert_probs = np.zeros((E, T, N, self.n_actions), dtype=np.float32)
        present = np.zeros((E, N), dtype=bool)
        rows = []
        for k, e in enumerate(episodes):
            n, steps = e.n_agents, e.steps
            positions[k, : steps + 1, :n] = e.positions
            gazes[k, : steps + 1, :n] = e.gazes
            actions[k, : steps + 1, :n] = e.actions
            group_ids[k, : steps + 1, :n] = e.group_ids
            labels[k, :steps, :n] = e.labels
            expert_probs[k, :steps, :n] = e.expert_probs
            present[k, :n] = True
            t, agent = np.meshgrid(np.arange(steps), np.arange(n), indexing="ij")
            rows.append(np.stack([np.full(t.size, k), t.ravel(), agent.ravel()], axis=1))
        to = self.device
        self.positions = torch.from_numpy(positions).to(to)
        self.gazes = torch.from_numpy(gazes).to(to)
        self.actions = torch.from_numpy(actions).to(to)
        self.group_ids = torch.from_numpy(group_ids).to(to)
        self.labels = torch.from_numpy(labels).to(to)
        self.expert_probs = torch.from_numpy(expert_probs).to(to)
        self.present = torch.from_numpy(present).to(to)
        self.samples = torch.from_numpy(np.concatenate(rows).astype(np.int64)).to(to)
        windows = [np.stack([np.full(e.steps, k), np.arange(e.steps)], axis=1) for k, e in enumerate(episodes)]
        self.windows = torch.from_numpy(np.concatenate(windows).astype(np.int64)).to(to)
        self.mean_people = float(present.sum(axis=1).astype(float) @ [e.steps for e in episodes]) / len(self.windows)

    def __len__(self) -> int:
        return int(self.samples.shape[0])

    def batch(self, index: torch.Tensor) -> Batch:
        """The samples ``index`` (``(B,)`` int64 on any device) as one :class:`Batch`."""
        index = index.to(self.device)
        episode, t, agent = self.samples[index].unbind(dim=1)
        times = window_times(t, self.history)  # (B, H)
        e = episode[:, None]
        observation = observe(
            self.positions[e, times],  # (B, H, N, 2)
            self.gazes[e, times],
            self.actions[e, times],
            self.present[episode],
            n_neighbours=self.n_neighbours,
            n_actions=self.n_actions,
            observers=agent[:, None],
        )
        observation = Observation(*(field[:, 0] for field in observation))  # squeeze M=1
        return Batch(
            observation=observation,
            target=self.labels[episode, t, agent],
            expert_probs=self.expert_probs[episode, t, agent],
            index=index,
        )

    def window_batch(self, index: torch.Tensor) -> Batch:
        """The windows ``index`` (``(K,)`` int64) with every slot observing, as one :class:`Batch`."""
        index = index.to(self.device)
        episode, t = self.windows[index].unbind(dim=1)
        times = window_times(t, self.history)
        e = episode[:, None]
        present = self.present[episode]
        observation, neighbour_index = observe_with_neighbours(
            self.positions[e, times],
            self.gazes[e, times],
            self.actions[e, times],
            present,
            n_neighbours=self.n_neighbours,
            n_actions=self.n_actions,
        )
        groups = self.group_ids[episode, t]  # (K, Nmax): everyone's group at the window's last step
        neighbour_groups = torch.gather(groups, 1, neighbour_index.clamp(min=0).flatten(1)).view(neighbour_index.shape)
        same_group = (neighbour_index >= 0) & (neighbour_groups == groups[:, :, None])
        return Batch(
            observation=observation,
            target=self.labels[episode, t],
            expert_probs=self.expert_probs[episode, t],
            index=index,
            valid=present,
            neighbour_index=neighbour_index,
            same_group=same_group,
        )

    def windows_per_batch(self, batch_size: int) -> int:
        """Windows that hold about ``batch_size`` samples."""
        return max(1, round(batch_size / self.mean_people))

    def window_batches(
        self,
        batch_size: int,
        generator: torch.Generator | None = None,
        windows: torch.Tensor | None = None,
    ) -> Iterator[Batch]:
        """Batches of whole windows holding about ``batch_size`` samples each.

        The fast path for training and evaluation: every person of a window is in
        the same batch, so its action history is encoded once for all its observers.
        With a ``generator`` the windows come in a fresh permutation drawn from it.
        """
        if windows is None:
            windows = torch.arange(self.windows.shape[0])
        windows = windows.cpu()
        if generator is not None:
            windows = windows[torch.randperm(windows.numel(), generator=generator)]
        step = self.windows_per_batch(batch_size)
        for start in range(0, windows.numel(), step):
            yield self.window_batch(windows[start : start + step])

    def batches(
        self,
        batch_size: int,
        generator: torch.Generator | None = None,
        indices: torch.Tensor | None = None,
    ) -> Iterator[Batch]:
        """Mini-batches over ``indices`` (default: all samples).

        With a ``generator`` the order is a fresh permutation drawn from it (on the
        CPU, so the same seed gives the same order on every device); without one the
        samples come in order (evaluation).
        """
        if indices is None:
            indices = torch.arange(len(self))
        indices = indices.cpu()
        if generator is not None:
            indices = indices[torch.randperm(indices.numel(), generator=generator)]
        for start in range(0, indices.numel(), batch_size):
            yield self.batch(indices[start : start + batch_size])


def check_episode(episode: Episode, folder: str | None = None) -> None:
    """:class:`EpisodeFileError` (a ``ValueError``) naming the file if ``episode``'s arrays are damaged.

    Run before any tensor is built, so that a bad file stops the run at load, not in a batch.
    """
    name = _episode_file(episode.episode, episode.scenario, episode.layout_source, episode.layout_index)
    where = str(Path(folder) / name) if folder else name
    arrays = {
        "positions": episode.positions, "gazes": episode.gazes, "actions": episode.actions,
        "group_ids": episode.group_ids, "expert_probs": episode.expert_probs,
    }
    check_episode_arrays(arrays, episode.n_actions, where)


def two_fold_split(demo_set: DemoSet, seed: int = 0) -> tuple[DemoSet, DemoSet]:
    """Split by initial layout into two folds, as in the paper's two-fold scheme.

    Every layout source contributes half of its layouts to each fold (with an odd
    count, the extra layout goes to the fold that has fewer layouts so far), and all
    episodes of one layout (both scenarios) land in the same fold, so no test layout
    is ever seen in training. Which layouts go where is drawn from
    ``np.random.default_rng(seed)``.
    """
    by_source: dict[str, list[int]] = {}
    for e in demo_set.episodes:
        indices = by_source.setdefault(e.layout_source, [])
        if e.layout_index not in indices:
            indices.append(e.layout_index)
    rng = np.random.default_rng(seed)
    fold_of: dict[tuple[str, int], int] = {}
    counts = [0, 0]
    for source in sorted(by_source):
        indices = sorted(by_source[source])
        if len(indices) < 2:
            raise ValueError(
                f"cannot split layout source {source!r} into two folds: it has only "
                f"{len(indices)} layout"
            )
        order = rng.permutation(len(indices))
        half = len(indices) // 2
        odd_fold = 0 if counts[0] <= counts[1] else 1
        first = half + (1 if len(indices) % 2 and odd_fold == 0 else 0)
        for rank, position in enumerate(order):
            fold = 0 if rank < first else 1
            fold_of[(source, indices[position])] = fold
            counts[fold] += 1
    folds = tuple(
        DemoSet(
            tuple(e for e in demo_set.episodes if fold_of[e.layout_key] == k),
            demo_set.config,
            demo_set.path,
        )
        for k in (0, 1)
    )
    return folds[0], folds[1]


def episode_layouts(episodes: tuple[Episode, ...]) -> set[tuple[str, int]]:
    """The distinct initial layouts of ``episodes``."""
    return {e.layout_key for e in episodes}
