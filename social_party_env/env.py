"""The thin stateful PettingZoo layer over the functional core (``social_party_env.core``)."""

from __future__ import annotations

import operator
import warnings
from collections.abc import Mapping
from numbers import Integral
from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from social_party_env.core import expert as expert_rules
from social_party_env.core import world as world_rules
from social_party_env.core.actions import n_actions as scenario_n_actions
from social_party_env.core.observation import ObservationLayout
from social_party_env.core.params import WorldParams
from social_party_env.core.window import ObservationWindow
from social_party_env.core.world import World

REWARD_MODES = ("expert", "none")
OBSERVATION_FORMATS = ("flat", "dict")
MAX_NEIGHBOURS = 64
MAX_HISTORY = 256
#: Longest episode (steps). The env keeps the whole trajectory (for observation histories and
#: :meth:`SocialPartyEnv.trajectory`); beyond this a typo such as ``max_cycles=10**9`` would
#: try to allocate gigabytes instead of failing.
MAX_CYCLES = 100_000
#: Largest distance between two people of a layout (metres) that the env accepts. Real and
#: procedural scenes span at most 10 m (procedural 10.0, synthetic 7.5, coffee break 5.9,
#: cocktail party 4.0); a folder in millimetres read as metres spans thousands.
MAX_LAYOUT_SPAN_M = 25.0
#: Bound of every ``rel_pos`` coordinate of the observation Box (metres): the largest layout
#: span plus room for the dynamic scenario's walkers, who stand at most a few metres outside
#: the scene's outline while joining a group.
POSITION_BOUND_M = MAX_LAYOUT_SPAN_M + 5.0
#: Bound of the absolute coordinates in :meth:`SocialPartyEnv.state` (metres from the origin).
STATE_BOUND_M = 1e3


