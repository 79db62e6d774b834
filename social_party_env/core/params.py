"""Parameters of the world's rules and of the scripted expert (units in each field)."""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

from social_party_env.core.actions import SCENARIO_ACTIONS, n_actions

#: Gaze shift per step by scenario, from the authors' public simulator.
DEFAULT_GAZE_SHIFT = {"static": 0.5, "dynamic": 0.2}

#: The expert's rule sets: ``"paper"`` (the authors' public simulator, rule for rule; the
#: default) and ``"attentive"`` (this project's alternative). See ``docs/fidelity.md``.
RULE_SETS = ("paper", "attentive")

#: Rule-set defaults of the fields that default to ``None``. The authors simulate in the
#: data sets' units; their distances are converted at 100 units per metre (the Cocktail
#: Party's centimetres, ``docs/fidelity.md``): a 5-unit step is 0.05 m, a 20-unit repulsion
#: radius 0.2 m.
_RULE_DEFAULTS = {
    "paper": {"walk_speed_m": 0.05, "personal_space_m": 0.2},
    "attentive": {"walk_speed_m": 0.15, "personal_space_m": 0.5},
}


#: Each numeric field's kind and range: (int or float, lowest value, whether the lowest
#: itself is refused, highest value or None). ``None`` values (rule-set defaults) pass.
_FIELD_RANGES: dict[str, tuple[type, float, bool, float | None]] = {
    "speak_steps": (float, 0.0, True, None),
    "response_delay_steps": (float, 0.0, True, None),
    "respond_steps": (float, 0.0, True, None),
    "duration_noise": (float, 0.0, False, 1.0),
    "distraction_onset_steps": (int, 1, False, None),
    "p_distract": (float, 0.0, False, 1.0),
    "p_move": (float, 0.0, False, 1.0),
    "min_group_to_leave": (int, 1, False, None),
    "gaze_shift": (float, 0.0, True, 1.0),
    # a person walks a few centimetres a step; a metre a step leaves the scene's bounds in a few steps
    "walk_speed_m": (float, 0.0, True, 1.0),
    "arrive_distance_m": (float, 0.0, True, None),
    "join_distance_m": (float, 0.0, True, None),
    "personal_space_m": (float, 0.0, True, None),
    "p_keep_home_gaze": (float, 0.0, False, 1.0),
    "p_look_offset": (float, 0.0, False, 1.0),
    "look_offset_m": (float, 0.0, False, None),
    "look_ahead_m": (float, 0.0, True, None),
    "lone_join_distance_m": (float, 0.0, True, None),
    "min_join_radius_m": (float, 0.0, False, None),
    "distraction_distance_m": (float, 0.0, True, None),
    "observable_steps": (int, 1, False, None),
}


def _check_field(name: str, value: object, kind: type, low: float, low_open: bool, high: float | None) -> None:
    """``TypeError`` / ``ValueError`` naming the field unless ``value`` is of ``kind`` and in range."""
    if value is None and name in ("gaze_shift", "walk_speed_m", "personal_space_m"):
        return
    whole = isinstance(value, numbers.Integral) and not isinstance(value, bool)
    if not (whole if kind is int else (whole or isinstance(value, numbers.Real) and not isinstance(value, bool))):
        wanted = "a whole number" if kind is int else "a number"
        raise TypeError(f"WorldParams.{name} must be {wanted}, got {value!r} ({type(value).__name__})")
    if not math.isfinite(value):  # NaN, and inf, which no duration or distance can be
        raise ValueError(f"WorldParams.{name} must be a finite number, got {value!r}")
    below = value <= low if low_open else value < low
    if below or (high is not None and value > high):
        left = "(" if low_open else "["
        right = f"{high:g}]" if high is not None else "inf)"  # finite values: inf itself is refused above
        raise ValueError(f"WorldParams.{name} must be in {left}{low:g}, {right}, got {value!r}")


