"""Many parties stepped as one batch: :func:`social_party_v0.vector_env`.

``B`` parties share one batched :class:`~social_party_env.core.state.World` (each padded
to the same number of slots) and go through the same rule functions as a single party
(:mod:`social_party_env.core.world`): party b of ``vector_env(num_envs=B).reset(seed=s)``
is ``parallel_env().reset(seed=s + b)`` step for step, bit for bit, under the same
actions. Every party keeps its own three generators (layouts, world, expert), so its
episodes never depend on ``B`` or on the other parties.

Arrays follow Gymnasium's vector conventions, with an agent axis: observations
``(B, max_agents, obs_dim)``, actions ``(B, max_agents)`` integers, rewards, terminations
and truncations ``(B, max_agents)`` (a party's flags are the same on all its slots, absent
ones too: ``truncations.all(axis=1)`` says which parties ended). Slot ``i`` of party b is
``guest_i`` of its party;
slots with nobody in the scene are absent (``infos["present"]`` False): their actions are
ignored, their observations and rewards are zeros. A party that ends restarts at once
(same-step auto-reset, as Stable-Baselines3 and Gymnasium's ``SAME_STEP`` mode do): the
arrays returned are the new episode's, and the last observation and infos of the episode
that ended are ``infos["final_observation"]`` and ``infos["final_info"]`` (rows where
``infos["_final_observation"]``; ``infos["final_obs"]`` is the same array, Gymnasium 1.1's
name). ``reset(options={"parties": mask})`` restarts some parties only.

``backend="torch"`` returns torch tensors on ``device``: the observations, the bulk of the
work, are computed there by the same array-API code as on NumPy (the sliding window of
:mod:`~social_party_env.core.window`, an incremental evaluation of
:func:`~social_party_env.core.observation.observe_flat`: only each step's newest values
travel to the device); the rules, a few integers per slot, step on the CPU with NumPy,
where the parties' generators draw.
"""

from __future__ import annotations

from functools import cached_property
from typing import Any

import numpy as np
from gymnasium import spaces

from social_party_env.core import expert as expert_rules
from social_party_env.core import world as world_rules
from social_party_env.core.state import PartyRandom, World, pad_worlds, party
from social_party_env.core.window import ObservationWindow
from social_party_env.env import (
    SocialPartyEnv,
    _check_int,
    _check_seed,
    check_layout,
    check_reset_options,
    choose_layout,
    party_generators,
)

try:  # Gymnasium's own value, so that wrappers that read metadata["autoreset_mode"] recognise it
    from gymnasium.vector import AutoresetMode

    SAME_STEP: Any = AutoresetMode.SAME_STEP
except ImportError:  # Gymnasium 1.0 has no AutoresetMode yet
    SAME_STEP = "SameStep"

BACKENDS = ("numpy", "torch")
MAX_ENVS = 1 << 16


