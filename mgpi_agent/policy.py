"""A trained network as a decentralised policy for ``social_party_v0``.

:class:`MGpiPolicy` maps the env's observation dict to an action dict::

    policy = MGpiPolicy.from_checkpoint("runs/mgpi/checkpoint.pt", env=env, seed=0)
    observations, infos = env.reset(seed=0)
    while env.agents:
        observations, rewards, terminations, truncations, infos = env.step(policy(observations))

Every agent acts from its OWN observation only (the paper's decentralised execution):
the observations of all agents are stacked and run through the network in one batched
forward pass, but the network treats every row independently (no batch statistics, no
cross-row pooling), so changing one agent's observation changes only that agent's
action distribution. The forward pass runs on ``num_threads`` torch CPU threads (default
1: a few dozen rows gain nothing from more, and on a busy machine extra threads made a
600-step rollout 15 times slower here); torch's global setting is restored after
each call. Actions are drawn from the softmax of the logits with the
policy's own seeded :class:`torch.Generator` (``sample=True``), or are the arg-max
(``sample=False``); agents are drawn in the order of the observation dict. ``temperature``
divides the logits before sampling (1: the network's own distribution; below 1 sharper,
toward the arg-max) -- a rollout option, never used in training.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Mapping
from typing import Any

import numpy as np
import torch
from torch import nn

from mgpi_agent.devices import resolve_device
from mgpi_agent.run import load_run
from social_party_env.core.actions import SCENARIO_ACTIONS
from social_party_env.core.observation import Observation, ObservationLayout

__all__ = ["MGpiPolicy", "check_policy_actions", "check_policy_env"]


def _scenario_of(n_actions: int) -> str:
    for scenario, actions in SCENARIO_ACTIONS.items():
        if len(actions) == n_actions:
            return scenario
    return f"A={n_actions}"


def check_policy_env(n_actions: int, env: Any) -> None:
    """``ValueError`` unless a model predicting ``n_actions`` actions fits ``env``'s action space."""
    env_actions = int(getattr(env, "n_actions", -1))
    if env_actions < 0:
        env_actions = int(env.action_space(env.possible_agents[0]).n)
    check_policy_actions(n_actions, env_actions, getattr(env, "scenario", "?"))


def check_policy_actions(n_actions: int, env_actions: int, scenario: str) -> None:
    """``ValueError`` unless a model predicting ``n_actions`` actions fits a ``scenario`` of ``env_actions``."""
    if env_actions != n_actions:
        raise ValueError(
            f"the policy was trained on the {_scenario_of(n_actions)} scenario (A={n_actions} actions) "
            f"but the env is the {scenario} scenario with A={env_actions} actions: "
            f"use a checkpoint trained on the {scenario} scenario "
            f"(mgpi train --scenario {scenario}) or an env of scenario "
            f"{_scenario_of(n_actions)!r}"
        )


