"""Unsupervised conversational-group detection from a gate function (paper §6).

Once MGpi is trained, its KPM gate ``K(g, l)`` tells how much observer ``m``
attends to a neighbour seen with relative gaze ``g`` and relative position
``l`` (both in ``m``'s frame, ``m``'s gaze along +x). The paper turns it into a
distance between two people ``n`` and ``j``::

    D(n, j) = 1 - (K(g^(j<-n), l^(j<-n)) + K(g^(n<-j), l^(n<-j))) / 2

(:func:`gate_distance_matrix`) and clusters the frame's distance matrix with
DBSCAN (:func:`cluster`). The pose-only baseline of the paper uses plain
Euclidean distances scaled by the frame's largest one
(:func:`pose_distance_matrix`), without any orientation.

Conventions:

- ``labels`` are ``(N,)`` int64 in ``0..k-1``, numbered in order of first
  appearance; a person DBSCAN leaves in no cluster (noise) gets a label of its
  own, i.e. is a singleton group. An empty frame gives empty labels; one person
  gives ``[0]``.
- Gates follow :class:`GateFunction`: plain NumPy in, weights in ``[0, 1]``
  out, so this module needs no torch. The learned KPM gate is wrapped to it
  elsewhere; :func:`mgpi_agent.groups.gate.default_gate` (the shipped weights)
  supplies the default gate of :func:`detect_groups`.
- ``eps`` is DBSCAN's neighbourhood radius on the distance matrix (a pair is
  neighbours when ``D <= eps``). On gate distances ``eps = 0.5`` means "the two
  gates agree on average more than half"; pick it with :func:`choose_eps`, on
  simulated frames (label-free protocol) or on labelled frames (upper bound).
"""

from __future__ import annotations

from collections.abc import Callable, Hashable, Sequence
from typing import Literal, Protocol, runtime_checkable

import numpy as np
from scipy.cluster.hierarchy import fcluster, linkage
from scipy.spatial.distance import squareform

from social_party_env.core.observation import pairwise_relative

from . import fformation
from . import gate as gate_module
from .metric import TOLERANCE_ALL, score_frames

__all__ = [
    "ADAPTIVE_GUARD",
    "ADAPTIVE_LOWER",
    "ADAPTIVE_THRESHOLD",
    "DEFAULT_GATE_EPS",
    "DEFAULT_POSE_EPS",
    "METHODS",
    "GateFunction",
    "GroupDetector",
    "NoDefaultGateError",
    "choose_eps",
    "adaptive_cuts",
    "cluster",
    "detect_groups",
    "distance_function",
    "gate_distance_matrix",
    "labels_to_groups",
    "pick_adaptive_cut",
    "pick_threshold",
    "pose_distance_matrix",
    "resolve_default_gate",
    "resolve_shipped_gate",
    "silhouettes",
    "stored_detector",
    "sweep_thresholds",
    "validate_frame",
]

DEFAULT_GATE_EPS: float = 0.5
"""Default DBSCAN radius on gate distances (mean gate above one half)."""

DEFAULT_POSE_EPS: float = 0.2
"""Default DBSCAN radius on pose distances (a fifth of the frame's extent)."""

_GATE_RANGE_SLACK = 1e-6
Backend = Literal["sklearn", "numpy"]
Method = Literal["dbscan", "average", "fformation", "adaptive"]
METHODS: tuple[str, ...] = ("dbscan", "average", "fformation", "adaptive")
"""Clusterings of a distance matrix: DBSCAN (the paper's, ``min_samples`` neighbours within
``eps``), average-linkage agglomerative clustering cut where the mean distance between
two clusters exceeds the threshold (every pair of people weighs in, not one chain),
the F-formation agglomeration (:func:`~mgpi_agent.groups.fformation.fformation_cluster`:
average distances, merging only into groups whose fitted o-space is empty; it needs the
frame's positions and orientations, and its gate distances are quantisation-aware), and
the adaptive cut (:func:`pick_adaptive_cut`): the same average-linkage dendrogram, cut per
frame where the frame's own silhouette is highest, between :data:`ADAPTIVE_LOWER` and the
threshold."""

ADAPTIVE_LOWER: float = 0.5
"""``method="adaptive"``: merges at mean distances up to this are always made (the lowest
cut tried). Chosen with :data:`ADAPTIVE_GUARD` and :data:`ADAPTIVE_THRESHOLD` as the best
F1 (T=1) on the 400 held-out wide simulated scenes (``mgpi groups choose-threshold
--method adaptive``); no real annotation or layout was read."""

ADAPTIVE_GUARD: float = 0.3
"""``method="adaptive"``: the score given to a cut whose silhouette is undefined, everyone
alone (no merge) or everyone in one group; another cut wins only with a higher silhouette."""

