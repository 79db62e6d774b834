"""Stable-Baselines3 over SuperSuit's vector env of a padded party, with the gaps closed.

SuperSuit 3.11 turns a fixed-slot parallel env (``parallel_env(pad_agents=True)``) into an
SB3 ``VecEnv`` (``pettingzoo_env_to_vec_env_v1`` + ``concat_vec_envs_v1``), but three things
of SB3's ``VecEnv`` contract do not hold there:

* ``PPO(seed=s)`` calls ``VecEnv.seed(s)``, which SuperSuit's ``ConcatVecEnv`` lacks
  (``AttributeError``); so do ``get_attr`` / ``set_attr`` / ``env_method``.
* SB3's ``evaluate_policy`` counts every slot as an env, padding included: absent slots
  earn reward 0 for ever, and with few episodes it returns ``0.0``.

:func:`supersuit_vec_env` builds the vector env with ``seed`` (applied at the next reset, as
SB3 does), ``get_attr``, ``set_attr`` and ``env_method`` working slot by slot (each slot reads
its copy of the party), and :func:`evaluate_present` scores a model over present slots only.
Importing this module imports SuperSuit and SB3 (the ``sb3`` extra). The recommended path,
without SuperSuit and faster, is :mod:`social_party_env.sb3_vec_env` (where
:func:`evaluate_present` lives; it is re-exported here).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import supersuit as ss
from supersuit.vector.sb3_vector_wrapper import SB3VecEnvWrapper

from social_party_env.sb3_vec_env import evaluate_present
from social_party_env.wrappers import PadAgents

__all__ = ["PartyVecEnv", "evaluate_present", "supersuit_vec_env"]


class PartyVecEnv(SB3VecEnvWrapper):
    """SuperSuit's SB3 wrapper plus ``seed``, ``get_attr``, ``set_attr`` and ``env_method``."""

    def __init__(self, venv: Any) -> None:
        super().__init__(venv)
        self._next_seed: int | None = None
        copies = [sub.par_env for sub in venv.vec_envs]
        slots = venv.vec_envs[0].num_envs
        #: the parallel env (one party) behind each slot
        self.slot_envs = [copies[i // slots] for i in range(self.num_envs)]

    def seed(self, seed: int | None = None) -> list[int | None]:
        """Seed the next reset: copy ``k`` of the party gets ``seed + k`` (SuperSuit's rule)."""
        self._next_seed = None if seed is None else int(seed)
        return [None if seed is None else int(seed) + i for i in range(len(self.venv.vec_envs))]

    def reset(self, seed: int | None = None, options: dict | None = None) -> np.ndarray:
        if seed is not None:
            self.seed(seed)
        observations, self.reset_infos = self.venv.reset(seed=self._next_seed, options=options)
        self._next_seed = None
        return observations

    def _slots(self, indices: Any) -> list[int]:
        if indices is None:
            return list(range(self.num_envs))
        if isinstance(indices, int):
            return [indices]
        return list(indices)

    def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
        return [getattr(self.slot_envs[i], attr_name) for i in self._slots(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
        for env in {id(self.slot_envs[i]): self.slot_envs[i] for i in self._slots(indices)}.values():
            setattr(env, attr_name, value)

    def env_method(self, method_name: str, *args: Any, indices: Any = None, **kwargs: Any) -> list[Any]:
        return [getattr(self.slot_envs[i], method_name)(*args, **kwargs) for i in self._slots(indices)]


def supersuit_vec_env(env: Any, n_copies: int = 1) -> PartyVecEnv:
    """An SB3 ``VecEnv`` of ``n_copies`` copies of ``env``, one slot per possible agent.

    Args:
        env: a fixed-slot parallel env, ``social_party_v0.parallel_env(pad_agents=True, ...)``.
        n_copies: copies of the party, stepped in this process (SuperSuit ``num_cpus=0``).
    """
    if not isinstance(env, PadAgents):
        raise TypeError(
            f"supersuit_vec_env needs a fixed set of agents, got {type(env).__name__}: pass "
            "social_party_v0.parallel_env(pad_agents=True, ...)"
        )
    if not isinstance(n_copies, int) or n_copies < 1:
        raise ValueError(f"n_copies must be a positive integer, got {n_copies!r}")
    vec = ss.pettingzoo_env_to_vec_env_v1(env)
    vec = ss.concat_vec_envs_v1(vec, n_copies, num_cpus=0, base_class="gymnasium")
    return PartyVecEnv(vec)