@dataclass(frozen=True)
class WorldParams:
    """Everything that parameterises the world and the expert; immutable.

    Durations are in simulation steps; distances in metres; probabilities per step.
    The defaults are the constants of the authors' public simulator (speaking turn 10,
    response delay 4, distraction onset 5, p(distract) 0.05, p(move) 0.1, duration
    noise 0.1, gaze shift 0.5 static / 0.2 dynamic); ``rules`` picks the rule set that
    uses them. Fields marked *attentive* or *paper* are read by that rule set only.
    """

    scenario: str = "static"
    """``"static"`` (6 actions, nobody walks) or ``"dynamic"`` (adds ``MOVING``)."""
    rules: str = "paper"
    """The expert's rule set: ``"paper"`` (the authors' simulator) or ``"attentive"``."""
    speak_steps: float = 10.0
    """Mean length of a speaking turn before the speaker addresses someone (steps)."""
    response_delay_steps: float = 4.0
    """Mean time an addressee waits after being addressed before it responds (steps;
    *attentive*: the time the addresser keeps addressing)."""
    respond_steps: float = 2.0
    """*attentive*: mean time the addressee spends RESPONDING before it takes the turn
    (steps; under *paper* responding lasts one step)."""
    duration_noise: float = 0.1
    """Noise of every drawn duration. *paper*: the standard deviation in steps,
    ``max(ceil(N(mean, noise)), 1)``; *attentive*: relative, ``round(mean * (1 + noise * N(0, 1)))``, at least 1."""
    distraction_onset_steps: int = 5
    """A listener can become distracted only after this many steps: *paper* static, of
    the speaker's current stretch of speaking; *paper* dynamic, since its group's last
    change of speaker; *attentive*, of its own listening."""
    p_distract: float = 0.05
    """Per-step probability that an eligible listener becomes DISTRACTED."""
    p_move: float = 0.1
    """Dynamic scenario: per-step probability that a distracted member of a group of at least
    ``min_group_to_leave`` participants starts MOVING to another group."""
    min_group_to_leave: int = 3
    """Smallest group (participants, the mover included) that a distracted member may leave."""
    gaze_shift: float | None = None
    """Fraction of the way the gaze turns toward its target each step, in (0, 1]; ``None`` picks
    0.5 (static) or 0.2 (dynamic)."""
    walk_speed_m: float | None = None
    """Distance a MOVING agent covers per step (metres); ``None``: 0.05 *paper*, 0.15 *attentive*."""
    arrive_distance_m: float = 0.2
    """*attentive*: a mover joins its target group when this close to its joining spot (metres)."""
    join_distance_m: float = 0.5
    """*paper*: a mover joins its target group when this close to the group's centre (metres)."""
    personal_space_m: float | None = None
    """Movers are pushed away from anyone closer than this (metres); ``None``: 0.2 *paper*, 0.5 *attentive*."""
    p_keep_home_gaze: float = 0.5
    """*paper*, static: at a change of speaker the group looks back along the layout's gazes
    with this probability, else along one shared random direction."""
    p_look_offset: float = 0.9
    """*paper*, dynamic: at a change of speaker the group's look-at points move by one shared
    random offset with this probability."""
    look_offset_m: float = 0.5
    """*paper*, dynamic: that offset is uniform in ``[-look_offset_m, look_offset_m]^2`` (metres)."""
    look_ahead_m: float = 0.01
    """*paper*: at reset everyone looks at a point this far along its layout gaze, and an
    invisible partner stands within this distance of its person (metres; 1 unit)."""
    lone_join_distance_m: float = 0.8
    """Distance at which a mover stands from a lone person it joins (metres)."""
    min_join_radius_m: float = 0.4
    """Smallest distance from a group's centre at which a mover stands (metres)."""
    distraction_distance_m: float = 2.0
    """A distracted agent looks at a point this far away, away from its group (metres)."""
    observable_steps: int = 15
    """*paper*: how far back the rules that only other policies than the expert reach may look
    (steps; the env's default history H): an addressee that has not responded this many steps
    after being addressed no longer responds (the address has left its window), and when nobody
    talks, time in the current action counts up to this many steps (longer ties, broken at
    random). The expert never reaches either (its addressees wait 4-5 steps, and some member
    always talks), so its episodes do not depend on it; a decentralised learner can only follow
    rules of what it observes (docs/closed_loop.md)."""

    def __post_init__(self) -> None:
        for name in ("scenario", "rules"):
            if not isinstance(getattr(self, name), str):
                raise TypeError(f"WorldParams.{name} must be a string, got {getattr(self, name)!r}")
        n_actions(self.scenario)  # validates the scenario name
        if self.rules not in RULE_SETS:
            raise ValueError(f"unknown rules {self.rules!r}: expected one of {RULE_SETS}")
        for name, (kind, low, low_open, high) in _FIELD_RANGES.items():
            _check_field(name, getattr(self, name), kind, low, low_open, high)

    @property
    def n_actions(self) -> int:
        return len(SCENARIO_ACTIONS[self.scenario])

    @property
    def shift(self) -> float:
        """The gaze shift in force."""
        return DEFAULT_GAZE_SHIFT[self.scenario] if self.gaze_shift is None else self.gaze_shift

    @property
    def walk_speed(self) -> float:
        """The walking speed in force (metres per step)."""
        return _RULE_DEFAULTS[self.rules]["walk_speed_m"] if self.walk_speed_m is None else self.walk_speed_m

    @property
    def personal_space(self) -> float:
        """The movers' personal-space radius in force (metres)."""
        return _RULE_DEFAULTS[self.rules]["personal_space_m"] if self.personal_space_m is None else self.personal_space_m