ADAPTIVE_THRESHOLD: float = 0.8
"""``method="adaptive"``: the highest cut tried (no merge at a larger mean distance), when
a gate stores no threshold of its own for the method."""

ADAPTIVE_LOWERS: tuple[float, ...] = (0.4, 0.5, 0.55, 0.6, 0.65, 0.7)
"""Lowest cuts searched by ``choose-threshold --method adaptive``."""

ADAPTIVE_GUARDS: tuple[float, ...] = (0.2, 0.3, 0.4, 0.5)
"""Guards searched by ``choose-threshold --method adaptive``."""


@runtime_checkable
class GateFunction(Protocol):
    """A gate ``K``: social attention of an observer to a neighbour.

    ``gate(rel_gaze, rel_pos)`` takes arrays of shape ``(..., 2)``: the
    neighbour's unit gaze and its position (metres), both in the observer's
    frame (observer's gaze along +x), and returns weights of shape ``(...)`` in
    ``[0, 1]``. Any callable with this signature qualifies (a plain function or
    an object with ``__call__``).
    """

    def __call__(self, rel_gaze: np.ndarray, rel_pos: np.ndarray) -> np.ndarray: ...


class NoDefaultGateError(RuntimeError):
    """Raised when no gate is given and no default gate weights are installed."""


# --------------------------------------------------------------------------- validation


def _as_finite_array(value: object, name: str) -> np.ndarray:
    if value is None:
        raise ValueError(f"{name} must be an array of numbers, got None")
    if np.iscomplexobj(value):
        raise ValueError(f"{name} must be real numbers (metres, radians), got complex values")
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{name} must be numeric, got {type(value).__name__}: {err}") from err
    if not np.isfinite(arr).all():
        raise ValueError(f"{name} must be finite (found NaN or inf)")
    return arr


def validate_frame(positions: object, orientations: object) -> tuple[np.ndarray, np.ndarray]:
    """Check one frame; return ``positions (N, 2)`` and ``orientations (N,)`` float64.

    An empty frame may be given as ``[]`` or arrays of shape ``(0, 2)`` / ``(0,)``.

    Raises:
        ValueError: wrong shapes, different numbers of people, NaN or inf; the
            message names the offending argument.
    """
    pos = _as_finite_array(positions, "positions")
    ori = _as_finite_array(orientations, "orientations")
    if pos.size == 0 and pos.ndim <= 2 and (pos.ndim < 2 or pos.shape[-1] in (0, 2)):
        pos = pos.reshape(0, 2)
    if pos.ndim != 2 or pos.shape[1] != 2:
        raise ValueError(f"positions must have shape (N, 2), got {pos.shape}")
    if ori.ndim != 1:
        raise ValueError(f"orientations must have shape (N,), got {ori.shape}")
    if ori.shape[0] != pos.shape[0]:
        raise ValueError(f"positions has {pos.shape[0]} people but orientations has {ori.shape[0]}")
    return pos, ori


def _validate_distance_matrix(distance_matrix: object) -> np.ndarray:
    d = _as_finite_array(distance_matrix, "distance_matrix")
    if d.size == 0 and d.ndim <= 2:
        return d.reshape(0, 0)
    if d.ndim != 2 or d.shape[0] != d.shape[1]:
        raise ValueError(f"distance_matrix must be square (N, N), got {d.shape}")
    if (d < 0).any():
        raise ValueError("distance_matrix must be non-negative")
    return d


def _validate_eps(eps: float, min_samples: int) -> tuple[float, int]:
    e = float(eps)
    if not (np.isfinite(e) and e > 0.0):
        raise ValueError(f"eps must be a positive finite number, got {eps!r}")
    if int(min_samples) != min_samples or int(min_samples) < 1:
        raise ValueError(f"min_samples must be a positive integer, got {min_samples!r}")
    return e, int(min_samples)


# --------------------------------------------------------------------------- distances


def _gazes(orientations: np.ndarray) -> np.ndarray:
    return np.stack([np.cos(orientations), np.sin(orientations)], axis=-1)


