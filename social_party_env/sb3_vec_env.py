"""Stable-Baselines3 over the native vector env: every (party, slot) pair is one SB3 env.

:class:`PartySlotsVecEnv` wraps :func:`social_party_v0.vector_env` (NumPy backend) as an
SB3 ``VecEnv`` of ``num_envs = B * max_agents`` envs: SB3 index ``b * max_agents + i`` is
slot ``i`` (``guest_i``) of party ``b``. No SuperSuit in the path, and one batched step for
every party instead of one PettingZoo step per party.

* Observations ``(B * max_agents, obs_dim)`` float32, actions ``(B * max_agents,)`` integers.
* A slot is done when its party's episode ends (truncation after ``max_cycles`` steps):
  SB3 then gets the next episode's first observation, with the last one of the episode in
  ``infos[i]["terminal_observation"]`` and ``infos[i]["TimeLimit.truncated"] = True`` (so
  PPO bootstraps from it) for the slots that were present.
* ``infos[i]["present"]``: whether slot ``i`` has a person in the observation returned
  (the next episode's, on a done step). Absent slots get zero observations and reward 0,
  and their actions are ignored. :attr:`PartySlotsVecEnv.last_step_present` is the
  presence of the step just taken (the slots whose rewards are real).
* ``seed(s)``: the next reset seeds party ``b`` with ``s + b`` (as ``vector_env`` does).
* ``get_attr`` / ``set_attr`` / ``env_method`` act on the vector env, which all slots share.

:class:`PresentSlotsRolloutBuffer` keeps absent slots out of PPO's losses and advantage
normalisation (``PPO(..., rollout_buffer_class=PresentSlotsRolloutBuffer,
rollout_buffer_kwargs={"vec_env": vec})``), and :func:`evaluate_present` scores a model over
present slots only. Importing this module imports SB3 (the ``sb3`` extra), not SuperSuit.
"""

from __future__ import annotations

import inspect
from collections.abc import Generator, Sequence
from numbers import Integral
from typing import Any

import numpy as np
from stable_baselines3.common.buffers import RolloutBuffer
from stable_baselines3.common.type_aliases import RolloutBufferSamples
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices

from social_party_env.env import MAX_CYCLES, REWARD_MODES, SocialPartyEnv, _check_int
from social_party_env.vector import SocialPartyVectorEnv

#: What ``vector_env(...)`` is built from: not attributes to set later (``set_attr`` refuses them).
_BUILD_ARGUMENTS = frozenset(inspect.signature(SocialPartyEnv.__init__).parameters) | {"num_envs", "backend", "device"}

__all__ = ["PartySlotsVecEnv", "PresentSlotsRolloutBuffer", "evaluate_present", "sb3_vec_env"]

_ROLLOUT_FIELDS = ("observations", "actions", "values", "log_probs", "advantages", "returns")


def sb3_vec_env(num_parties: int = 4, **env_kwargs: Any) -> PartySlotsVecEnv:
    """``num_parties`` parties as one SB3 ``VecEnv`` of ``num_parties * max_agents`` slots.

    ``env_kwargs`` are ``vector_env``'s (``scenario``, ``layouts``, ``history``, ``max_cycles``, ...).
    """
    from social_party_env import social_party_v0

    if "num_envs" in env_kwargs:
        raise TypeError("sb3_vec_env counts parties: give num_parties=B (SB3 then sees B * max_agents envs), "
                        "not num_envs")
    if isinstance(num_parties, bool) or not isinstance(num_parties, Integral) or num_parties < 1:
        raise ValueError(f"num_parties must be an integer >= 1, got {num_parties!r}")
    return PartySlotsVecEnv(social_party_v0.vector_env(num_envs=num_parties, **env_kwargs))