class SocialPartyVectorEnv:
    """``num_envs`` parties stepped as one batch (see the module docs)."""

    metadata = {"name": "social_party_v0", "autoreset_mode": SAME_STEP}

    def __init__(self, num_envs: int = 8, backend: str = "numpy", device: Any = None, **env_kwargs: Any) -> None:
        _check_int("num_envs", num_envs, 1, MAX_ENVS)
        if backend not in BACKENDS:
            raise ValueError(f"unknown backend {backend!r}: expected one of {BACKENDS}")
        if env_kwargs.get("observation_format", "flat") != "flat":
            raise ValueError("vector_env gives flat observations (B, max_agents, obs_dim): leave observation_format out")
        if env_kwargs.get("render_mode") is not None:
            raise ValueError("vector_env does not render: draw a party with parallel_env(render_mode=...)")
        self._template = SocialPartyEnv(**env_kwargs)  # validates every argument, as parallel_env does
        self.num_envs = int(num_envs)
        self.backend = backend
        if backend == "numpy" and device is not None and str(device) != "cpu":
            raise ValueError(f"vector_env(device={device!r}) needs backend='torch' (the NumPy backend runs on "
                             "the CPU): use vector_env(backend='torch', device=...)")
        self.device = torch_device(device) if backend == "torch" else None
        self.params = self._template.params
        self.layout_source = self._template.layout_source
        self.observation_layout = self._template.observation_layout
        self.n_actions = self._template.n_actions
        self.max_cycles = self._template.max_cycles
        self.reward_mode = self._template.reward_mode
        self.max_agents = len(self._template.possible_agents)
        self.possible_agents = list(self._template.possible_agents)
        self.single_observation_space = self._template.observation_space(self.possible_agents[0])
        self.single_action_space = self._template.action_space(self.possible_agents[0])
        self.action_space = spaces.MultiDiscrete(np.full((self.num_envs, self.max_agents), self.n_actions))
        self.world: World | None = None
        self._generators: list[tuple[np.random.Generator, ...]] = []

    @cached_property
    def observation_space(self) -> spaces.Box:
        """The batched ``Box`` ``(B, max_agents, obs_dim)`` (built when first read: its bounds
        are full arrays, 100 MB each at B = 1024)."""
        shape = (self.num_envs, self.max_agents, self.observation_layout.size)
        low = np.broadcast_to(self.single_observation_space.low, shape)
        return spaces.Box(low, np.broadcast_to(self.single_observation_space.high, shape), dtype=np.float32)

    # --- Gymnasium-style API --------------------------------------------------------------

    def reset(self, seed: int | None = None, options: dict | None = None):
        """Start every party: party b seeded with ``seed + b`` (``None``: fresh entropy).

        ``options={"parties": mask}`` (``(B,)`` bool, after a first reset) restarts only the
        parties of ``mask``, each continuing its own generators (as ``parallel_env().reset()``
        without a seed does; with ``seed``, party b of the mask is seeded with ``seed + b``);
        the others go on where they are. ``options={"layout": k}`` starts every restarted
        party from layout ``k``."""
        options = check_reset_options(options, ("layout", "parties"))
        if options.get("parties") is not None:
            return self._reset_parties(np.asarray(options.pop("parties")), seed, options)
        if seed is not None:
            seed = _check_seed(seed)
            self._generators = [party_generators(seed + b) for b in range(self.num_envs)]
        elif not self._generators:
            self._generators = [party_generators(None) for _ in range(self.num_envs)]
        like = self._to_backend(np.zeros(1, dtype=np.float32))
        self._observation_window = ObservationWindow(self.observation_layout, self.num_envs, self.max_agents, like)
        self.layout_indices = np.zeros(self.num_envs, dtype=np.int64)
        worlds = [self._start_party(b, options) for b in range(self.num_envs)]
        self._start_windows(np.arange(self.num_envs), worlds)
        self.world = pad_worlds(worlds, max(w.n_agents for w in worlds))
        self._refresh_expert()
        return self._observations(), self._infos()

    def step(self, actions: Any):
        """Advance every party one step; ``actions (B, max_agents)`` integers (absent slots ignored)."""
        if self.world is None:
            raise RuntimeError("step() called after close(): make a new vector_env" if getattr(self, "_closed", False)
                               else "step() called before reset()")
        people = self._checked_actions(actions)
        taken = np.take_along_axis(self._expert_probs[:, : self.max_agents], people[..., None], axis=-1)[..., 0]
        present = self._present()
        rewards = np.where(present, taken, 0.0) if self.reward_mode == "expert" else np.zeros(present.shape)
        joint = world_rules.complete_actions(self.world, people, self._expert_actions)
        self.world = world_rules.transition(self.world, joint, self.params, [g[1] for g in self._generators])
        self._record_step(self.world)
        done = self.world.t >= self.max_cycles
        infos: dict[str, Any] = {}
        self._refresh_expert()  # every party draws its expert's next actions, as parallel_env does
        if done.any():
            infos["final_observation"] = self._observations()
            infos["final_info"] = self._infos()
            infos["_final_observation"] = infos["_final_info"] = self._to_backend(done)
            # Gymnasium >= 1.1's names of the same arrays in its SAME_STEP mode (not copies)
            infos["final_obs"], infos["_final_obs"] = infos["final_observation"], infos["_final_observation"]
            self._restart(np.flatnonzero(done), None)
        # a party's flags cover all its slots, absent ones too (as pad_agents' and the SB3 adapter's
        # do), so that truncations.all(axis=1) says which parties ended
        truncations = np.broadcast_to(done[:, None], present.shape).copy()
        observations = self._observations()
        infos.update(self._infos())
        return (observations, self._to_backend(rewards, float_array=self.backend == "torch"),
                self._to_backend(np.zeros(present.shape, dtype=bool)), self._to_backend(truncations), infos)

    def close(self) -> None:
        self.world = None
        self._closed = True

    def _reset_parties(self, mask: np.ndarray, seed: int | None, options: dict):
        if self.world is None:
            raise RuntimeError("reset(options={'parties': ...}) needs a first reset() of every party")
        if mask.shape != (self.num_envs,) or mask.dtype != bool:
            raise ValueError(f"options['parties'] must be a bool mask of shape ({self.num_envs},), got "
                             f"{mask.dtype} {mask.shape}")
        parties = np.flatnonzero(mask)
        if seed is not None:
            seed = _check_seed(seed)
            for b in parties.tolist():
                self._generators[b] = party_generators(seed + b)
        if parties.size:
            self._restart(parties, options)
        return self._observations(), self._infos()

    # --- parties ----------------------------------------------------------------------------

    def _start_party(self, b: int, options: dict | None) -> World:
        layout_rng, world_rng, _ = self._generators[b]
        index = choose_layout(self.layout_source, layout_rng, options)
        layout = self.layout_source[index]
        check_layout(layout, self.layout_source)
        self.layout_indices[b] = index
        return world_rules.initial(layout, self.params, world_rng)

    def _restart(self, parties: np.ndarray, options: dict | None) -> None:
        """New episodes for ``parties`` (and their expert's first draws); the others keep
        their worlds and the expert actions already drawn."""
        worlds = [party(self.world, b) for b in range(self.num_envs)]
        for b in parties.tolist():
            worlds[b] = self._start_party(b, options)
        self._start_windows(parties, [worlds[b] for b in parties.tolist()])
        kept = self._expert_actions
        self.world = pad_worlds(worlds, max(max(w.n_agents for w in worlds), self.world.n_agents))
        self._refresh_expert(parties)
        others = np.ones(self.num_envs, dtype=bool)
        others[parties] = False
        self._expert_actions[others] = _pad_slots(kept, self.world.n_agents)[others]

    def _start_windows(self, parties: np.ndarray, worlds: list[World]) -> None:
        """The observation windows of ``parties`` start from their ``worlds``' first step
        (their people only: partners and padding are recorded as 0)."""
        steps = {"positions": np.zeros((len(worlds), self.max_agents, 2), dtype=np.float32),
                 "gazes": np.zeros((len(worlds), self.max_agents, 2), dtype=np.float32),
                 "actions": np.zeros((len(worlds), self.max_agents), dtype=np.int64)}
        for row, one in enumerate(worlds):
            for name, buffer in steps.items():
                buffer[row, : one.n_people] = getattr(one, name)[: one.n_people]
        self._observation_window.start(self._to_backend(np.asarray(parties, dtype=np.int64)),
                                       *(self._to_backend(steps[name]) for name in ("positions", "gazes", "actions")))

    def _record_step(self, world: World) -> None:
        slots = min(self.max_agents, world.n_agents)
        present = self._present()[:, :slots]  # people only: partners and padding are recorded as 0
        step = []
        for name, dtype in (("positions", np.float32), ("gazes", np.float32), ("actions", np.int64)):
            values = getattr(world, name)[:, :slots]
            buffer = np.zeros((self.num_envs, self.max_agents, *values.shape[2:]), dtype=dtype)
            buffer[:, :slots] = np.where(_expand(present, values), values, 0)
            step.append(self._to_backend(buffer))
        self._observation_window.push(*step)

    def _refresh_expert(self, parties: np.ndarray | None = None) -> None:
        """The expert's distribution for the coming step, and its sampled actions: drawn by
        every party, or by ``parties`` only (the others' entries are then left to the caller)."""
        probs = expert_rules.action_probs(self.world, self.params)
        self._expert_probs = _pad_slots(probs, self.max_agents)
        rows = np.arange(self.num_envs) if parties is None else parties
        draws = PartyRandom([self._generators[b][2] for b in rows.tolist()], self.world.in_party[rows].sum(axis=1))
        actions = np.zeros(self.world.actions.shape, dtype=np.int64)
        actions[rows] = expert_rules.sample_actions(probs[rows], draws)
        self._expert_actions = actions

    # --- arrays -----------------------------------------------------------------------------

    def _present(self) -> np.ndarray:
        return np.arange(self.max_agents) < np.asarray(self.world.n_people)[:, None]

    def _checked_actions(self, actions: Any) -> np.ndarray:
        array = np.asarray(actions.cpu() if hasattr(actions, "cpu") else actions)
        if array.shape != (self.num_envs, self.max_agents):
            raise ValueError(
                f"step() takes actions of shape (num_envs, max_agents) = ({self.num_envs}, {self.max_agents}), "
                f"got {array.shape}"
            )
        if array.dtype.kind not in "iu":
            raise TypeError(f"actions must be integers in [0, {self.n_actions - 1}], got dtype {array.dtype}")
        array = np.where(self._present(), array, 0)  # absent slots: ignored
        bad = np.argwhere((array < 0) | (array >= self.n_actions))  # in the given dtype: no wrap-around
        if bad.size:
            b, i = bad[0]
            raise ValueError(
                f"action {array[b, i].item()} of party {b}, slot {i} is out of range: the {self.params.scenario} "
                f"scenario has actions 0 .. {self.n_actions - 1}"
            )
        return array.astype(np.int64)

    def _observations(self):
        present = self._present()
        flat = self._observation_window.observe(self._to_backend(present))
        # absent slots observe nothing: their rows by index (torch's boolean mask would pass
        # over the whole array, 2 ms at B = 256)
        rows, slots = (self._to_backend(part) for part in np.nonzero(~present))
        flat[rows, slots] = 0
        return flat

    def _infos(self) -> dict[str, Any]:
        present = self._present()
        groups = np.where(present, _pad_slots(self.world.group_ids, self.max_agents), -1)
        expert_actions = np.where(present, _pad_slots(self._expert_actions, self.max_agents), 0)
        return {
            "present": self._to_backend(present),
            "group_id": self._to_backend(groups),
            "expert_action": self._to_backend(expert_actions),
        }

    def _to_backend(self, array: np.ndarray, float_array: bool = False):
        if float_array:
            array = np.asarray(array, dtype=np.float32)
        if self.backend == "numpy":
            return array
        import torch

        return torch.from_numpy(np.ascontiguousarray(array)).to(self.device)


