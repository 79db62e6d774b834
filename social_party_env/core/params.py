"""Parameters of the world's rules and of the scripted expert (units in each field)."""

from __future__ import annotations

from dataclasses import dataclass

from social_party_env.core.actions import SCENARIO_ACTIONS, n_actions

#: Gaze shift per step by scenario, from the authors' public simulator.
DEFAULT_GAZE_SHIFT = {"static": 0.5, "dynamic": 0.2}


@dataclass(frozen=True)
class WorldParams:
    """Everything that parameterises the world and the expert; immutable.

    Durations are in simulation steps; distances in metres; probabilities per step.
    The defaults are the calibration facts of the authors' public simulator
    (speak 10, respond 4, onset 5, p(distract) 0.05, p(move) 0.1, noise 0.1,
    gaze shift 0.5 static / 0.2 dynamic).
    """

    scenario: str = "static"
    """``"static"`` (6 actions, nobody walks) or ``"dynamic"`` (adds ``MOVING``)."""
    speak_steps: float = 10.0
    """Mean length of a speaking turn before the speaker addresses someone (steps)."""
    response_delay_steps: float = 4.0
    """Mean time an addresser addresses before the addressee responds (steps)."""
    respond_steps: float = 2.0
    """Mean time the addressee spends RESPONDING before it takes the turn (steps)."""
    duration_noise: float = 0.1
    """Relative standard deviation of every drawn duration: ``round(mean * (1 + noise * N(0, 1)))``, at least 1."""
    distraction_onset_steps: int = 5
    """A listener can become distracted only after listening this many steps."""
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
    walk_speed_m: float = 0.15
    """Distance a MOVING agent covers per step (metres)."""
    arrive_distance_m: float = 0.2
    """A mover joins its target group when this close to its joining spot (metres)."""
    personal_space_m: float = 0.5
    """Movers are pushed away from anyone closer than this (metres)."""
    lone_join_distance_m: float = 0.8
    """Distance at which a mover stands from a lone person it joins (metres)."""
    min_join_radius_m: float = 0.4
    """Smallest distance from a group's centre at which a mover stands (metres)."""
    distraction_distance_m: float = 2.0
    """A distracted agent looks at a point this far away, away from its group (metres)."""

    def __post_init__(self) -> None:
        n_actions(self.scenario)  # validates the scenario name
        for name in ("speak_steps", "response_delay_steps", "respond_steps", "walk_speed_m"):
            if not getattr(self, name) > 0:
                raise ValueError(f"WorldParams.{name} must be > 0, got {getattr(self, name)!r}")
        for name in ("p_distract", "p_move", "duration_noise"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"WorldParams.{name} must be in [0, 1], got {value!r}")
        if self.gaze_shift is not None and not 0.0 < self.gaze_shift <= 1.0:
            raise ValueError(f"WorldParams.gaze_shift must be in (0, 1], got {self.gaze_shift!r}")

    @property
    def n_actions(self) -> int:
        return len(SCENARIO_ACTIONS[self.scenario])

    @property
    def shift(self) -> float:
        """The gaze shift in force."""
        return DEFAULT_GAZE_SHIFT[self.scenario] if self.gaze_shift is None else self.gaze_shift
