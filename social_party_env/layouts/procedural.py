"""Procedurally generated party scenes: F-formations, singletons, neighbouring groups.

Layout ``k`` of ``ProceduralLayouts(n_layouts, seed, params)`` is drawn from
``np.random.default_rng([seed, k])`` only, so it is the same on every call and every
machine, independent of the order of access, and never touches global random state.

A scene (all lengths in metres, angles in radians):

1. ``n ~ U{min_people..max_people}`` people are split into groups whose sizes are drawn
   from ``group_size_weights`` (sizes 1, 2, ...; size 1 = a singleton), at least
   ``min_formations`` of them with two or more people.
2. Each F-formation is an arrangement of its members on a circle around a shared
   o-space centre, everyone facing the centre: pairs are *vis-a-vis* (180 degrees apart),
   *L-shaped* (90 degrees) or *side-by-side* (60 degrees, converging gazes); groups of 3+
   are evenly spaced *circles* or *horseshoes* (spread over 180-270 degrees). The
   o-space radius follows from the spacing of neighbouring members, so it grows with the
   group size (``r = s / (2 sin(pi/m))`` for a circle of ``m``).
3. Groups are placed largest first. With probability ``p_adjacent`` a group (or
   singleton) is put next to one already placed, *back to back* with one of its members:
   the new group's nearest member stands ``U(adjacent_gap)`` behind that member, both
   facing away from each other. Otherwise it goes anywhere in a room of
   ``n / density`` square metres. Candidates closer than ``min_distance`` to anyone
   already placed are rejected.
4. Position noise (``position_noise``) and orientation noise (``orientation_noise``) are
   added; singletons face away from the group they stand next to, or anywhere.
   Everyone is shifted so the scene's bounding box starts at ``(margin, margin)``, and
   the row order is shuffled.

The defaults are calibrated on the public data sets (Coffee Break and Cocktail Party,
in metres with the scales of :mod:`social_party_env.layouts.datasets`) with
``python -m social_party_env.layouts.statistics``; see ``docs/layouts.md``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from social_party_env.layouts.layout import Layout

__all__ = ["VARIETIES", "ProceduralLayouts", "ProceduralParams", "draw_wide_params", "generate_layout"]

_PAIR_SEPARATIONS = np.array([np.pi, np.pi / 2, np.pi / 3])  # vis-a-vis, L-shape, side-by-side
_ADJACENT_DIRECTION_NOISE = 0.3  # rad: spread of the direction a neighbour is placed in


@dataclass(frozen=True)
class ProceduralParams:
    """Parameters of the procedural scenes (units in brackets).

    Attributes:
        min_people: fewest people in a scene [people].
        max_people: most people in a scene [people]; also the source's ``max_agents``.
        group_size_weights: relative frequency of each group size 1, 2, 3, ... when
            groups are drawn [unitless weights, one per size; size 1 = singleton].
        min_formations: fewest groups of two or more people per scene [groups].
        pair_distance: mean and standard deviation of the distance between the two
            members of a pair [m, m].
        pair_distance_range: the pair distance is clipped to this range [m, m].
        pair_arrangement_weights: relative frequency of vis-a-vis, L-shaped and
            side-by-side pairs [unitless weights].
        member_spacing: mean and standard deviation of the distance between
            neighbouring members of a group of 3+ [m, m].
        member_spacing_range: the spacing is clipped to this range [m, m].
        p_horseshoe: probability that a group of 3+ is a horseshoe rather than a full
            circle [probability].
        horseshoe_span: range of the angle a horseshoe's members spread over [rad, rad].
        angular_jitter: standard deviation of each member's angle around the o-space
            centre, as a fraction of the angular step between members [fraction].
        position_noise: standard deviation of the Gaussian noise on each coordinate [m].
        orientation_noise: standard deviation of the Gaussian noise on the orientation of
            a group member [rad].
        singleton_orientation_noise: standard deviation of the noise on the orientation
            of a singleton standing back to back with a group (facing away from it) [rad].
        p_adjacent: probability that a group or singleton is placed back to back next to
            one already placed, rather than anywhere in the room [probability].
        adjacent_gap: range of the distance between the two people standing back to back
            between neighbouring groups [m, m].
        density: people per square metre of the room groups are scattered in when not
            placed adjacent; the room is a square of side ``sqrt(n / density)`` [1/m^2].
        min_distance: smallest distance between any two people (no overlapping bodies) [m].
        margin: the scene's bounding box starts at ``(margin, margin)`` [m].
        max_tries: candidate placements tried per group before the room is enlarged
            [tries].
        p_singleton_faces_group: probability that a singleton placed back to back next to
            a group turns to face it instead (someone alone looking on, a hard case for a
            detector) [probability]; 0 in the default scenes, so that they draw nothing
            for it.
    """

    min_people: int = 5
    max_people: int = 14
    group_size_weights: tuple[float, ...] = (0.38, 0.28, 0.17, 0.06, 0.05, 0.06)
    min_formations: int = 1
    pair_distance: tuple[float, float] = (0.86, 0.21)
    pair_distance_range: tuple[float, float] = (0.55, 1.5)
    pair_arrangement_weights: tuple[float, float, float] = (0.35, 0.35, 0.30)
    member_spacing: tuple[float, float] = (0.80, 0.14)
    member_spacing_range: tuple[float, float] = (0.55, 1.25)
    p_horseshoe: float = 0.35
    horseshoe_span: tuple[float, float] = (np.pi, 1.5 * np.pi)
    angular_jitter: float = 0.12
    position_noise: float = 0.04
    orientation_noise: float = 0.75
    singleton_orientation_noise: float = 0.8
    p_adjacent: float = 0.7
    adjacent_gap: tuple[float, float] = (0.65, 1.6)
    density: float = 0.45
    min_distance: float = 0.4
    margin: float = 0.5
    max_tries: int = 24
    p_singleton_faces_group: float = 0.0
    _size_probs: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not 1 <= self.min_people <= self.max_people:
            raise ValueError(
                f"need 1 <= min_people <= max_people, got {self.min_people}, {self.max_people}"
            )
        w = np.asarray(self.group_size_weights, dtype=np.float64)
        if w.ndim != 1 or w.size < 1 or (w < 0).any() or w.sum() <= 0:
            raise ValueError("group_size_weights must be non-negative with a positive sum")
        if self.min_formations > 0 and w[1:].sum() <= 0:
            raise ValueError("min_formations > 0 needs a positive weight for a size >= 2")
        if self.min_formations * 2 > self.min_people:
            raise ValueError("min_formations * 2 must not exceed min_people")
        pw = np.asarray(self.pair_arrangement_weights, dtype=np.float64)
        if pw.shape != (3,) or (pw < 0).any() or pw.sum() <= 0:
            raise ValueError("pair_arrangement_weights needs 3 non-negative weights")
        for name in ("pair_distance_range", "member_spacing_range", "adjacent_gap"):
            lo, hi = getattr(self, name)
            if not 0 < lo <= hi:
                raise ValueError(f"{name} must be a range 0 < low <= high, got {(lo, hi)}")
        if self.pair_distance_range[0] < self.min_distance:
            raise ValueError("pair_distance_range must start at or above min_distance")
        if self.member_spacing_range[0] < self.min_distance:
            raise ValueError("member_spacing_range must start at or above min_distance")
        if self.adjacent_gap[0] < self.min_distance:
            raise ValueError("adjacent_gap must start at or above min_distance")
        if self.density <= 0 or self.min_distance < 0 or self.max_tries < 1:
            raise ValueError("density > 0, min_distance >= 0 and max_tries >= 1 are required")
        for name in ("p_horseshoe", "p_adjacent", "p_singleton_faces_group"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must be a probability")
        object.__setattr__(self, "_size_probs", w / w.sum())


def _group_sizes(rng: np.random.Generator, n: int, p: ProceduralParams) -> list[int]:
    probs = p._size_probs
    sizes: list[int] = []
    left = n
    while left > 0:
        need_formation = sum(s >= 2 for s in sizes) < p.min_formations
        top = min(left, probs.size)
        w = probs[:top].copy()
        if need_formation and top >= 2:
            w[0] = 0.0
        if w.sum() <= 0:  # only sizes larger than what is left have weight
            w = np.ones(top)
        size = int(rng.choice(top, p=w / w.sum())) + 1
        sizes.append(size)
        left -= size
    return sizes


def _formation(
    rng: np.random.Generator, m: int, p: ProceduralParams
) -> tuple[np.ndarray, np.ndarray, float]:
    """Members of an F-formation around the origin: positions, angles, o-space radius."""
    if m == 1:
        return np.zeros((1, 2)), np.zeros(1), 0.0
    if m == 2:
        weights = np.asarray(p.pair_arrangement_weights, dtype=np.float64)
        kind = rng.choice(3, p=weights / weights.sum())
        sep = _PAIR_SEPARATIONS[kind]
        d = np.clip(rng.normal(*p.pair_distance), *p.pair_distance_range)
        radius = d / (2.0 * np.sin(sep / 2.0))
        angles = np.array([0.0, sep])
        step = sep
    else:
        s = np.clip(rng.normal(*p.member_spacing), *p.member_spacing_range)
        if rng.random() < p.p_horseshoe:
            span = rng.uniform(*p.horseshoe_span)
            step = span / (m - 1)
        else:
            step = 2.0 * np.pi / m
        radius = s / (2.0 * np.sin(step / 2.0))
        angles = step * np.arange(m)
    angles = angles + rng.normal(0.0, p.angular_jitter * min(step, np.pi / 2), size=m)
    angles = angles + rng.uniform(0.0, 2.0 * np.pi)
    pos = radius * np.stack([np.cos(angles), np.sin(angles)], axis=1)
    return pos, angles, float(radius)


def _rotate(points: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """``(k, m, 2)``: the ``(m, 2)`` points rotated by each of the ``(k,)`` angles."""
    cos, sin = np.cos(angles)[:, None], np.sin(angles)[:, None]
    x, y = points[None, :, 0], points[None, :, 1]
    return np.stack([cos * x - sin * y, sin * x + cos * y], axis=-1)


def generate_layout(
    rng: np.random.Generator, params: ProceduralParams, index: int = 0, name: str = "procedural"
) -> Layout:
    """One procedural scene drawn from ``rng`` (see the module docstring)."""
    p = params
    n = int(rng.integers(p.min_people, p.max_people + 1))
    sizes = sorted(_group_sizes(rng, n, p), reverse=True)
    room = float(np.sqrt(n / p.density))
    min_d2 = p.min_distance**2

    placed_pos = np.empty((0, 2))
    placed_gid = np.empty(0, dtype=np.int64)
    placed_centre = np.empty((0, 2))  # o-space centre of each placed person's group
    orientations: list[np.ndarray] = []
    for g, m in enumerate(sizes):
        for _round in range(1000):
            # a fresh formation each round, so a jitter that squeezes two members
            # together cannot block the loop; the room grows after each failed round
            local, angles, _ = _formation(rng, m, p)
            facing = angles + np.pi + rng.normal(0.0, p.orientation_noise, size=m)
            if m == 1:
                facing = rng.uniform(0.0, 2.0 * np.pi, size=1)
            k = p.max_tries
            adjacent = placed_pos.shape[0] > 0 and rng.random() < p.p_adjacent
            if adjacent:
                # back to back with a random placed person: go outward from their centre
                anchor = rng.integers(placed_pos.shape[0], size=k)
                out = placed_pos[anchor] - placed_centre[anchor]
                norm = np.linalg.norm(out, axis=1, keepdims=True)
                rand_dir = rng.normal(size=(k, 2))
                out = np.where(norm > 1e-9, out, rand_dir)
                out /= np.linalg.norm(out, axis=1, keepdims=True)
                out_angle = np.arctan2(out[:, 1], out[:, 0]) + rng.normal(
                    0.0, _ADJACENT_DIRECTION_NOISE, size=k
                )
                out = np.stack([np.cos(out_angle), np.sin(out_angle)], axis=1)
                gap = rng.uniform(*p.adjacent_gap, size=k)
                near = placed_pos[anchor] + gap[:, None] * out  # the back-to-back member
                # rotate the formation so that its member 0 stands at `near` on the side of
                # its o-space towards the anchor, facing away from it (back to back)
                rot = out_angle + np.pi - angles[0]
                rotated = _rotate(local, rot)
                centre = near - rotated[:, 0, :]
                cand = centre[:, None, :] + rotated
                cand_facing = facing[None, :] + rot[:, None]
                if m == 1:
                    cand_facing = out_angle[:, None] + rng.normal(
                        0.0, p.singleton_orientation_noise, size=(k, 1)
                    )
                    if p.p_singleton_faces_group > 0 and rng.random() < p.p_singleton_faces_group:
                        cand_facing = cand_facing + np.pi  # looking on, towards the group
            else:
                rot = rng.uniform(0.0, 2.0 * np.pi, size=k)
                rotated = _rotate(local, rot)
                centre = rng.uniform(0.0, room, size=(k, 2))
                cand = centre[:, None, :] + rotated
                cand_facing = facing[None, :] + rot[:, None]
            cand = cand + rng.normal(0.0, p.position_noise, size=cand.shape)
            if placed_pos.shape[0]:
                d2 = ((cand[:, :, None, :] - placed_pos[None, None, :, :]) ** 2).sum(-1)
                ok = (d2 >= min_d2).all(axis=(1, 2))
            else:
                ok = np.ones(k, dtype=bool)
            if m > 1:  # noise must not push members of the group into each other
                inner = ((cand[:, :, None, :] - cand[:, None, :, :]) ** 2).sum(-1)
                inner += np.eye(m)[None] * (min_d2 + 1.0)
                ok &= (inner >= min_d2).all(axis=(1, 2))
            hits = np.flatnonzero(ok)
            if hits.size:
                j = int(hits[0])
                placed_pos = np.concatenate([placed_pos, cand[j]])
                placed_gid = np.concatenate([placed_gid, np.full(m, g, dtype=np.int64)])
                placed_centre = np.concatenate([placed_centre, np.repeat(centre[j : j + 1], m, 0)])
                orientations.append(cand_facing[j])
                break
            room *= 1.15  # crowded: give the scattered placements more room
        else:  # pragma: no cover - the room grows without bound, so this never happens
            raise RuntimeError(f"could not place a group of {m} in procedural layout {index}")

    orient = np.concatenate(orientations)
    orient = np.mod(orient, 2.0 * np.pi)
    positions = placed_pos - placed_pos.min(axis=0) + p.margin
    order = rng.permutation(n)
    return Layout(
        positions=positions[order],
        orientations=orient[order],
        group_ids=placed_gid[order],
        source=name,
        index=index,
        person_ids=np.arange(n, dtype=np.int64),
    )


VARIETIES: tuple[str, ...] = ("default", "wide")
"""Kinds of procedural scenes: ``default`` (one calibrated :class:`ProceduralParams` for
every scene) and ``wide`` (each scene draws its own parameters, :func:`draw_wide_params`)."""

WIDE_MAX_PEOPLE = 20
_QUANTISATIONS = (0, 8, 4)  # orientation directions of a wide scene (0: continuous)
_QUANTISATION_PROBS = (0.5, 0.25, 0.25)


def draw_wide_params(rng: np.random.Generator) -> tuple[ProceduralParams, int]:
    """Parameters of one ``wide`` scene, and its orientation quantisation (0, 8 or 4).

    Each scene draws what real recordings vary in, instead of one calibration: 3 to 20
    people, an overall size (every distance x 0.75 to 1.6), group sizes 1 to 8 in a random mix (Dirichlet weights), spacing of members,
    density, orientation noise, how often groups and people alone stand close to
    others (and whether someone alone looks on), and orientations continuous or
    quantised to 8 or 4 directions (as some annotations are).
    """
    n = int(rng.integers(3, WIDE_MAX_PEOPLE + 1))
    # one size for the whole scene (how far apart people stand, recordings and
    # annotators differ), times the spread of each quantity within it
    size = float(np.exp(rng.uniform(np.log(0.75), np.log(1.6))))
    min_distance = size * float(rng.uniform(0.3, 0.45))
    low = max(0.45 * size, min_distance)
    gap_low = float(rng.uniform(low, 0.9 * size))
    params = ProceduralParams(
        min_people=n,
        max_people=n,
        group_size_weights=tuple(rng.dirichlet(np.ones(8))),
        pair_distance=(size * float(rng.uniform(0.6, 1.2)), size * float(rng.uniform(0.05, 0.25))),
        pair_distance_range=(low, 1.8 * size),
        member_spacing=(size * float(rng.uniform(0.55, 1.1)), size * float(rng.uniform(0.05, 0.2))),
        member_spacing_range=(low, 1.6 * size),
        p_horseshoe=float(rng.uniform(0.0, 0.7)),
        angular_jitter=float(rng.uniform(0.05, 0.25)),
        position_noise=size * float(rng.uniform(0.0, 0.08)),
        orientation_noise=float(rng.uniform(0.05, 1.4)),
        singleton_orientation_noise=float(rng.uniform(0.2, 1.5)),
        p_adjacent=float(rng.uniform(0.1, 0.9)),
        adjacent_gap=(gap_low, gap_low + size * float(rng.uniform(0.3, 1.2))),
        density=float(rng.uniform(0.15, 1.0)) / size**2,
        min_distance=min_distance,
        p_singleton_faces_group=float(rng.uniform(0.0, 0.5)),
    )
    directions = int(rng.choice(_QUANTISATIONS, p=_QUANTISATION_PROBS))
    return params, directions


def _quantised(layout: Layout, directions: int) -> Layout:
    if directions == 0:
        return layout
    step = 2.0 * np.pi / directions
    orientations = np.mod(np.round(layout.orientations / step) * step, 2.0 * np.pi)
    return Layout(layout.positions, orientations, layout.group_ids, layout.source, layout.index,
                  layout.person_ids)


class ProceduralLayouts:
    """A :class:`LayoutSource` of ``n_layouts`` procedural party scenes.

    Layout ``k`` is generated from ``np.random.default_rng([seed, k])`` on every access
    (deterministic; nothing is stored). ``max_agents`` is ``params.max_people``.

    ``variety="wide"`` draws each scene's own parameters first (:func:`draw_wide_params`;
    ``params`` is then unused, the source is named ``procedural-wide`` and ``max_agents``
    is 20); the default scenes are unchanged by it.
    """

    name: str = "procedural"

    def __init__(
        self,
        n_layouts: int = 10_000,
        seed: int = 0,
        params: ProceduralParams | None = None,
        variety: str = "default",
    ) -> None:
        if variety not in VARIETIES:
            raise ValueError(f"variety must be one of {VARIETIES}, got {variety!r}")
        if int(n_layouts) < 1:
            raise ValueError(f"n_layouts must be >= 1, got {n_layouts}")
        if int(seed) < 0:
            raise ValueError(f"seed must be a non-negative integer, got {seed}")
        self.n_layouts = int(n_layouts)
        self.seed = int(seed)
        self.params = ProceduralParams() if params is None else params
        self.variety = variety
        self.name = "procedural" if variety == "default" else f"procedural-{variety}"

    def __repr__(self) -> str:
        extra = "" if self.variety == "default" else f", variety={self.variety!r}"
        return f"ProceduralLayouts(n_layouts={self.n_layouts}, seed={self.seed}{extra})"

    def __len__(self) -> int:
        return self.n_layouts

    def __getitem__(self, index: int) -> Layout:
        index = int(index)
        if not 0 <= index < self.n_layouts:
            raise IndexError(
                f"layout index {index} out of range for {self.name!r} ({self.n_layouts} layouts)"
            )
        rng = np.random.default_rng([self.seed, index])
        if self.variety == "wide":
            params, directions = draw_wide_params(rng)
            return _quantised(generate_layout(rng, params, index=index, name=self.name), directions)
        return generate_layout(rng, self.params, index=index, name=self.name)

    @property
    def max_agents(self) -> int:
        return WIDE_MAX_PEOPLE if self.variety == "wide" else self.params.max_people