def _pad_slots(array: np.ndarray, slots: int) -> np.ndarray:
    """The first ``slots`` slots of each party (zero-padded when the world has fewer)."""
    if array.shape[1] >= slots:
        return array[:, :slots]
    out = np.zeros((array.shape[0], slots, *array.shape[2:]), dtype=array.dtype)
    out[:, : array.shape[1]] = array
    return out


def _expand(mask: np.ndarray, like: np.ndarray) -> np.ndarray:
    return mask.reshape(mask.shape + (1,) * (like.ndim - mask.ndim))


def torch_device(device: Any):
    """``device`` as a ``torch.device`` (``None``: the CPU), or a ``ValueError`` that says what to give."""
    try:
        import torch
    except ImportError as error:
        raise ImportError("vector_env(backend='torch') needs PyTorch: pip install torch") from error
    try:
        resolved = torch.device(device if device is not None else "cpu")
    except (RuntimeError, TypeError) as error:
        raise ValueError(f"device={device!r} is not a torch device ({error}); use 'cpu' or 'cuda'") from error
    if resolved.type == "cuda" and not torch.cuda.is_available():
        raise ValueError(f"device={device!r}: this torch ({torch.__version__}) sees no CUDA device "
                         "(torch.cuda.is_available() is False): use device='cpu', or a CUDA build of torch on a GPU")
    return resolved