def gate_distance_matrix(
    positions: np.ndarray, orientations: np.ndarray, gate: GateFunction
) -> np.ndarray:
    """``(N, N)`` gate distances ``D(n, j) = 1 - (K(j<-n) + K(n<-j)) / 2``.

    The gate is called once, on every ordered pair at once: its inputs are the
    ``(N, N, 2)`` arrays of :func:`~social_party_env.core.observation.pairwise_relative`
    (entry ``[m, n]`` is person ``n`` seen by observer ``m``), its output the
    ``(N, N)`` weights ``W[m, n]``. Then ``D = 1 - (W + W.T) / 2``, with a zero
    diagonal (the self-pairs the gate also saw are discarded); ``D`` is
    symmetric and lies in ``[0, 1]``.

    Raises:
        ValueError: invalid frame, or a gate output of the wrong shape, not
            finite, or outside ``[0, 1]``.
    """
    pos, ori = validate_frame(positions, orientations)
    n = pos.shape[0]
    if n < 2:
        return np.zeros((n, n), dtype=np.float64)
    rel_gaze, rel_pos = pairwise_relative(pos, _gazes(ori))
    weights = np.asarray(gate(rel_gaze, rel_pos), dtype=np.float64)
    if weights.shape != (n, n):
        raise ValueError(
            f"gate returned shape {weights.shape} for inputs of shape {rel_pos.shape}; "
            f"expected {(n, n)}"
        )
    if not np.isfinite(weights).all():
        raise ValueError("gate returned NaN or inf")
    if weights.min() < -_GATE_RANGE_SLACK or weights.max() > 1.0 + _GATE_RANGE_SLACK:
        raise ValueError(
            f"gate weights must lie in [0, 1], got [{weights.min():.3g}, {weights.max():.3g}]"
        )
    distance = 1.0 - 0.5 * (weights + weights.T)
    np.clip(distance, 0.0, 1.0, out=distance)
    np.fill_diagonal(distance, 0.0)
    return distance


def pose_distance_matrix(positions: np.ndarray) -> np.ndarray:
    """``(N, N)`` Euclidean distances divided by the frame's largest distance.

    The paper's pose-only baseline: no orientation is used. Values lie in
    ``[0, 1]``; a frame whose people all stand on one spot (or with fewer than
    two people) gives zeros.
    """
    pos = _as_finite_array(positions, "positions")
    if pos.size == 0 and pos.ndim <= 2:
        return np.zeros((0, 0), dtype=np.float64)
    if pos.ndim != 2 or pos.shape[1] != 2:
        raise ValueError(f"positions must have shape (N, 2), got {pos.shape}")
    diff = pos[:, None, :] - pos[None, :, :]
    distance = np.sqrt(np.einsum("ijk,ijk->ij", diff, diff))
    largest = distance.max()
    return distance / largest if largest > 0.0 else distance


# --------------------------------------------------------------------------- clustering


def _relabel(raw: np.ndarray) -> np.ndarray:
    """DBSCAN labels (``-1`` noise) -> ``0..k-1`` by first appearance, noise singletons."""
    n = raw.shape[0]
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    keys = np.where(raw < 0, raw.max(initial=-1) + 1 + np.arange(n), raw)
    _, first, inverse = np.unique(keys, return_index=True, return_inverse=True)
    rank = np.empty_like(first)
    rank[np.argsort(first, kind="stable")] = np.arange(first.shape[0])
    return rank[inverse].astype(np.int64).reshape(n)


def _dbscan_sklearn(distance: np.ndarray, eps: float, min_samples: int) -> np.ndarray:
    import sklearn  # here, not at import: the default detector (average linkage) never needs it
    from sklearn.cluster import DBSCAN

    model = DBSCAN(eps=eps, min_samples=min_samples, metric="precomputed")
    # inputs were validated above: skip scikit-learn's own (costly) re-validation
    with sklearn.config_context(assume_finite=True, skip_parameter_validation=True):
        return model.fit(distance).labels_


def _dbscan_numpy(distance: np.ndarray, eps: float, min_samples: int) -> np.ndarray:
    """DBSCAN on a precomputed matrix, same partition as scikit-learn's.

    Core points have at least ``min_samples`` points (themselves included)
    within ``eps``; clusters are the connected components of core points
    (transitive closure by repeated boolean squaring, ``log2 N`` products); a
    border point joins the cluster with the lowest-index seed among its core
    neighbours, which is the cluster scikit-learn's sequential expansion
    reaches it with first.
    """
    n = distance.shape[0]
    neighbours = distance <= eps
    np.fill_diagonal(neighbours, True)
    core = neighbours.sum(axis=1) >= min_samples
    if not core.any():
        return np.full(n, -1, dtype=np.int64)
    reach = (neighbours & core[:, None] & core[None, :]).astype(np.float32)
    for _ in range(max(1, int(np.ceil(np.log2(n))))):
        nxt = (reach @ reach > 0).astype(np.float32)
        if np.array_equal(nxt, reach):
            break
        reach = nxt
    seed = np.where(core, np.argmax(reach > 0, axis=1), n)  # lowest core index of component
    linked = neighbours & core[None, :]
    border_seed = np.where(linked, seed[None, :], n).min(axis=1)
    seed = np.where(core, seed, border_seed)
    return np.where(seed < n, seed, -1).astype(np.int64)