class SocialPartyEnv(ParallelEnv):
    """Conversation in a crowd: see :mod:`social_party_env.social_party_v0` for the docs."""

    metadata = {
        "name": "social_party_v0",
        "render_modes": ["human", "rgb_array"],
        "render_fps": 5,
        "is_parallelizable": True,
    }

    def __init__(
        self,
        scenario: str = "static",
        layouts: Any = "procedural",
        data_dir: str | None = None,
        n_neighbours: int = 12,
        history: int = 15,
        max_cycles: int = 600,
        reward: str = "expert",
        observation_format: str = "flat",
        params: WorldParams | None = None,
        render_mode: str | None = None,
        rules: str | None = None,
    ) -> None:

        scenario_n_actions(scenario)  # clear error for an unknown scenario
        if params is not None and not isinstance(params, WorldParams):
            raise TypeError(f"params must be a WorldParams (social_party_env.WorldParams(scenario=..., ...)) "
                            f"or None, got {type(params).__name__} {params!r}")
        if params is None:
            params = WorldParams(scenario=scenario, rules="paper" if rules is None else rules)
        elif params.scenario != scenario:
            raise ValueError(f"params.scenario={params.scenario!r} but scenario={scenario!r}")
        elif rules is not None and params.rules != rules:
            raise ValueError(f"params.rules={params.rules!r} but rules={rules!r}: give one of them")
        _check_int("n_neighbours", n_neighbours, 1, MAX_NEIGHBOURS)
        _check_int("history", history, 1, MAX_HISTORY)
        _check_int("max_cycles", max_cycles, 1, MAX_CYCLES)
        if reward not in REWARD_MODES:
            raise ValueError(f"unknown reward {reward!r}: expected one of {REWARD_MODES}")
        if observation_format not in OBSERVATION_FORMATS:
            raise ValueError(
                f"unknown observation_format {observation_format!r}: expected one of {OBSERVATION_FORMATS}"
            )
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"unknown render_mode {render_mode!r}: expected None or one of {self.metadata['render_modes']}"
            )
        self.scenario = scenario
        self.rules = params.rules
        self.params = params
        self.layout_source = checked_layout_source(layouts, data_dir=data_dir)
        self.n_neighbours = int(n_neighbours)
        self.history = int(history)
        self.max_cycles = int(max_cycles)
        self.reward_mode = reward
        self.observation_format = observation_format
        self.render_mode = render_mode
        self.n_actions = params.n_actions
        self.observation_layout = ObservationLayout(self.n_neighbours, self.history, self.n_actions)
        self.possible_agents = [f"guest_{i}" for i in range(self.layout_source.max_agents)]
        self.agent_name_mapping = {name: i for i, name in enumerate(self.possible_agents)}
        self.agents: list[str] = []
        # a space per agent, as PettingZoo's envs have: seeding one agent's space leaves the others'
        self.observation_spaces = {a: _observation_space(self.observation_layout, observation_format)
                                   for a in self.possible_agents}
        self.action_spaces = {a: spaces.Discrete(self.n_actions) for a in self.possible_agents}
        n_max = len(self.possible_agents)
        self.state_space = spaces.Box(
            -STATE_BOUND_M, STATE_BOUND_M, shape=(n_max * (5 + self.n_actions),), dtype=np.float32
        )
        self._seed_sequence = np.random.SeedSequence()
        self._make_generators(None)
        self.world: World | None = None
        self.layout = None
        self._renderer = None

    # --- PettingZoo API -------------------------------------------------------------------

    def observation_space(self, agent: str) -> spaces.Space:
        self._check_agent_name(agent)
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Space:
        self._check_agent_name(agent)
        return self.action_spaces[agent]

    def reset(self, seed: int | None = None, options: Mapping[str, Any] | None = None):
        options = check_reset_options(options)
        if seed is not None:
            self._make_generators(_check_seed(seed))
        index = choose_layout(self.layout_source, self._layout_rng, options)
        self.layout_index = index
        self.layout = self.layout_source[index]
        check_layout(self.layout, self.layout_source)
        self.world = world_rules.initial(self.layout, self.params, self._world_rng)
        n = self.world.n_people
        self.agents = self.possible_agents[:n]
        length = self.max_cycles + 1
        # float32, as demonstrations store them: the env's observations and windows cut from a
        # recorded episode are then equal bit for bit
        self._positions = np.zeros((length, n, 2), dtype=np.float32)
        self._gazes = np.zeros((length, n, 2), dtype=np.float32)
        self._actions = np.zeros((length, n), dtype=np.int64)
        self._present = np.ones((1, n), dtype=bool)
        self._record(self.world)
        # the observations' sliding window (before H steps exist it repeats the first step)
        self._observation_window = ObservationWindow(self.observation_layout, 1, n, self._positions)
        self._observation_window.start(np.zeros(1, dtype=np.int64), self._positions[None, 0],
                                       self._gazes[None, 0], self._actions[None, 0])
        self._expert_probs = expert_rules.action_probs(self.world, self.params)
        self._expert_actions = expert_rules.sample_actions(self._expert_probs, self._expert_rng)
        return self._observations(), self._infos()

    def step(self, actions: Mapping[str, Any]):
        if self.world is None or not self.agents:
            raise RuntimeError("step() called on an env whose episode is over (or never began): call reset() first")
        joint = self._validate_actions(actions)
        probs_taken = self._expert_probs[np.arange(joint.size), joint]
        # invisible partners (people alone, under the paper's rules) act as the expert says
        joint = world_rules.complete_actions(self.world, joint, self._expert_actions)
        self.world = world_rules.transition(self.world, joint, self.params, self._world_rng)
        self._record(self.world)
        t = self.world.t
        self._observation_window.push(self._positions[None, t], self._gazes[None, t], self._actions[None, t])
        self._expert_probs = expert_rules.action_probs(self.world, self.params)
        self._expert_actions = expert_rules.sample_actions(self._expert_probs, self._expert_rng)
        observations = self._observations()
        infos = self._infos()
        if self.reward_mode == "expert":
            rewards = dict(zip(self.agents, probs_taken.tolist()))  # Python floats
        else:
            rewards = {a: 0.0 for a in self.agents}
        truncated = self.world.t >= self.max_cycles
        terminations = {a: False for a in self.agents}
        truncations = {a: truncated for a in self.agents}
        if truncated:
            self.agents = []
        if self.render_mode == "human":
            self.render()
        return observations, rewards, terminations, truncations, infos

    def state(self) -> np.ndarray:
        """Global state for centralised critics: per possible agent ``[x, y, gx, gy, one-hot action, present]``."""
        if self.world is None:
            raise RuntimeError("state() called before reset()")
        n_max, n = len(self.possible_agents), self.world.n_people
        rows = np.zeros((n_max, 5 + self.n_actions), dtype=np.float32)
        rows[:n, 0:2] = self.world.positions[:n]
        rows[:n, 2:4] = self.world.gazes[:n]
        rows[np.arange(n), 4 + self.world.actions[:n]] = 1.0
        rows[:n, -1] = 1.0
        return rows.reshape(-1)

    def render(self):
        if self.render_mode is None:
            import gymnasium

            gymnasium.logger.warn("render() called with render_mode=None: nothing to render")
            return None
        if self.world is None:
            raise RuntimeError("render() called before reset()")
        from social_party_env import rendering

        if self.render_mode == "human":
            if getattr(self, "_window", None) is None:
                self._window = rendering.HumanRenderer(self.scenario, fps=self.metadata["render_fps"])
            self._window.show(self.people, bounds=self._bounds())
            return None
        if self._renderer is None:
            self._renderer = rendering.FrameRenderer(scenario=self.scenario)
        return self._renderer.render(self.people, bounds=self._bounds())

    def close(self) -> None:
        if getattr(self, "_window", None) is not None:
            self._window.close()
            self._window = None
        self._renderer = None

    # --- helpers ----------------------------------------------------------------------------

    def expert_action_probs(self) -> np.ndarray:
        """``(n_agents, n_actions)`` the expert's distribution for the coming step."""
        if self.world is None:
            raise RuntimeError("expert_action_probs() called before reset()")
        return self._expert_probs[: self.world.n_people].copy()

    @property
    def people(self) -> World:
        """The current world restricted to the layout's people, the env's agents (slot ``i``
        is ``possible_agents[i]``); invisible partners, which the paper's rules give people
        alone, are left out. Read this, not ``world``, to record or draw an episode."""
        if self.world is None:
            raise RuntimeError("people read before reset()")
        return world_rules.visible_world(self.world)

    def trajectory(self) -> dict[str, np.ndarray]:
        """The episode so far: positions, gazes, actions for steps ``0 .. t``."""
        if self.world is None:
            raise RuntimeError("trajectory() called before reset()")
        end = self.world.t + 1
        return {  # float32, as recorded demonstrations
            "positions": self._positions[:end].copy(),
            "gazes": self._gazes[:end].copy(),
            "actions": self._actions[:end].copy(),
        }

    def _make_generators(self, seed: int | None) -> None:
        self._layout_rng, self._world_rng, self._expert_rng = party_generators(seed)

    def _record(self, world: World) -> None:
        t, n = world.t, world.n_people
        self._positions[t] = world.positions[:n]
        self._gazes[t] = world.gazes[:n]
        self._actions[t] = world.actions[:n]

    def _observations(self) -> dict[str, Any]:
        """Every agent's observation of the last ``H`` recorded steps (``observe_flat`` of
        them, evaluated by the sliding window)."""
        flat = self._observation_window.observe(self._present)[0]
        if self.observation_format == "dict":
            fields = self.observation_layout.split(flat)._asdict()  # views of the flat rows
            return {a: {name: field[i] for name, field in fields.items()} for i, a in enumerate(self.agents)}
        return dict(zip(self.agents, flat))

    def _infos(self) -> dict[str, dict[str, int]]:
        groups = self.world.group_ids.tolist()  # Python ints
        expert = self._expert_actions.tolist()  # people first: zip() below stops at the last agent
        return {a: {"group_id": g, "expert_action": e} for a, g, e in zip(self.agents, groups, expert)}

    def _validate_actions(self, actions: Mapping[str, Any]) -> np.ndarray:
        if not isinstance(actions, Mapping):
            raise TypeError(f"step() expects a dict agent name -> action, got {type(actions).__name__}")
        if actions.keys() != set(self.agents):  # something is wrong: name it
            unknown = [a for a in actions if a not in self.agent_name_mapping]
            if unknown:
                raise KeyError(f"unknown agent name(s) {unknown}: agents are {self.agents}")
            dead = [a for a in actions if a not in self.agents]
            if dead:
                raise KeyError(f"agent(s) {dead} are not in this episode: live agents are {self.agents}")
            missing = [a for a in self.agents if a not in actions]
            raise KeyError(f"missing action(s) for agent(s) {missing}: every live agent must act")
        joint = np.empty(len(self.agents), dtype=np.int64)
        for i, agent in enumerate(self.agents):
            value = _action_index(actions[agent], agent, self.n_actions)
            if not 0 <= value < self.n_actions:
                raise ValueError(
                    f"action {value} for {agent} is out of range: the {self.scenario} scenario has "
                    f"actions 0 .. {self.n_actions - 1}"
                )
            joint[i] = value
        return joint

    def _check_agent_name(self, agent: str) -> None:
        if agent not in self.agent_name_mapping:
            raise KeyError(f"unknown agent {agent!r}: possible agents are guest_0 .. guest_{len(self.possible_agents) - 1}")

    def _bounds(self) -> tuple[float, float, float, float]:
        from social_party_env import rendering

        if getattr(self, "_episode_bounds", None) is None or self._bounds_layout is not self.layout:
            self._episode_bounds = rendering.episode_bounds([self.layout.positions], margin_m=1.5)
            self._bounds_layout = self.layout
        return self._episode_bounds

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_renderer"] = None
        state["_window"] = None
        return state