class MGpiPolicy:
    """A :class:`~mgpi_agent.models.ConversationPolicy` acting for every agent of an env.

    Args:
        model: the network (any architecture of :mod:`mgpi_agent.models`).
        layout: how the flat observations split into fields (``env.observation_layout``);
            its ``n_actions`` must be the model's.
        device: torch device of the forward pass.
        sample: draw from the softmax (``True``) or take the arg-max (``False``).
        seed: seed of the sampling generator (see :meth:`reset`).
        num_threads: torch CPU threads of the forward pass (``None``: torch's setting).
        scenario: the scenario it was trained on, when known (a run's spec, an env's).
        temperature: sampling from ``softmax(logits / temperature)`` (> 0; 1: the network's).

    Raises:
        ValueError: the layout's number of actions is not the model's, or the temperature is not > 0.
    """

    def __init__(
        self,
        model: nn.Module,
        layout: ObservationLayout,
        device: str | torch.device = "cpu",
        sample: bool = True,
        seed: int = 0,
        num_threads: int | None = 1,
        scenario: str | None = None,
        temperature: float = 1.0,
    ) -> None:
        if not float(temperature) > 0:
            raise ValueError(f"the sampling temperature must be > 0, got {temperature!r}")
        self.temperature = float(temperature)
        self.n_actions = int(model.config.n_actions)
        if layout.n_actions != self.n_actions:
            raise ValueError(
                f"the model predicts A={self.n_actions} actions ({_scenario_of(self.n_actions)} scenario) "
                f"but the observations encode A={layout.n_actions} ({_scenario_of(layout.n_actions)} "
                "scenario): use a checkpoint trained on the env's scenario"
            )
        self.device = resolve_device(device)  # a device this machine lacks: said now, not at the first step
        self.model = model.to(self.device).eval()
        self.layout = layout
        self.sample = bool(sample)
        self.seed = int(seed)
        if num_threads is not None and (isinstance(num_threads, bool) or not isinstance(num_threads, int)
                                        or num_threads < 1):
            raise ValueError(f"num_threads must be None or an integer >= 1, got {num_threads!r}")
        self.num_threads = num_threads
        self.scenario = scenario
        self.rules: str | None = None  # the rule set it imitated, when known (a run's spec)
        self.generator = torch.Generator(device=self.device)
        self.reset(seed)

    # ------------------------------------------------------------------ constructors

    @classmethod
    def from_model(
        cls,
        model: nn.Module,
        env: Any = None,
        *,
        n_neighbours: int | None = None,
        history: int | None = None,
        device: str | torch.device = "cpu",
        sample: bool = True,
        seed: int = 0,
        num_threads: int | None = 1,
        temperature: float = 1.0,
    ) -> MGpiPolicy:
        """A policy of ``model`` for ``env`` (its J, H and action space), or for the J and H given."""
        n_actions = int(model.config.n_actions)
        scenario = None
        if env is not None:
            check_policy_env(n_actions, env)
            layout, scenario = env.observation_layout, getattr(env, "scenario", None)
        elif n_neighbours is None or history is None:
            raise ValueError("MGpiPolicy.from_model needs an env, or both n_neighbours (J) and history (H)")
        else:
            layout = ObservationLayout(int(n_neighbours), int(history), n_actions)
        return cls(model, layout, device=device, sample=sample, seed=seed, num_threads=num_threads,
                   scenario=scenario, temperature=temperature)

    @classmethod
    def from_checkpoint(
        cls,
        path: str | os.PathLike[str],
        env: Any = None,
        *,
        device: str | torch.device = "cpu",
        sample: bool = True,
        seed: int = 0,
        num_threads: int | None = 1,
        temperature: float = 1.0,
    ) -> MGpiPolicy:
        """Load ``checkpoint.pt`` (of ``mgpi train``) as a policy, through :func:`~mgpi_agent.run.load_run`.

        With ``env`` the observation layout is the env's (any J, H: the networks accept
        both) and the env's action space is checked against the checkpoint's; without
        it, J and H are the run's.

        Raises:
            FileNotFoundError: no checkpoint at ``path``.
            ValueError: not a training checkpoint, or trained on another scenario than ``env``'s.
        """
        run = load_run(path, map_location=device)
        if env is not None:
            try:
                check_policy_env(run.model_config.n_actions, env)
            except ValueError as error:
                raise ValueError(f"checkpoint {path}: {error}") from None
        policy = cls.from_model(run.model, env, n_neighbours=run.n_neighbours, history=run.history,
                                device=device, sample=sample, seed=seed, num_threads=num_threads,
                                temperature=temperature)
        trained = (run.n_neighbours, run.history)
        if env is not None and (policy.layout.n_neighbours, policy.layout.history) != trained:
            warnings.warn(f"checkpoint {path} was trained with J = {trained[0]} neighbours and H = {trained[1]} "
                          f"steps, and this env observes J = {policy.layout.n_neighbours}, H = "
                          f"{policy.layout.history}: the policy runs, but on observations it was not trained on "
                          f"(make the env with n_neighbours={trained[0]}, history={trained[1]})", stacklevel=2)
        policy.scenario = run.spec.scenario
        policy.rules = run.spec.rules
        return policy

    # ------------------------------------------------------------------ acting

    def reset(self, seed: int | None = None) -> None:
        """Restart the sampling generator from ``seed`` (default: the policy's seed)."""
        if seed is not None:
            self.seed = int(seed)
        self.generator.manual_seed(self.seed)

    def _stack(self, observations: Mapping[str, Any]) -> Observation:
        values = list(observations.values())
        if isinstance(values[0], Mapping):  # observation_format="dict"
            fields = {
                name: torch.as_tensor(np.stack([np.asarray(v[name]) for v in values]), dtype=torch.float32)
                for name in Observation._fields
            }
            return Observation(**{k: t.to(self.device) for k, t in fields.items()})
        flat = np.stack([np.asarray(v, dtype=np.float32).reshape(-1) for v in values])
        if flat.shape[1] != self.layout.size:
            raise ValueError(
                f"observations have {flat.shape[1]} features but this policy expects {self.layout.size} "
                f"(J={self.layout.n_neighbours}, H={self.layout.history}, A={self.layout.n_actions}): "
                "build it with MGpiPolicy.from_checkpoint(path, env=env)"
            )
        return self.layout.split(torch.from_numpy(flat).to(self.device))

    @torch.no_grad()
    def logits(self, observations: Mapping[str, Any]) -> torch.Tensor:
        """``(n_agents, A)`` logits, rows in the order of ``observations``."""
        if not observations:
            return torch.zeros((0, self.n_actions))
        observation = self._stack(observations)
        if self.num_threads is None or self.device.type != "cpu":
            return self.model(observation).float()
        previous = torch.get_num_threads()
        torch.set_num_threads(self.num_threads)
        try:
            return self.model(observation).float()
        finally:
            torch.set_num_threads(previous)

    @torch.no_grad()
    def action_probs(self, observations: Mapping[str, Any]) -> dict[str, np.ndarray]:
        """Each agent's action distribution ``(A,)``."""
        probs = torch.softmax(self.logits(observations), dim=-1).cpu().numpy()
        return dict(zip(observations, probs))

    @torch.no_grad()
    def __call__(self, observations: Mapping[str, Any]) -> dict[str, int]:
        """One action per agent of ``observations`` (a drop-in for ``env.step``)."""
        if not observations:
            return {}
        logits = self.logits(observations)
        if self.sample:
            probs = torch.softmax(logits / self.temperature, dim=-1)
            chosen = torch.multinomial(probs, 1, generator=self.generator)[:, 0]
        else:
            chosen = logits.argmax(dim=-1)
        return {agent: int(a) for agent, a in zip(observations, chosen.cpu().tolist())}

    def __repr__(self) -> str:
        mode = (f"sample at temperature {self.temperature:g}" if self.temperature != 1 else "sample") \
            if self.sample else "greedy"
        return (
            f"MGpiPolicy({self.model.config.architecture}, A={self.n_actions}, J={self.layout.n_neighbours}, "
            f"H={self.layout.history}, {mode}, seed={self.seed})"
        )