def silhouettes(distance: np.ndarray, labels: np.ndarray) -> np.ndarray:
    """Mean silhouette of each partition of one frame, on its precomputed distances.

    Args:
        distance: ``(N, N)`` distances (validated by the caller).
        labels: ``(M, N)`` integer labels, one partition per row (any values).

    Returns:
        ``(M,)`` the value of ``sklearn.metrics.silhouette_score(distance, labels[m],
        metric="precomputed")`` (a member alone in its cluster scores 0), or NaN where it is
        undefined (fewer than 2 or more than ``N - 1`` clusters). Computed for every row at
        once in NumPy: scikit-learn's function costs about 0.4 ms a call, the detector's
        whole budget; ``tests/test_group_adaptive.py`` checks the two agree.
    """
    lab = np.asarray(labels).reshape(-1, distance.shape[0])
    m, n = lab.shape
    onehot = np.zeros((m, n, n), dtype=np.float64)
    ranks = np.array([np.unique(row, return_inverse=True)[1].reshape(n) for row in lab]).reshape(m, n)
    onehot[np.arange(m)[:, None], np.arange(n)[None, :], ranks] = 1.0
    counts = onehot.sum(axis=1)  # (M, K): members of each cluster
    sums = np.einsum("ij,mjk->mik", distance, onehot)  # (M, N, K): distance of i to cluster k
    own = np.take_along_axis(counts, ranks, axis=1)  # (M, N): size of i's own cluster
    within = np.take_along_axis(sums, ranks[..., None], axis=2)[..., 0]
    a = within / np.maximum(own - 1.0, 1.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        mean_to = sums / counts[:, None, :]
    np.put_along_axis(mean_to, ranks[..., None], np.inf, axis=2)
    mean_to[np.broadcast_to(counts[:, None, :] == 0, mean_to.shape)] = np.inf
    b = mean_to.min(axis=2)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(own > 1.0, (b - a) / np.maximum(a, b), 0.0)
    s = np.nan_to_num(s, nan=0.0)  # a = b = 0: identical people, sklearn's 0 as well
    n_clusters = (counts > 0).sum(axis=1)
    return np.where((n_clusters >= 2) & (n_clusters <= n - 1), s.mean(axis=1), np.nan)


def adaptive_cuts(distance: np.ndarray, lower: float, upper: float) -> tuple[np.ndarray, np.ndarray]:
    """The cuts of a frame's average-linkage dendrogram between ``lower`` and ``upper``.

    Returns ``(cuts (M,), labels (M, N))``: the cut at ``min(lower, upper)``, then one at
    each distinct merge height in ``(lower, upper]``, each with its partition (SciPy's
    ``fcluster(criterion="distance")``: every merge at a mean distance up to the cut made).
    ``distance`` is validated by the caller and has at least two rows.
    """
    merged = linkage(squareform(distance, checks=False), method="average")
    low = min(lower, upper)
    heights = merged[:, 2]
    cuts = np.concatenate([[low], np.unique(heights[(heights > low) & (heights <= upper)])])
    labels = np.stack([fcluster(merged, t=c, criterion="distance") for c in cuts]).astype(np.int64)
    return cuts, labels


def pick_adaptive_cut(scores: np.ndarray, guard: float) -> int:
    """Index of the cut with the highest silhouette (:func:`silhouettes`), an undefined one
    (everyone alone, everyone together) scoring ``guard``; ties go to the lowest cut."""
    return int(np.argmax(np.where(np.isnan(scores), guard, scores)))


def _adaptive_cluster(distance: np.ndarray, upper: float, lower: float, guard: float) -> np.ndarray:
    cuts, labels = adaptive_cuts(distance, lower, upper)
    best = 0 if cuts.shape[0] == 1 else pick_adaptive_cut(silhouettes(distance, labels), guard)
    return _relabel(labels[best])


def _validate_adaptive(lower: float, guard: float) -> tuple[float, float]:
    low, g = float(lower), float(guard)
    if not (np.isfinite(low) and low >= 0.0):
        raise ValueError(f"lower must be a non-negative finite number, got {lower!r}")
    if not (np.isfinite(g) and -1.0 <= g <= 1.0):
        raise ValueError(f"guard must be a finite number in [-1, 1] (a silhouette), got {guard!r}")
    return low, g


def cluster(
    distance_matrix: np.ndarray,
    eps: float,
    min_samples: int = 2,
    *,
    backend: Backend = "sklearn",
    method: Method = "dbscan",
    positions: np.ndarray | None = None,
    orientations: np.ndarray | None = None,
    lower: float = ADAPTIVE_LOWER,
    guard: float = ADAPTIVE_GUARD,
) -> np.ndarray:
    """DBSCAN (or average linkage) on a precomputed distance matrix; every person gets a label.

    Args:
        distance_matrix: ``(N, N)`` non-negative, finite distances.
        eps: DBSCAN radius; ``i`` and ``j`` are neighbours when ``D[i, j] <= eps``.
        min_samples: points (the point itself included) within ``eps`` that make
            a core point; 2 means any neighbouring pair starts a group.
        backend: ``"sklearn"`` runs scikit-learn's ``DBSCAN(metric="precomputed")``;
            ``"numpy"`` runs an equivalent vectorised version (same partition),
            faster on the few-dozen-people frames of the data sets.
        method: ``"dbscan"`` (the paper's) or ``"average"``: average-linkage
            agglomerative clustering (SciPy), merging while the mean distance between
            two clusters is at most ``eps`` (``min_samples`` and ``backend`` unused);
            ``"fformation"``: :func:`~mgpi_agent.groups.fformation.fformation_cluster`
            (needs ``positions`` and ``orientations``, the frame the matrix is of);
            ``"adaptive"``: the average-linkage dendrogram cut per frame, at ``lower``
            or at a merge height up to ``eps``, wherever the frame's silhouette is highest
            (:func:`pick_adaptive_cut`; with ``eps <= lower``, average linkage at ``eps``).
        lower: ``method="adaptive"`` only: the lowest cut (:data:`ADAPTIVE_LOWER`).
        guard: ``method="adaptive"`` only: the score of everyone alone or together (:data:`ADAPTIVE_GUARD`).

    Returns:
        ``(N,)`` int64 labels in ``0..k-1`` by order of first appearance; people
        DBSCAN marks as noise get labels of their own (singleton groups).
    """
    d = _validate_distance_matrix(distance_matrix)
    e, m = _validate_eps(eps, min_samples)
    n = d.shape[0]
    if n <= 1:
        return np.zeros(n, dtype=np.int64)
    if method == "adaptive":
        low, g = _validate_adaptive(lower, guard)
        return _adaptive_cluster(d, e, low, g)
    if method == "average":
        merged = linkage(squareform(d, checks=False), method="average")
        return _relabel(fcluster(merged, t=e, criterion="distance").astype(np.int64))
    if method == "fformation":
        if positions is None or orientations is None:
            raise ValueError("method='fformation' needs the frame's positions and orientations")
        pos, ori = validate_frame(positions, orientations)
        if pos.shape[0] != n:
            raise ValueError(f"positions has {pos.shape[0]} people but distance_matrix is {n} x {n}")
        return fformation.fformation_cluster(d, pos, ori, e)
    if method != "dbscan":
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    if backend == "sklearn":
        raw = _dbscan_sklearn(d, e, m)
    elif backend == "numpy":
        raw = _dbscan_numpy(d, e, m)
    else:
        raise ValueError(f"backend must be 'sklearn' or 'numpy', got {backend!r}")
    return _relabel(np.asarray(raw))


def labels_to_groups(
    labels: np.ndarray,
    person_ids: Sequence[Hashable] | np.ndarray | None = None,
    min_size: int = 1,
) -> list[list]:
    """Labels -> groups (lists of ``person_ids``, default row indices), by label.

    Groups with fewer than ``min_size`` members are left out (``min_size=2``
    drops singletons; the metric drops them anyway).
    """
    lab = np.asarray(labels).reshape(-1)
    if person_ids is None:
        ids = np.arange(lab.shape[0])
    elif isinstance(person_ids, np.ndarray):
        ids = person_ids.reshape(-1)
    else:  # a list keeps its ids as given: [7, 2.5] is not [7.0, 2.5], nor ["1", 2] two strings
        values = person_ids.tolist() if hasattr(person_ids, "tolist") else list(person_ids)  # a tensor's too
        ids = np.empty(len(values), dtype=object)
        ids[:] = [v.item() if isinstance(v, np.generic) else v for v in values]  # NumPy scalars as Python ones
    if ids.shape[0] != lab.shape[0]:
        raise ValueError(f"person_ids has {ids.shape[0]} entries but labels has {lab.shape[0]}")
    if lab.shape[0] == 0:
        return []
    order = np.argsort(lab, kind="stable")
    values, starts = np.unique(lab[order], return_index=True)
    members = np.split(ids[order], starts[1:])
    return [m.tolist() for m in members if m.shape[0] >= min_size]


# --------------------------------------------------------------------------- detection


def resolve_default_gate(method: str | None = None) -> GateFunction:
    """The shipped gate a detector uses when given none.

    With no ``method`` or the default detector's own (average linkage), the default
    detector's gate (:func:`mgpi_agent.groups.gate.default_detector_gate`: the gate
    ensemble); with another method (DBSCAN, the paper's; ``"fformation"``; ``"adaptive"``)
    the shipped gate (:func:`mgpi_agent.groups.gate.default_gate`), with which their stored
    eps and thresholds were chosen.

    Raises:
        NoDefaultGateError: no default gate weights are installed.
    """
    gate = gate_module.default_detector_gate()
    stored = (getattr(gate, "metadata", None) or {}).get("default_detector") or {}
    if method is not None and method != stored.get("method"):
        return resolve_shipped_gate()
    return _installed(gate)


def resolve_shipped_gate() -> GateFunction:
    """The shipped single gate (:func:`mgpi_agent.groups.gate.default_gate`): the paper's
    detector's and the options', the file ``choose-threshold --replace-shipped`` rewrites.

    Raises:
        NoDefaultGateError: no default gate weights are installed.
    """
    return _installed(gate_module.default_gate())


def _installed(gate: GateFunction | None) -> GateFunction:
    if gate is None:
        raise NoDefaultGateError(
            f"no default gate weights are installed ({gate_module.DEFAULT_GATE_PATH} is missing): "
            "pass gate=... (a GateFunction, e.g. a trained KPM gate) or use "
            "GroupDetector.from_pose_only(eps) for the pose-only baseline"
        )
    return gate


def _default_eps(gate: GateFunction | None) -> float:
    """DBSCAN eps stored with a gate (chosen when it was trained), else the module default."""
    metadata = getattr(gate, "metadata", None) or {}
    return float(metadata.get("eps", DEFAULT_GATE_EPS))


def stores_threshold(gate: object, method: str | None = None) -> bool:
    """Whether :func:`stored_detector` reads ``gate``'s threshold for ``method`` from the gate
    itself or from a module constant chosen for that method on wide simulated scenes (rather
    than falling back to :data:`DEFAULT_GATE_EPS`, which was chosen for no gate)."""
    metadata = getattr(gate, "metadata", None) or {}
    stored = metadata.get("default_detector") or {}
    method = method or stored.get("method", "dbscan")
    return (stored.get("method") == method or method in ("fformation", "adaptive")
            or (method == "dbscan" and "eps" in metadata))


def stored_detector(gate: object, method: str | None = None) -> tuple[str, float]:
    """``(method, threshold)`` a gate's metadata recommends.

    A gate may store a default detector (``metadata["default_detector"] = {"method",
    "threshold"}``, written by ``mgpi groups choose-threshold``); otherwise, or when
    ``method="dbscan"`` is asked for, DBSCAN with the gate's stored ``eps`` (the paper's
    detector); ``"fformation"`` with no stored threshold gets the one chosen on wide simulated
    scenes (:data:`~mgpi_agent.groups.fformation.FFORMATION_THRESHOLD`), ``"adaptive"``
    :data:`ADAPTIVE_THRESHOLD` (also chosen there). Another method with
    no stored threshold gets :data:`DEFAULT_GATE_EPS`.
    """
    metadata = getattr(gate, "metadata", None) or {}
    stored = metadata.get("default_detector") or {}
    if method is None:
        method = stored.get("method", "dbscan")
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    if stored.get("method") == method:
        return method, float(stored["threshold"])
    if method == "fformation":
        return method, fformation.FFORMATION_THRESHOLD
    if method == "adaptive":
        return method, ADAPTIVE_THRESHOLD
    return method, _default_eps(gate) if method == "dbscan" else DEFAULT_GATE_EPS


def distance_function(gate: object, method: str | None = None) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
    """``(positions, orientations) -> (N, N)`` distances of a gate or a frame scorer.

    A :class:`GateFunction` gives :func:`gate_distance_matrix` (with
    ``method="fformation"``, the quantisation-aware distances of
    :class:`~mgpi_agent.groups.fformation.QuantisationAwareGate`); an object with a
    ``distance_matrix(positions, orientations)`` method (a scorer that looks at the whole
    frame, e.g. :class:`~mgpi_agent.groups.transfer.ContextScorer`) is used as is.
    """
    frame_scorer = getattr(gate, "distance_matrix", None)
    if callable(frame_scorer):
        return frame_scorer
    if method == "fformation":
        return fformation.QuantisationAwareGate(gate).distance_matrix

    def distances(positions: np.ndarray, orientations: np.ndarray) -> np.ndarray:
        return gate_distance_matrix(positions, orientations, gate)  # type: ignore[arg-type]

    return distances


def detect_groups(
    positions: np.ndarray,
    orientations: np.ndarray,
    gate: GateFunction | None = None,
    eps: float | None = None,
    min_samples: int = 2,
    *,
    backend: Backend = "sklearn",
    method: Method | None = None,
) -> np.ndarray:
    """Group labels of one frame: gate distances, then clustering.

    Args:
        positions: ``(N, 2)`` metres.
        orientations: ``(N,)`` radians (0 = +x, counter-clockwise).
        gate: a :class:`GateFunction` (or a frame scorer, :func:`distance_function`);
            ``None`` uses the shipped default gate (:func:`resolve_default_gate`).
        eps: the clustering threshold; ``None`` takes the one stored with the gate
            (:func:`stored_detector`).
        min_samples: see :func:`cluster`.
        backend: see :func:`cluster`.
        method: ``"dbscan"`` (the paper's), ``"average"``, ``"fformation"`` (the
            F-formation detector, :mod:`mgpi_agent.groups.fformation`) or ``"adaptive"``
            (a cut per frame, :func:`cluster`); ``None``: the gate's
            stored default detector (the shipped gate: average linkage, its threshold chosen
            on simulated scenes), else DBSCAN.

    Returns:
        ``(N,)`` int64 labels (see :func:`cluster`).

    Raises:
        ValueError: invalid inputs (naming the argument).
        NoDefaultGateError: ``gate`` is ``None`` and no default gate is installed.
    """
    if isinstance(gate, str):
        raise TypeError(f"gate must be a gate object (load_gate(path), NumpyKPMGate, GCFF(...)), not the string "
                        f"{gate!r}; the pose-only baseline is GroupDetector.from_pose_only()")
    pos, ori = validate_frame(positions, orientations)
    if pos.shape[0] <= 1:
        _validate_eps(DEFAULT_GATE_EPS if eps is None else eps, min_samples)
        return np.zeros(pos.shape[0], dtype=np.int64)
    if gate is None:
        gate = resolve_default_gate(method)
    method, stored = stored_detector(gate, method)
    eps = stored if eps is None else eps
    _validate_eps(eps, min_samples)
    return cluster(distance_function(gate, method)(pos, ori), eps, min_samples, backend=backend,
                   method=method, positions=pos, orientations=ori)


class GroupDetector:
    """A configured detector: ``detector(positions, orientations) -> labels``.

    Args:
        gate: a :class:`GateFunction` or a frame scorer (:func:`distance_function`);
            ``None`` resolves the package's default gate now (raising
            :class:`NoDefaultGateError` if none is installed).
        eps: clustering threshold; ``None``: the gate's stored one (:func:`stored_detector`).
        min_samples: see :func:`cluster`.
        backend: see :func:`cluster`.
        method: ``"dbscan"``, ``"average"``, ``"fformation"`` or ``"adaptive"``; ``None``: the
            gate's stored default.

    Use :meth:`from_pose_only` for the paper's pose-only baseline and :meth:`paper` for
    the paper's detector (DBSCAN).
    """

    def __init__(
        self,
        gate: GateFunction | None = None,
        eps: float | None = None,
        min_samples: int = 2,
        *,
        backend: Backend = "sklearn",
        method: Method | None = None,
        _pose_only: bool = False,
    ) -> None:
        if backend not in ("sklearn", "numpy"):
            raise ValueError(f"backend must be 'sklearn' or 'numpy', got {backend!r}")
        self.backend: Backend = backend
        self.pose_only = bool(_pose_only)
        self.gate: GateFunction | None = (
            None if self.pose_only else (gate if gate is not None else resolve_default_gate(method))
        )
        if self.pose_only:
            method = method or "dbscan"
            stored = DEFAULT_POSE_EPS
        else:
            method, stored = stored_detector(self.gate, method)
        self.method: Method = method  # type: ignore[assignment]
        self.eps, self.min_samples = _validate_eps(stored if eps is None else eps, min_samples)

    @classmethod
    def from_pose_only(
        cls, eps: float = DEFAULT_POSE_EPS, min_samples: int = 2, *, backend: Backend = "sklearn"
    ) -> GroupDetector:
        """The pose-only baseline: DBSCAN on :func:`pose_distance_matrix`."""
        return cls(None, eps, min_samples, backend=backend, _pose_only=True)

    @classmethod
    def paper(cls, gate: GateFunction | None = None, eps: float | None = None) -> GroupDetector:
        """The paper's detector: DBSCAN on gate distances (default: the shipped gate and
        its DBSCAN eps chosen on simulated episodes)."""
        return cls(gate, eps, method="dbscan")

    def distance_matrix(self, positions: np.ndarray, orientations: np.ndarray) -> np.ndarray:
        """The ``(N, N)`` distance matrix this detector clusters."""
        pos, ori = validate_frame(positions, orientations)
        if self.pose_only:
            return pose_distance_matrix(pos)
        return distance_function(self.gate, self.method)(pos, ori)

    def __call__(self, positions: np.ndarray, orientations: np.ndarray) -> np.ndarray:
        """``(N,)`` labels of one frame (see :func:`cluster`)."""
        pos, ori = validate_frame(positions, orientations)
        return cluster(
            self.distance_matrix(pos, ori),
            self.eps,
            self.min_samples,
            backend=self.backend,
            method=self.method,
            positions=pos,
            orientations=ori,
        )

    def groups(
        self,
        positions: np.ndarray,
        orientations: np.ndarray,
        person_ids: Sequence[Hashable] | np.ndarray | None = None,
    ) -> list[list]:
        """Groups of one frame as lists of ``person_ids`` (singletons included; ids are
        matched as text, so a repeated one is refused)."""
        if person_ids is not None:
            texts = [str(person) for person in np.asarray(person_ids, dtype=object).reshape(-1)]
            if len(set(texts)) < len(texts):
                repeated = next(t for t in texts if texts.count(t) > 1)
                raise ValueError(f"person_ids repeats the id {repeated!r}: each person of a frame needs an id of "
                                 "their own")
        return labels_to_groups(self(positions, orientations), person_ids)

    def __repr__(self) -> str:
        kind = "pose_only" if self.pose_only else f"gate={self.gate!r}"
        return f"GroupDetector({kind}, method={self.method!r}, eps={self.eps}, min_samples={self.min_samples})"


def pick_threshold(candidates: Sequence[float] | np.ndarray, f1: np.ndarray) -> float:
    """The candidate with the best F1; among ties the (lower) median one in increasing
    order, away from the edges of the best plateau."""
    cands = np.asarray(candidates, dtype=np.float64).reshape(-1)
    best = np.flatnonzero(np.isclose(f1, np.max(f1), rtol=0.0, atol=1e-12))
    tied = best[np.argsort(cands[best], kind="stable")]
    return float(cands[tied[(tied.shape[0] - 1) // 2]])


def sweep_thresholds(
    distance_matrices: Sequence[np.ndarray],
    truth_groups: Sequence[Sequence[Sequence[Hashable]]],
    candidates: Sequence[float] | np.ndarray,
    tolerance: float = TOLERANCE_ALL,
    *,
    person_ids: Sequence[Sequence[Hashable] | np.ndarray] | None = None,
    min_samples: int = 2,
    backend: Backend = "numpy",
    method: Method = "dbscan",
    geometry: Sequence[tuple[np.ndarray, np.ndarray]] | None = None,
) -> np.ndarray:
    """F1 of each candidate radius (or linkage threshold) on the given frames.

    The one search of the package: every choice of eps (label-free on simulated frames,
    cross-validated, best on the scored frames) goes through it.

    Args:
        distance_matrices: per frame, its ``(N, N)`` distance matrix.
        truth_groups: per frame, its true groups, written with ``person_ids`` (default:
            row indices of that frame's matrix).
        candidates: radii to try (positive).
        tolerance: the metric's ``T``.
        person_ids: per frame, the ids of its rows.
        min_samples, backend, method: see :func:`cluster`.
        geometry: per frame, its ``(positions, orientations)`` (``method="fformation"``).
    """
    cands = np.asarray(candidates, dtype=np.float64).reshape(-1)
    if cands.size == 0:
        raise ValueError("candidates must not be empty")
    if len(distance_matrices) != len(truth_groups):
        raise ValueError(
            f"distance_matrices has {len(distance_matrices)} frames but truth_groups has "
            f"{len(truth_groups)}"
        )
    matrices = [_validate_distance_matrix(d) for d in distance_matrices]
    ids = [None] * len(matrices) if person_ids is None else list(person_ids)
    frames = [(None, None)] * len(matrices) if geometry is None else list(geometry)
    f1 = np.empty(cands.shape[0], dtype=np.float64)
    for k, eps in enumerate(cands):
        detected = [
            labels_to_groups(cluster(d, eps, min_samples, backend=backend, method=method,
                                     positions=g[0], orientations=g[1]), i)
            for d, i, g in zip(matrices, ids, frames, strict=True)
        ]
        f1[k] = score_frames(detected, truth_groups, tolerance).f1
    return f1


def choose_eps(
    distance_matrices: Sequence[np.ndarray],
    truth_groups: Sequence[Sequence[Sequence[int]]],
    candidates: Sequence[float] | np.ndarray,
    tolerance: float = TOLERANCE_ALL,
    min_samples: int = 2,
    *,
    backend: Backend = "sklearn",
    method: Method = "dbscan",
) -> tuple[float, np.ndarray]:
    """The DBSCAN radius with the best F1 on the given frames (:func:`sweep_thresholds`,
    then :func:`pick_threshold`).

    Use it on simulated frames (whose groups the simulator knows) for the
    label-free protocol, or on the test frames themselves for a labelled upper
    bound. ``truth_groups`` are lists of row indices of each frame's matrix.

    Returns:
        ``(best_eps, f1)`` with ``f1[k]`` the F1 of ``candidates[k]``.
    """
    f1 = sweep_thresholds(distance_matrices, truth_groups, candidates, tolerance,
                          min_samples=min_samples, backend=backend, method=method)
    return pick_threshold(candidates, f1), f1