def _action_index(value: Any, agent: str, n_actions: int) -> int:
    """An action as a Python int: ints, NumPy integers, 0-d (or one-element) integer arrays and tensors.

    ``operator.index`` accepts exactly the integer types (it refuses floats and 0-d float
    tensors); booleans are refused on purpose, ``True`` is not an action.
    """
    if type(value) is int:  # the common case, first (bool is not int's type: it goes on below)
        return value
    if isinstance(value, np.ndarray) and value.size == 1:
        value = value.reshape(())[()]
    dtype = str(getattr(value, "dtype", ""))
    if isinstance(value, (bool, np.bool_)) or "bool" in dtype:
        raise TypeError(f"action for {agent} must be an integer in [0, {n_actions - 1}], got the boolean {value!r}")
    if getattr(value, "ndim", 0) != 0 and getattr(value, "numel", lambda: 2)() == 1:
        value = value.reshape(())  # a one-element tensor
    try:
        return operator.index(value)
    except TypeError:
        raise TypeError(
            f"action for {agent} must be an integer in [0, {n_actions - 1}], got {value!r} "
            f"({type(value).__name__})"
        ) from None


def _check_seed(seed: Any) -> int:
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, Integral) or int(seed) < 0:
        raise ValueError(f"reset(seed=...) must be None or a non-negative integer, got seed={seed!r}")
    return int(seed)


