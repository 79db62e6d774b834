"""TorchRL over the native vector env: ``B`` parties as one ``EnvBase`` with ``batch_size=[B]``.

:class:`SocialPartyTorchRLEnv` steps :func:`social_party_v0.vector_env` and lays its arrays
out as TorchRL's multi-agent envs do (VMAS's convention: one group, ``"agents"``, of
``max_agents`` slots):

* ``("agents", "observation")`` ``(B, M, obs_dim)`` float32; ``("agents", "action")``
  ``(B, M)`` integers (``categorical_actions=False``: ``(B, M, n_actions)`` one-hot);
  ``("agents", "reward")`` ``(B, M, 1)``;
* ``("agents", "mask")`` ``(B, M)`` bool: the presence mask, False on empty slots (their
  observations and rewards are zeros, their actions ignored): mask them out of returns,
  advantages and losses (e.g. ``ClipPPOLoss.loss_mask_key = ("agents", "mask")``);
* ``("agents", "info", "group_id" | "expert_action")`` ``(B, M)`` int64: the ground-truth group
  (-1 on empty slots) and the scripted expert's action for the coming step;
* ``"done"`` / ``"terminated"`` / ``"truncated"`` ``(B, 1)`` per party: a party's episode is
  truncated after ``max_cycles`` steps (never terminated).

The vector env restarts a party in the same step its episode ends. TorchRL wants the step's
``"next"`` to hold the episode's last observation and a later ``reset`` (with a ``"_reset"``
mask, from ``rollout`` or a collector) to give the new one; so the step returns the final
observation, and ``reset`` hands out the new episode the vector env already started (no
world is drawn twice, so party ``b`` runs the episodes of ``parallel_env(seed=s + b)``). On
the step that ends an episode, its ``info`` entries are the ended episode's
(``infos["final_info"]``). A ``"_reset"`` of a party whose episode is running restarts that
party (``vector_env.reset(options={"parties": mask})``: it continues its generators, as
``parallel_env().reset()`` would); a full reset (no ``"_reset"``, or all parties) restarts
them all, seeded by :meth:`set_seed` when one was given.

Where the observations are computed: ``backend=None`` (the default) picks ``vector_env``'s
NumPy backend for a CPU ``device`` (the faster one on a CPU; the tensors then share NumPy's
memory) and its torch
backend on any other device (CUDA), where the observations never leave the GPU. Either
backend gives the same numbers bit for bit (``vector_env``'s own tests).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Categorical, Composite, OneHot, Unbounded
from torchrl.envs import EnvBase

from social_party_env.vector import SocialPartyVectorEnv, torch_device

__all__ = ["SocialPartyTorchRLEnv"]

GROUP = "agents"


class SocialPartyTorchRLEnv(EnvBase):
    """``num_envs`` parties as one TorchRL env (module docs); ``env_kwargs`` are ``vector_env``'s."""

    def __init__(
        self,
        num_envs: int = 8,
        device: Any = "cpu",
        categorical_actions: bool = True,
        backend: str | None = None,
        **env_kwargs: Any,
    ) -> None:
        from social_party_env import social_party_v0

        device = torch_device(device)  # a clear error for a name torch does not know, or CUDA without a GPU
        if backend is None:  # on a CPU NumPy computes the observations faster; tensors share its memory
            backend = "numpy" if device.type == "cpu" else "torch"
        if backend == "numpy" and device.type != "cpu":
            raise ValueError(f"backend='numpy' computes on the CPU: use backend='torch' for device={device}")
        self.vector_env: SocialPartyVectorEnv = social_party_v0.vector_env(
            num_envs=num_envs, backend=backend, device=device if backend == "torch" else None, **env_kwargs
        )
        super().__init__(device=device, batch_size=torch.Size([self.vector_env.num_envs]))
        self.categorical_actions = bool(categorical_actions)
        self.n_actions = self.vector_env.n_actions
        self.max_agents = self.vector_env.max_agents
        self._make_specs()
        self._seed: int | None = None
        # parties whose new episode the vector env has started but TorchRL has not been given yet
        self._restarted = np.zeros(self.vector_env.num_envs, dtype=bool)
        self._started: TensorDict | None = None

    def _make_specs(self) -> None:
        B, M = self.batch_size[0], self.max_agents
        # Unbounded, not Bounded: TorchRL's Bounded stores (B, M, obs_dim) copies of the bounds
        # (GBs at B = 4096); one slot's bounds are vector_env.single_observation_space's
        observation = Unbounded(shape=(B, M, self.vector_env.observation_layout.size), dtype=torch.float32,
                                device=self.device)
        if self.categorical_actions:
            action = Categorical(n=self.n_actions, shape=(B, M), dtype=torch.int64, device=self.device)
        else:
            action = OneHot(n=self.n_actions, shape=(B, M, self.n_actions), dtype=torch.int64, device=self.device)
        integers = {"shape": (B, M), "dtype": torch.int64, "device": self.device}
        info = Composite(group_id=Unbounded(**integers), expert_action=Unbounded(**integers), shape=(B, M))
        self.observation_spec = Composite(
            {GROUP: Composite(
                observation=observation,
                mask=Categorical(n=2, shape=(B, M), dtype=torch.bool, device=self.device),
                info=info,
                shape=(B, M),
            )},
            shape=(B,),
        )
        self.action_spec = Composite({GROUP: Composite(action=action, shape=(B, M))}, shape=(B,))
        self.reward_spec = Composite(
            {GROUP: Composite(reward=Unbounded(shape=(B, M, 1), device=self.device), shape=(B, M))}, shape=(B,)
        )
        flag = {"n": 2, "shape": (B, 1), "dtype": torch.bool, "device": self.device}
        self.done_spec = Composite(
            done=Categorical(**flag), terminated=Categorical(**flag), truncated=Categorical(**flag), shape=(B,)
        )

    # --- TorchRL's hooks ---------------------------------------------------------------------

    def _set_seed(self, seed: int | None) -> None:
        """The next full reset seeds party ``b`` with ``seed + b``."""
        self._seed = None if seed is None else int(seed)

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs: Any) -> TensorDictBase:
        parties = self._parties_to_reset(tensordict)
        if parties.all() and self._restarted.all() and self._seed is None and self._started is not None:
            pass  # every party already restarted (same-step auto-reset): hand the new episodes out
        elif parties.all():
            observations, infos = self._tensors(*self.vector_env.reset(seed=self._seed))
            self._seed = None
            self._started = self._agents(observations, infos)
        elif not self._restarted[parties].all():  # parties stopped mid-episode: restart them
            running = parties & ~self._restarted
            observations, infos = self._tensors(*self.vector_env.reset(options={"parties": running}))
            self._started = self._agents(observations, infos)
        self._restarted[parties] = False
        return self._reset_output()

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        actions = tensordict.get((GROUP, "action"), None)
        if actions is None:
            raise KeyError(f"step(): the tensordict has no {(GROUP, 'action')!r} entry; put the actions there, "
                           f"shape (num_envs, max_agents) = {tuple(self.batch_size) + (self.max_agents,)}"
                           f"{'' if self.categorical_actions else ' x n_actions (one-hot)'}")
        if not self.categorical_actions:
            actions = actions.argmax(-1)
        if self._started is None:
            raise RuntimeError("step() called before reset()")
        mask_before = self._started.get("mask")  # the presence of the observation acted on
        observations, rewards, _, _, infos = self.vector_env.step(actions)
        observations, infos = self._tensors(observations, infos)
        rewards = torch.as_tensor(rewards, device=self.device).to(torch.float32)
        ended = infos.get("_final_observation")
        ended = torch.zeros(self.batch_size, dtype=torch.bool, device=self.device) if ended is None else ended
        self._started = self._agents(observations, infos)
        self._restarted = ended.cpu().numpy().copy()
        agents = self._agents(observations, infos)  # its own TensorDicts over the same tensors (no copy)
        if ended.any():
            # the step ends these parties' episodes: "next" is their last observation
            final = infos["final_observation"]
            agents.set("observation", torch.where(ended[:, None, None], final, observations))
            agents.set("mask", torch.where(ended[:, None], mask_before, agents.get("mask")))
            last = infos["final_info"]  # the ended episodes' groups and expert actions
            for name in ("group_id", "expert_action"):
                entry = agents.get(("info", name))
                agents.set(("info", name), torch.where(ended[:, None], last[name].to(entry.dtype), entry))
        agents.set("reward", rewards.unsqueeze(-1))
        done = ended.unsqueeze(-1)
        return TensorDict(
            {GROUP: agents, "done": done, "terminated": torch.zeros_like(done), "truncated": done.clone()},
            batch_size=self.batch_size,
            device=self.device,
        )

    # --- tensordicts --------------------------------------------------------------------------

    def _parties_to_reset(self, tensordict: TensorDictBase | None) -> np.ndarray:
        if tensordict is None or "_reset" not in tensordict.keys():
            return np.ones(self.batch_size[0], dtype=bool)
        return tensordict.get("_reset").reshape(self.batch_size).cpu().numpy().astype(bool)

    def _tensors(self, observations: Any, infos: dict[str, Any]) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """The vector env's arrays as tensors on the env's device (NumPy ones without a copy on a CPU)."""
        def tensor(value: Any) -> Any:
            if isinstance(value, dict):
                return {name: tensor(v) for name, v in value.items()}
            return torch.as_tensor(value, device=self.device)

        return torch.as_tensor(observations, device=self.device), tensor(infos)

    def _agents(self, observations: torch.Tensor, infos: dict[str, Any]) -> TensorDict:
        info = TensorDict(
            group_id=infos["group_id"].to(torch.int64), expert_action=infos["expert_action"].to(torch.int64),
            batch_size=observations.shape[:2], device=self.device,
        )
        return TensorDict(
            observation=observations, mask=infos["present"].to(torch.bool), info=info,
            batch_size=observations.shape[:2], device=self.device,
        )

    def _reset_output(self) -> TensorDict:
        done = torch.zeros((*self.batch_size, 1), dtype=torch.bool, device=self.device)
        return TensorDict(
            {GROUP: self._started.clone(), "done": done, "terminated": done.clone(), "truncated": done.clone()},
            batch_size=self.batch_size,
            device=self.device,
        )