class PartySlotsVecEnv(VecEnv):
    """An SB3 ``VecEnv`` over a NumPy :class:`~social_party_env.vector.SocialPartyVectorEnv` (module docs)."""

    def __init__(self, vector_env: SocialPartyVectorEnv) -> None:
        if not isinstance(vector_env, SocialPartyVectorEnv):
            raise TypeError(
                f"PartySlotsVecEnv wraps social_party_v0.vector_env(...), got {type(vector_env).__name__}"
            )
        if vector_env.backend != "numpy":
            raise ValueError(
                f"PartySlotsVecEnv needs vector_env(backend='numpy') (SB3 steps NumPy arrays), "
                f"got backend={vector_env.backend!r}"
            )
        self.vector_env = vector_env
        #: the vector env's own attributes and methods, as built (``set_attr`` refuses them, but for a few)
        self._built_attributes = frozenset(dir(vector_env))
        self.n_parties, self.max_agents = vector_env.num_envs, vector_env.max_agents
        #: the presence of each slot in the step just taken (its reward is real where True)
        self.last_step_present = np.zeros(self.n_parties * self.max_agents, dtype=bool)
        self._present = self.last_step_present.copy()
        self._actions: np.ndarray | None = None
        super().__init__(
            self.n_parties * self.max_agents, vector_env.single_observation_space, vector_env.single_action_space
        )

    # --- the VecEnv contract -------------------------------------------------------------

    def reset(self) -> np.ndarray:
        seed = self._seeds[0]  # seed(s) asked for s + index; party b gets s + b from vector_env
        observations, infos = self.vector_env.reset(seed=seed, options=self._options[0] or None)
        self._reset_seeds()
        self._reset_options()
        self._present = self._flat(infos["present"])
        self.reset_infos = self._slot_infos(infos)
        return self._flat(observations)

    def seed(self, seed: int | None = None) -> list[int | None]:
        """Seed the next reset: party ``b`` (slots ``b * max_agents ...``) gets ``seed + b``."""
        if seed is None:  # fresh entropy, as SB3's VecEnv.seed (but not from NumPy's global state)
            seed = int(np.random.SeedSequence().generate_state(1, np.uint32)[0])
        if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, Integral) or int(seed) < 0:
            raise ValueError(f"seed(...) must be None or a non-negative integer, got {seed!r}")
        self._seeds = [int(seed)] * self.num_envs
        return [int(seed) + index // self.max_agents for index in range(self.num_envs)]

    def step_async(self, actions: np.ndarray) -> None:
        actions = np.asarray(actions)
        if actions.size != self.num_envs:
            raise ValueError(
                f"step() takes one action per slot, {self.num_envs} = {self.n_parties} parties x {self.max_agents} "
                f"slots, got an array of shape {actions.shape}"
            )
        self._actions = actions

    def step_wait(self):
        if self._actions is None:
            raise RuntimeError("step_wait() called without step_async(actions)")
        actions = self._actions.reshape(self.n_parties, self.max_agents)
        self._actions = None
        observations, rewards, _, _, infos = self.vector_env.step(actions)  # it checks dtype and range
        self.last_step_present = self._present
        slot_infos = self._slot_infos(infos)
        ended = infos.get("_final_observation", np.zeros(self.n_parties, dtype=bool))
        dones = np.repeat(ended, self.max_agents)
        if ended.any():
            final = infos["final_observation"].reshape(self.num_envs, -1)
            for index in np.flatnonzero(dones & self.last_step_present).tolist():
                slot_infos[index]["terminal_observation"] = final[index]
                slot_infos[index]["TimeLimit.truncated"] = True  # the episode was cut, not ended: bootstrap
        self._present = self._flat(infos["present"])
        return self._flat(observations), self._flat(rewards).astype(np.float32), dones, slot_infos

    def close(self) -> None:
        self.vector_env.close()

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """The vector env's attribute, once per slot asked for (all slots share it)."""
        if attr_name == "render_mode" and not hasattr(self.vector_env, attr_name):
            value = None  # VecEnv.__init__ asks; vector_env does not render
        else:
            value = getattr(self.vector_env, attr_name)
        return [value for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        """Set an attribute of the vector env; every slot shares it, so ``indices`` must cover
        them all. Of its own attributes, the ones it reads at every step may change
        (``max_cycles``, an integer in 1 .. MAX_CYCLES; ``reward_mode``, one of REWARD_MODES);
        what it is built from (``num_envs``, ``history``, ``layouts``, ``params`` ...) is
        refused: set here, it would not change what it does, or would break it. A name of the
        user's own is set as given, and may be set again."""
        if attr_name == "max_cycles":
            _check_int("max_cycles", value, 1, MAX_CYCLES)
            value = int(value)
        elif attr_name == "reward_mode":
            if value not in REWARD_MODES:
                raise ValueError(f"reward_mode must be one of {REWARD_MODES}, got {value!r}")
        elif attr_name in _BUILD_ARGUMENTS or attr_name in self._built_attributes:
            raise AttributeError(
                f"set_attr({attr_name!r}): the vector env's {attr_name} is fixed when it is built; make a new "
                f"sb3_vec_env(...) with the value you want"
            )
        if sorted(self._get_indices(indices)) != list(range(self.num_envs)):
            raise ValueError(
                f"set_attr({attr_name!r}) on some slots only: the {self.num_envs} slots share one vector env, "
                "so an attribute is set for all of them (leave indices out)"
            )
        setattr(self.vector_env, attr_name, value)

    def env_method(self, method_name: str, *method_args: Any, indices: VecEnvIndices = None, **method_kwargs: Any) -> list[Any]:
        """Call the vector env's method once; its result is given for each slot asked for."""
        result = getattr(self.vector_env, method_name)(*method_args, **method_kwargs)
        return [result for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]  # no Gymnasium wrapper (Monitor ...) inside

    # --- arrays ----------------------------------------------------------------------------

    def _flat(self, array: np.ndarray) -> np.ndarray:
        return np.asarray(array).reshape(self.num_envs, *np.shape(array)[2:])

    def _slot_infos(self, infos: dict[str, Any]) -> list[dict[str, Any]]:
        present = self._flat(infos["present"]).tolist()
        groups = self._flat(infos["group_id"]).tolist()
        expert = self._flat(infos["expert_action"]).tolist()
        return [
            {"present": p, "group_id": g, "expert_action": e} for p, g, e in zip(present, groups, expert, strict=True)
        ]


class PresentSlotsRolloutBuffer(RolloutBuffer):
    """PPO's rollout buffer that gives minibatches of present slots only.

    Returns and advantages are computed per slot as SB3 does (a slot's GAE never mixes with
    another's, and a party's end cuts it); absent slots' samples are then left out of every
    minibatch, so of the policy, value and entropy losses and of the per-minibatch
    advantage normalisation. Needs ``rollout_buffer_kwargs={"vec_env": <PartySlotsVecEnv>}``.
    """

    def __init__(self, *args: Any, vec_env: PartySlotsVecEnv, **kwargs: Any) -> None:
        if not isinstance(vec_env, PartySlotsVecEnv):
            raise TypeError(f"PresentSlotsRolloutBuffer reads presence from a PartySlotsVecEnv, got {type(vec_env).__name__}")
        self.vec_env = vec_env
        super().__init__(*args, **kwargs)

    def reset(self) -> None:
        self.present = np.zeros((self.buffer_size, self.n_envs), dtype=bool)
        super().reset()

    def add(self, *args: Any, **kwargs: Any) -> None:
        # PPO adds the observation the step was taken on after that step: its presence is the step's
        self.present[self.pos] = self.vec_env.last_step_present
        super().add(*args, **kwargs)

    def get(self, batch_size: int | None = None) -> Generator[RolloutBufferSamples, None, None]:
        if not self.full:
            raise RuntimeError("PresentSlotsRolloutBuffer.get() before the rollout is complete")
        if not self.generator_ready:
            for name in _ROLLOUT_FIELDS:
                setattr(self, name, self.swap_and_flatten(getattr(self, name)))
            self.generator_ready = True
        present = np.flatnonzero(self.swap_and_flatten(self.present))  # the same (env, step) order
        # np.random as SB3's own RolloutBuffer.get: seeded by PPO(seed=...) through set_random_seed
        indices = np.random.permutation(present)
        size = batch_size or len(indices)
        for start in range(0, len(indices), size):
            yield self._get_samples(indices[start : start + size])


def evaluate_present(
    model: Any,
    vec_env: Any,
    n_eval_episodes: int = 10,
    deterministic: bool = True,
    seed: int | None = None,
) -> tuple[float, float]:
    """SB3's ``evaluate_policy`` for padded parties: mean and std of present people's episode returns.

    An episode here is one person's episode (SB3 also counts one per slot); slots whose
    ``infos["present"]`` is false are left out. The loop runs until at least ``n_eval_episodes``
    such episodes have ended. Divide by ``max_cycles`` for the mean reward per agent-step.
    The infos of a step that ends an episode describe the next episode (SuperSuit's vector env
    and :class:`PartySlotsVecEnv` alike), so presence is read when an episode starts.
    """
    if n_eval_episodes < 1:
        raise ValueError(f"n_eval_episodes must be at least 1, got {n_eval_episodes}")
    if seed is not None:
        vec_env.seed(seed)
    observations = vec_env.reset()
    present = _presence(vec_env.reset_infos)
    if not present.any():
        raise ValueError("evaluate_present: no slot is present (infos lack 'present'?)")
    returns = np.zeros(vec_env.num_envs)
    finished: list[float] = []
    while len(finished) < n_eval_episodes:
        actions, _ = model.predict(observations, deterministic=deterministic)
        observations, rewards, dones, infos = vec_env.step(actions)
        returns += rewards
        ended = np.flatnonzero(dones)
        finished.extend(returns[i] for i in ended if present[i])
        returns[ended] = 0.0
        if ended.size:
            present[ended] = _presence([infos[i] for i in ended])
    values = np.asarray(finished, dtype=np.float64)
    return float(values.mean()), float(values.std())


def _presence(infos: Sequence[dict]) -> np.ndarray:
    return np.array([bool(info.get("present", 0)) for info in infos], dtype=bool)
