"""Group detectors learned directly from simulated scenes, to transfer to unseen recordings.

Everything here is **label-free** in the sense of ``docs/groups.md``: training frames are
wide procedural scenes (:class:`~social_party_env.layouts.ProceduralLayouts` with
``variety="wide"``: each scene draws its own density, group sizes up to 8, spacing,
orientation noise, onlookers and 4/8-direction quantisation), whose groups the generator
knows; no real annotation and no real layout is read, and thresholds are chosen on
simulated frames. Scenes are initial layouts, not expert episodes, so nothing depends on
the simulator's conversation rules.

Two models, both trained as **same-group classifiers** on ordered pairs of people:

* :func:`train_pair_gate` -- the *reference gate*: the KPM gate's own 4 -> 32 -> 1
  network, ``K(rel_gaze, rel_pos)``, trained on the simulator's groups instead of by
  behaviour cloning (how much of the gap is what cloning teaches, how much the scenes).
* :class:`ContextScorer` -- *beyond pairs*: a small set network over everyone in a frame.
  Each ordered pair is embedded from both people's views (8 numbers); every person pools
  the embeddings of the others (attention weighted by the first-order affinity); a second
  layer scores each pair from its embedding, both people's pooled context and the best
  two-step path ``max_k min(a_ik, a_kj)``. It sees who else stands around a pair (someone
  between them, a third member closing the circle), which a pairwise gate cannot.

Training runs log one line per epoch and checkpoint every epoch (model, optimiser,
random state), so an interrupted run resumes where it stopped.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mgpi_agent.groups.detector import validate_frame
from mgpi_agent.groups.frames import Frame, median_nearest_neighbour
from mgpi_agent.groups.gate import NumpyKPMGate
from social_party_env._io import atomic_write
from social_party_env.core.observation import pairwise_relative

__all__ = [
    "CONTEXT_FILE_FORMAT",
    "ContextScorer",
    "TrainingRun",
    "pair_features",
    "threshold_frames",
    "train_context_scorer",
    "train_pair_gate",
    "wide_frames",
]

CONTEXT_FILE_FORMAT = "social-party-group-context"
CONTEXT_FILE_VERSION = 1
MAX_PEOPLE = 20
"""Frames are padded to this many people for training (the wide scenes' largest)."""

# hard-sigmoid(HARD_SIGMOID_MATCH * z) = clip(z / 4 + 1/2): the logistic sigmoid's slope at 0
HARD_SIGMOID_MATCH = 1.5


# --------------------------------------------------------------------------- frames


def wide_frames(n_layouts: int, seed: int) -> list[Frame]:
    """``n_layouts`` wide procedural scenes as frames (row indices as ids, true groups)."""
    from social_party_env.layouts import ProceduralLayouts

    source = ProceduralLayouts(n_layouts=n_layouts, seed=seed, variety="wide")
    frames = []
    for k in range(n_layouts):
        layout = source[k]
        frames.append(Frame(layout.positions, layout.orientations, np.arange(layout.n_agents),
                            layout.groups()))
    return frames


THRESHOLD_SEED = 101
"""Layout seed of the held-out wide scenes thresholds are chosen on (training uses 100)."""
TRAIN_SEED = 100


def threshold_frames(n_scenes: int = 400) -> list[Frame]:
    """The label-free threshold frames: held-out wide procedural scenes (seed 101). They
    span 3-20 people, densities and sizes, so a threshold best on them is not one
    recording's."""
    return wide_frames(n_scenes, THRESHOLD_SEED)


def _gazes(orientations: np.ndarray) -> np.ndarray:
    return np.stack([np.cos(orientations), np.sin(orientations)], axis=-1)


def pair_features(positions: np.ndarray, orientations: np.ndarray) -> np.ndarray:
    """``(N, N, 8)``: for the ordered pair ``[i, j]``, ``j`` seen by ``i`` (relative gaze,
    relative position: the KPM gate's 4 inputs) then ``i`` seen by ``j``."""
    rel_gaze, rel_pos = pairwise_relative(positions, _gazes(orientations))
    one_way = np.concatenate([rel_gaze, rel_pos], axis=-1)
    return np.concatenate([one_way, one_way.transpose(1, 0, 2)], axis=-1)


QUANTISATION_HARMONICS = (4, 8)


def frame_features(positions: np.ndarray, orientations: np.ndarray) -> np.ndarray:
    """``(N, N, 11)``: :func:`pair_features` and three numbers of the whole frame, the
    same for every pair: ``|mean exp(i k theta)|`` for ``k = 4, 8``, near 1 when
    orientations are quantised to 4 (or 8) directions (whatever the grid's offset), near
    ``1 / sqrt(N)`` when continuous, so the scorer tells quantised recordings from
    continuous ones by itself, without being told; and the median nearest-neighbour
    distance (metres), how closely people stand in this recording."""
    n = positions.shape[0]
    harmonics = [abs(np.exp(1j * k * orientations).mean()) for k in QUANTISATION_HARMONICS]
    stats = np.broadcast_to(np.asarray([*harmonics, median_nearest_neighbour(positions)], dtype=np.float64),
                            (n, n, len(harmonics) + 1))
    return np.concatenate([pair_features(positions, orientations), stats], axis=-1)


N_FEATURES = 8 + len(QUANTISATION_HARMONICS) + 1


def _same_group(frame: Frame) -> np.ndarray:
    n = frame.positions.shape[0]
    label = np.full(n, -1, dtype=np.int64)
    index = {pid: k for k, pid in enumerate(frame.person_ids.tolist())}
    for g, members in enumerate(frame.truth):
        for pid in members:
            if pid in index:
                label[index[pid]] = g
    label[label < 0] = len(frame.truth) + np.arange(int((label < 0).sum()))
    return label[:, None] == label[None, :]


# --------------------------------------------------------------------------- resumable training


@dataclass
class TrainingRun:
    """Where a training run keeps its checkpoint and log, and how it reports."""

    folder: Path
    log: Callable[[str], None] = print
    history: list[dict[str, float]] = field(default_factory=list)

    @property
    def checkpoint(self) -> Path:
        return self.folder / "checkpoint.pt"

    def resume(self, model: Any, optimiser: Any) -> int:
        """Load the checkpoint if there is one; returns the number of finished epochs."""
        import torch

        if not self.checkpoint.is_file():
            return 0
        state = torch.load(self.checkpoint, weights_only=False)
        model.load_state_dict(state["model"])
        optimiser.load_state_dict(state["optimiser"])
        self.history = list(state["history"])
        self.log(f"resumed {self.checkpoint} after epoch {state['epoch']}")
        return int(state["epoch"])

    def save(self, model: Any, optimiser: Any, epoch: int) -> None:
        import torch

        with atomic_write(self.checkpoint) as handle:
            torch.save({"model": model.state_dict(), "optimiser": optimiser.state_dict(),
                        "epoch": epoch, "history": self.history}, handle)
        with open(self.folder / "train.log", "a", encoding="utf-8") as handle_log:
            handle_log.write(json.dumps(self.history[-1]) + "\n")


def _fit(model: Any, batches: Callable[[np.random.Generator], Any], loss_fn: Callable[[Any], Any],
         epochs: int, seed: int, run: TrainingRun, learning_rate: float) -> None:
    """Adam over ``batches(rng)`` (one epoch's mini-batches), resumable per epoch, on one
    torch thread (the small nets are faster so, and runs stay comparable)."""
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        _fit_epochs(model, batches, loss_fn, epochs, seed, run, learning_rate)
    finally:
        torch.set_num_threads(threads)


def _fit_epochs(model: Any, batches: Callable[[np.random.Generator], Any], loss_fn: Callable[[Any], Any],
                epochs: int, seed: int, run: TrainingRun, learning_rate: float) -> None:
    import torch

    optimiser = torch.optim.Adam(model.parameters(), lr=learning_rate)
    start = run.resume(model, optimiser)
    for epoch in range(start, epochs):
        # each epoch's shuffling depends on (seed, epoch) only, so a resumed run equals an uninterrupted one
        rng = np.random.default_rng([seed, epoch])
        torch.manual_seed(int(rng.integers(2**31)))
        started, total, count = time.perf_counter(), 0.0, 0
        for batch in batches(rng):
            loss = loss_fn(batch)
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            total, count = total + float(loss.detach()), count + 1
        run.history.append({"epoch": epoch + 1, "loss": total / max(1, count),
                            "seconds": round(time.perf_counter() - started, 2)})
        run.save(model, optimiser, epoch + 1)
        run.log(f"epoch {epoch + 1}/{epochs}: loss {run.history[-1]['loss']:.4f} "
                f"({run.history[-1]['seconds']:.1f} s)")


# --------------------------------------------------------------------------- the reference gate


def _pair_dataset(frames: Sequence[Frame]) -> tuple[np.ndarray, np.ndarray]:
    """Every ordered pair (i != j) of every frame: the gate's 4 inputs and same-group."""
    xs, ys = [], []
    for frame in frames:
        n = frame.positions.shape[0]
        if n < 2:
            continue
        off = ~np.eye(n, dtype=bool)
        xs.append(pair_features(frame.positions, frame.orientations)[..., :4][off])
        ys.append(_same_group(frame)[off])
    return np.concatenate(xs).astype(np.float32), np.concatenate(ys).astype(np.float32)


def train_pair_gate(
    frames: Sequence[Frame],
    folder: str | os.PathLike[str],
    *,
    epochs: int = 10,
    samples_per_epoch: int = 300_000,
    batch_size: int = 2048,
    learning_rate: float = 5e-3,
    hidden: int = 32,
    seed: int = 0,
    log: Callable[[str], None] = print,
) -> NumpyKPMGate:
    """The reference gate: the KPM gate's 4 -> ``hidden`` -> 1 network trained as a
    same-group classifier on every ordered pair of ``frames`` (logistic loss; the output
    layer is then scaled so that the hard-sigmoid matches the logistic sigmoid at 0)."""
    import torch

    x_all, y_all = _pair_dataset(frames)
    torch.manual_seed(seed)
    net = torch.nn.Sequential(torch.nn.Linear(4, hidden), torch.nn.ELU(), torch.nn.Linear(hidden, 1))
    x_t, y_t = torch.from_numpy(x_all), torch.from_numpy(y_all)

    def batches(rng: np.random.Generator) -> Any:
        picks = rng.integers(0, x_all.shape[0], size=samples_per_epoch)
        for k in range(0, samples_per_epoch, batch_size):
            yield picks[k:k + batch_size]

    def loss(picks: np.ndarray) -> Any:
        index = torch.from_numpy(picks)
        return torch.nn.functional.binary_cross_entropy_with_logits(net(x_t[index])[:, 0], y_t[index])

    _fit(net, batches, loss, epochs, seed, TrainingRun(Path(folder), log), learning_rate)
    first, _, second = net

    def array(t: Any) -> np.ndarray:
        return t.detach().double().numpy()

    return NumpyKPMGate(array(first.weight), array(first.bias), HARD_SIGMOID_MATCH * array(second.weight),
                        HARD_SIGMOID_MATCH * array(second.bias),
                        {"kind": "reference gate: same-group classifier on wide simulated scenes",
                         "pairs": int(x_all.shape[0]), "frames": len(frames), "epochs": epochs,
                         "samples_per_epoch": samples_per_epoch, "seed": seed})


# --------------------------------------------------------------------------- beyond pairs


def _elu(x: np.ndarray) -> np.ndarray:
    return np.where(x > 0, x, np.expm1(np.minimum(x, 0.0)))


def _sigmoid(x: np.ndarray) -> np.ndarray:
    return 0.5 * (1.0 + np.tanh(0.5 * x))


def _two_step(p: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """``t[..., i, j] = max over k (not i, not j, valid) of min(p[i, k], p[k, j])``."""
    n = p.shape[-1]
    paths = np.minimum(p[..., :, :, None], np.swapaxes(p, -1, -2)[..., None, :, :])  # [i, k, j]
    eye = np.eye(n, dtype=bool)
    blocked = eye[:, :, None] | eye.T[None, :, :] | ~valid[..., None, :, None]
    paths = np.where(blocked, 0.0, paths)
    return paths.max(axis=-2)


_CONTEXT_WEIGHTS = ("w1", "b1", "wa", "ba", "w2", "b2", "wo", "bo")


@dataclass(frozen=True)
class ContextScorer:
    """A set network over a frame: ``distance_matrix(positions, orientations) -> (N, N)``.

    ``D[i, j] = 1 - P(i and j in one group)``, symmetric, zero diagonal, in ``[0, 1]``.
    Weights (``H`` first-layer and ``H2`` second-layer units): ``w1 (11, H)`` (the inputs
    of :func:`frame_features`), ``b1 (H,)``,
    ``wa (H,)``, ``ba ()``, ``w2 (3H + 2, H2)``, ``b2 (H2,)``, ``wo (H2,)``, ``bo ()``.
    """

    weights: dict[str, np.ndarray]
    metadata: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        missing = [k for k in _CONTEXT_WEIGHTS if k not in self.weights]
        if missing:
            raise ValueError(f"ContextScorer: missing weights {missing}")
        arrays = {k: np.asarray(self.weights[k], dtype=np.float64) for k in _CONTEXT_WEIGHTS}
        if not all(np.isfinite(a).all() for a in arrays.values()):
            raise ValueError("ContextScorer: weights must be finite")
        hidden = arrays["w1"].shape[1]
        if arrays["w1"].shape != (N_FEATURES, hidden) or arrays["w2"].shape[0] != 3 * hidden + 2:
            raise ValueError(f"ContextScorer: w1 must be ({N_FEATURES}, H) and w2 (3H + 2, H2), got "
                             f"{arrays['w1'].shape}, {arrays['w2'].shape}")
        object.__setattr__(self, "weights", arrays)

    def pair_logits(self, features: np.ndarray, valid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Symmetric first-order and contextual logits ``(..., N, N)`` of padded frames."""
        w = self.weights
        h = _elu(features @ w["w1"] + w["b1"])
        first = h @ w["wa"] + w["ba"]
        first = 0.5 * (first + np.swapaxes(first, -1, -2))
        n = features.shape[-2]
        others = valid[..., None, :] & ~np.eye(n, dtype=bool)
        scores = np.where(others, first, -np.inf)
        scores = scores - np.max(np.where(others.any(-1, keepdims=True), scores, 0.0), axis=-1, keepdims=True)
        attend = np.where(others, np.exp(np.minimum(scores, 0.0)), 0.0)
        attend = attend / np.maximum(attend.sum(-1, keepdims=True), 1e-12)
        pooled = np.einsum("...ij,...ijh->...ih", attend, h)
        p = np.where(others, _sigmoid(first), 0.0)
        path = _two_step(p, valid)
        shape = h.shape[:-1]
        second_in = np.concatenate([
            h, np.broadcast_to(pooled[..., :, None, :], h.shape), np.broadcast_to(pooled[..., None, :, :], h.shape),
            p[..., None], path[..., None]], axis=-1)
        z = _elu(second_in @ w["w2"] + w["b2"])
        out = z @ w["wo"] + w["bo"]
        assert out.shape == shape
        return first, 0.5 * (out + np.swapaxes(out, -1, -2))

    def distance_matrix(self, positions: np.ndarray, orientations: np.ndarray) -> np.ndarray:
        """``(N, N)`` distances ``1 - P(same group)`` of one frame."""
        pos, ori = validate_frame(positions, orientations)
        n = pos.shape[0]
        if n < 2:
            return np.zeros((n, n))
        _, logits = self.pair_logits(frame_features(pos, ori), np.ones(n, dtype=bool))
        distance = 1.0 - _sigmoid(logits)
        np.fill_diagonal(distance, 0.0)
        return distance

    def __call__(self, positions: np.ndarray, orientations: np.ndarray) -> np.ndarray:
        return self.distance_matrix(positions, orientations)

    def with_metadata(self, **updates: Any) -> ContextScorer:
        return ContextScorer(self.weights, {**self.metadata, **updates})

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write the scorer as JSON, atomically."""
        from mgpi_agent.demonstrations import write_json_atomic

        return write_json_atomic(path, {
            "format": CONTEXT_FILE_FORMAT, "version": CONTEXT_FILE_VERSION,
            "weights": {k: v.tolist() for k, v in self.weights.items()}, "metadata": self.metadata})

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> ContextScorer:
        path = Path(path)
        try:
            payload = json.loads(path.read_text())
        except (OSError, ValueError) as error:
            if isinstance(error, FileNotFoundError):
                raise
            raise ValueError(f"{path}: not a readable group-context file ({error})") from error
        if not isinstance(payload, dict) or payload.get("format") != CONTEXT_FILE_FORMAT:
            raise ValueError(f"{path}: not a group-context file (format {CONTEXT_FILE_FORMAT!r} expected)")
        if payload.get("version") != CONTEXT_FILE_VERSION:
            raise ValueError(f"{path}: version {payload.get('version')!r}, this code reads {CONTEXT_FILE_VERSION}")
        try:
            return cls({k: np.array(v) for k, v in payload["weights"].items()}, dict(payload.get("metadata", {})))
        except KeyError as error:
            raise ValueError(f"{path}: lacks field {error}") from error


def _padded(frames: Sequence[Frame]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Frames padded to :data:`MAX_PEOPLE`: features ``(F, M, M, 11)``, valid ``(F, M)``,
    same-group ``(F, M, M)``."""
    m = MAX_PEOPLE
    feats = np.zeros((len(frames), m, m, N_FEATURES), dtype=np.float32)
    valid = np.zeros((len(frames), m), dtype=bool)
    same = np.zeros((len(frames), m, m), dtype=np.float32)
    for k, frame in enumerate(frames):
        n = frame.positions.shape[0]
        if n > m:
            raise ValueError(f"training frame {k} has {n} people, more than {m}")
        feats[k, :n, :n] = frame_features(frame.positions, frame.orientations)
        valid[k, :n] = True
        same[k, :n, :n] = _same_group(frame)
    return feats, valid, same


def _torch_context(hidden: int, hidden2: int) -> Any:
    import torch

    class Context(torch.nn.Module):
        """The torch twin of :meth:`ContextScorer.pair_logits` (same operations)."""

        def __init__(self) -> None:
            super().__init__()
            self.first = torch.nn.Linear(N_FEATURES, hidden)
            self.affinity = torch.nn.Linear(hidden, 1)
            self.second = torch.nn.Linear(3 * hidden + 2, hidden2)
            self.out = torch.nn.Linear(hidden2, 1)

        def forward(self, feats: Any, valid: Any) -> tuple[Any, Any]:
            elu = torch.nn.functional.elu
            h = elu(self.first(feats))
            first = self.affinity(h)[..., 0]
            first = 0.5 * (first + first.transpose(-1, -2))
            n = feats.shape[-2]
            others = valid[..., None, :] & ~torch.eye(n, dtype=torch.bool)
            attend = torch.softmax(first.masked_fill(~others, -1e9), dim=-1) * others
            attend = attend / attend.sum(-1, keepdim=True).clamp_min(1e-12)
            pooled = torch.einsum("...ij,...ijh->...ih", attend, h)
            p = torch.sigmoid(first) * others
            paths = torch.minimum(p[..., :, :, None], p.transpose(-1, -2)[..., None, :, :])
            eye = torch.eye(n, dtype=torch.bool)
            blocked = eye[:, :, None] | eye.T[None, :, :] | ~valid[..., None, :, None]
            path = paths.masked_fill(blocked, 0.0).amax(dim=-2)
            second_in = torch.cat([h, pooled[..., :, None, :].expand_as(h), pooled[..., None, :, :].expand_as(h),
                                   p[..., None], path[..., None]], dim=-1)
            out = self.out(elu(self.second(second_in)))[..., 0]
            return first, 0.5 * (out + out.transpose(-1, -2))

    return Context()


def train_context_scorer(
    frames: Sequence[Frame],
    folder: str | os.PathLike[str],
    *,
    epochs: int = 20,
    batch_frames: int = 64,
    learning_rate: float = 3e-3,
    hidden: int = 32,
    hidden2: int = 32,
    seed: int = 0,
    log: Callable[[str], None] = print,
) -> ContextScorer:
    """Train a :class:`ContextScorer` on simulated frames (same-group logistic loss on
    every ordered pair, plus the same loss on the first-order affinity)."""
    import torch

    feats, valid, same = _padded(frames)
    torch.manual_seed(seed)
    net = _torch_context(hidden, hidden2)
    f_t, v_t, s_t = torch.from_numpy(feats), torch.from_numpy(valid), torch.from_numpy(same)
    eye = torch.eye(MAX_PEOPLE, dtype=torch.bool)

    def batches(rng: np.random.Generator) -> Any:
        order = rng.permutation(len(frames))
        for k in range(0, len(order), batch_frames):
            yield torch.from_numpy(order[k:k + batch_frames])

    def loss(index: Any) -> Any:
        v = v_t[index]
        first, final = net(f_t[index], v)
        pairs = (v[:, :, None] & v[:, None, :] & ~eye).float()
        bce = torch.nn.functional.binary_cross_entropy_with_logits
        target = s_t[index]
        main = (bce(final, target, reduction="none") * pairs).sum() / pairs.sum()
        aux = (bce(first, target, reduction="none") * pairs).sum() / pairs.sum()
        return main + 0.5 * aux

    _fit(net, batches, loss, epochs, seed, TrainingRun(Path(folder), log), learning_rate)

    def array(t: Any) -> np.ndarray:
        return t.detach().double().numpy()

    weights = {"w1": array(net.first.weight).T, "b1": array(net.first.bias),
               "wa": array(net.affinity.weight)[0], "ba": array(net.affinity.bias)[0],
               "w2": array(net.second.weight).T, "b2": array(net.second.bias),
               "wo": array(net.out.weight)[0], "bo": array(net.out.bias)[0]}
    return ContextScorer(weights, {"kind": "context scorer: set network on wide simulated scenes",
                                   "frames": len(frames), "epochs": epochs, "hidden": [hidden, hidden2],
                                   "seed": seed})


# --------------------------------------------------------------------------- F-formation linkage


def _facing(positions: np.ndarray, gazes: np.ndarray, members: list[int]) -> float:
    """How well ``members`` face their common centre: mean cosine between each one's gaze
    and the direction to the members' mean position (1: a perfect F-formation)."""
    to_centre = positions[members].mean(axis=0) - positions[members]
    length = np.linalg.norm(to_centre, axis=1)
    cosine = (to_centre * gazes[members]).sum(axis=1) / np.maximum(length, 1e-9)
    return float(np.mean(np.where(length > 1e-9, cosine, 1.0)))


def fformation_linkage(
    distance: np.ndarray,
    positions: np.ndarray,
    orientations: np.ndarray,
    threshold: float,
    facing_weight: float,
) -> np.ndarray:
    """Average linkage that asks whether a merged group is an F-formation.

    Greedy agglomeration: the next merge is the pair of clusters ``A, B`` with the
    lowest cost ``mean D(A, B) + facing_weight * (1 - facing(A u B))``, where ``facing``
    is how well the merged members face their common centre; merging stops when the
    lowest cost exceeds ``threshold``. With ``facing_weight = 0`` this is average
    linkage. Returns ``(N,)`` labels ``0..k-1`` by first appearance.
    """
    n = distance.shape[0]
    gazes = _gazes(np.asarray(orientations, dtype=np.float64))
    clusters: list[list[int]] = [[i] for i in range(n)]
    between = np.array(distance, dtype=np.float64)  # mean distance between clusters
    np.fill_diagonal(between, np.inf)
    while len(clusters) > 1:
        best, pair = np.inf, (0, 0)
        for a, b in zip(*np.nonzero(np.triu(between <= threshold, 1)), strict=True):
            cost = between[a, b] + facing_weight * (1.0 - _facing(positions, gazes, clusters[a] + clusters[b]))
            if cost < best:
                best, pair = cost, (int(a), int(b))
        if best > threshold:
            break
        a, b = pair
        sizes = np.array([len(c) for c in clusters], dtype=np.float64)
        merged = (sizes[a] * between[a] + sizes[b] * between[b]) / (sizes[a] + sizes[b])
        between[a], between[:, a] = merged, merged
        between[a, a] = np.inf
        between = np.delete(np.delete(between, b, axis=0), b, axis=1)
        clusters[a] = clusters[a] + clusters[b]
        del clusters[b]
    labels = np.empty(n, dtype=np.int64)
    for k, members in enumerate(sorted(clusters, key=min)):
        labels[members] = k
    return labels