def checked_layout_source(layouts: Any, data_dir: str | None = None) -> Any:
    """:func:`~social_party_env.layouts.make_layout_source`, refused as the env refuses it
    (:func:`check_layout_source`): every path that runs layouts (the env, rollouts, the
    recorders of demonstrations and DAgger rounds) reads them through this."""
    from social_party_env.layouts import make_layout_source

    source = make_layout_source(layouts, data_dir=data_dir)
    check_layout_source(source)
    return source


def check_layout_source(source: Any) -> None:
    """A clear error, when the env is built, for a source no episode can start from: no
    layouts, a ``max_agents`` below 1, and, for the sources that hold their layouts (a list
    of layouts, a data-set folder, several of them), any layout :func:`check_layout`
    refuses, all counted at once (rather than one at a time, when a reset happens to draw
    it). Procedural scenes are sound by construction; a user's own :class:`LayoutSource`
    is checked layout by layout as its layouts are drawn."""
    from social_party_env.layouts import ConcatLayouts, DatasetLayouts, InMemoryLayouts

    name = _source_name(source)
    if len(source) < 1:
        skipped = source.describe_skipped() if isinstance(source, DatasetLayouts) else ""
        raise ValueError(f"layout source {name!r} has no layouts" + (f" ({skipped})" if skipped else ""))
    max_agents = source.max_agents
    if isinstance(max_agents, bool) or not isinstance(max_agents, Integral) or max_agents < 1:
        raise ValueError(f"layout source {name!r}: max_agents must be a positive integer "
                         f"(the most people in any of its layouts), got {max_agents!r}")
    parts = source.sources if isinstance(source, ConcatLayouts) else (source,)
    if not all(isinstance(part, DatasetLayouts | InMemoryLayouts) for part in parts):
        return
    errors = []
    for index in range(len(source)):
        try:
            check_layout(source[index], source)
        except ValueError as error:
            errors.append(str(error))
    if errors:
        more = f" ({len(errors)} of its {len(source)} layouts are refused; the first:)" if len(errors) > 1 else ""
        raise ValueError(f"layout source {name!r}{more} {errors[0]}")


def _source_name(source: Any) -> str:
    return getattr(source, "name", type(source).__name__)  # a user's LayoutSource may lack one


def check_layout(layout: Any, source: Any) -> None:
    """A clear error for a layout the env cannot run: more people than ``source.max_agents``
    (the env's agents), or a span the observation Box cannot hold (e.g. millimetres read as
    metres)."""
    where = f"layout {layout.source}[{layout.index}]"
    if layout.n_agents > source.max_agents:
        raise ValueError(f"{where} has {layout.n_agents} people, but its source "
                         f"{_source_name(source)!r} says max_agents = "
                         f"{source.max_agents} (the env's number of agents): max_agents must bound "
                         "every layout's people")
    positions = np.asarray(layout.positions, dtype=np.float64)
    offsets = positions[:, None, :] - positions[None, :, :]
    span = float(np.sqrt((offsets**2).sum(axis=-1).max()))
    if span > MAX_LAYOUT_SPAN_M:
        raise ValueError(
            f"{where} spans {span:,.1f} m (its two farthest people), more than the "
            f"{MAX_LAYOUT_SPAN_M:g} m the observation space allows (social_party_env.env.MAX_LAYOUT_SPAN_M): "
            f"are its positions in metres? {_units_hint(source)}"
        )
    farthest = float(np.abs(positions).max())
    if farthest > STATE_BOUND_M - POSITION_BOUND_M:
        raise ValueError(
            f"{where} has a person {farthest:,.1f} m from the origin; state() holds coordinates up to "
            f"{STATE_BOUND_M:g} m: centre the layout"
        )


def _units_hint(source: Any) -> str:
    """What a layout source in the wrong units should be read at, as an instruction."""
    hint = getattr(source, "units_hint", None)
    if callable(hint):  # a data-set folder: its own spacing says
        return f"A data-set folder in other units needs its scale: {hint()}"
    return ("A data-set folder in other units needs DatasetLayouts(path, scale=units_per_metre) (e.g. scale=100 for "
            "centimetres, or scale='auto' to read them from how far people stand apart)")


def party_generators(seed: int | None) -> tuple[np.random.Generator, np.random.Generator, np.random.Generator]:
    """A party's three generators from its seed: layouts, world, expert (in that order)."""
    layout_seq, world_seq, expert_seq = np.random.SeedSequence(seed).spawn(3)
    return np.random.default_rng(layout_seq), np.random.default_rng(world_seq), np.random.default_rng(expert_seq)


def check_reset_options(options: Any, known: tuple[str, ...] = ("layout",)) -> dict[str, Any]:
    """``reset(options=...)`` as a dict, or a clear error for what is not a mapping of known keys
    (a misspelt key is ignored with a warning that says so, not silently)."""
    if options is None:
        return {}
    if not isinstance(options, Mapping):
        raise TypeError(f"reset(options=...) takes a dict such as {{'layout': 3}} or None, got "
                        f"{type(options).__name__} {options!r}")
    unknown = sorted(map(str, set(options) - set(known)))
    if unknown:  # PettingZoo's API test passes keys of its own, so a warning, not an error
        warnings.warn(f"reset(options=...): ignoring unknown key(s) {unknown}; the known ones are {list(known)}",
                      UserWarning, stacklevel=3)
    return dict(options)


def choose_layout(source: Any, rng: np.random.Generator, options: Mapping[str, Any] | None) -> int:
    """The layout index of an episode: ``options["layout"]`` when given (checked), else drawn."""
    index = dict(options or {}).get("layout")
    if index is None:
        return int(rng.integers(len(source)))
    if not isinstance(index, Integral) or not 0 <= int(index) < len(source):
        raise ValueError(
            f"options['layout']={index!r} is not a layout index of {source.name!r} (0 .. {len(source) - 1})"
        )
    return int(index)


def _check_int(name: str, value: Any, low: int, high: int) -> None:
    if isinstance(value, bool) or not isinstance(value, Integral) or not low <= int(value) <= high:
        raise ValueError(f"{name} must be an integer in [{low}, {high}], got {value!r}")


def _observation_space(layout: ObservationLayout, observation_format: str) -> spaces.Space:
    bounds = {
        "rel_gaze": (-1.0 - 1e-5, 1.0 + 1e-5),  # unit vectors; the margin absorbs float rounding
        "rel_pos": (-POSITION_BOUND_M, POSITION_BOUND_M),  # metres; see MAX_LAYOUT_SPAN_M
        "neighbour_actions": (0.0, 1.0),
        "own_actions": (0.0, 1.0),
        "mask": (0.0, 1.0),
    }
    if observation_format == "dict":
        # pairs, not a dict: Gymnasium sorts a dict's keys, and the flat layout's order (that of
        # ``spaces.flatten`` and ``observation_layout.split``) is ``layout.slices``'
        return spaces.Dict(
            [(name, spaces.Box(*bounds[name], shape=layout.shapes[name], dtype=np.float32)) for name in layout.slices]
        )
    low = np.empty(layout.size, dtype=np.float32)
    high = np.empty(layout.size, dtype=np.float32)
    for name, part in layout.slices.items():
        low[part], high[part] = bounds[name]
    return spaces.Box(low, high, dtype=np.float32)
