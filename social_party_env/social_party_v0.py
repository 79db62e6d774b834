"""
# Social Party

Conversation in a crowd: several groups of people, each talking in turn. Every
agent chooses its conversational action (speak, listen, get distracted, strongly
or weakly address someone, respond, and in the dynamic scenario walk to another
group); the world does the rest (gaze, addressees, walking, joining). A scripted
expert follows the turn-taking rules of the MGpi paper (Sanghvi et al., AAMAS 2020):
by default (`rules="paper"`) those of the authors' public simulator, rule for rule
(`docs/fidelity.md` lists every departure); `rules="attentive"` is this project's
alternative. A person alone converses with an invisible partner, as in the authors'
simulator; it is no agent, and nothing about it is observed.

| Import               | `from social_party_env import social_party_v0`          |
|----------------------|---------------------------------------------------------|
| Actions              | Discrete                                                |
| Parallel API         | Yes                                                     |
| Manual Control       | No                                                      |
| Agents               | `agents = ['guest_0', ..., 'guest_{n-1}']`              |
| Agents (max)         | 14 (procedural), 20 (procedural-wide); else the largest scene |
| Action Shape         | (1)                                                     |
| Action Values        | Discrete(6) static, Discrete(7) dynamic                 |
| Observation Shape    | (J·H·(4+A) + H·A + J,): 2097 for J=12, H=15, A=7        |
| Observation Values   | float32; see "Observation space"                        |
| State Shape          | (max_agents · (5 + A),)                                 |

## Actions

`SPEAKING=0, LISTENING=1, DISTRACTED=2, STRONGLY_ADDRESSING=3, WEAKLY_ADDRESSING=4,
RESPONDING=5` and, in the dynamic scenario, `MOVING=6` (`social_party_env.Action`).

## Observation space

The paper's state S_t^m, for each agent m, over its J nearest neighbours now and a
history of H steps (oldest first), flattened in this order (`ObservationLayout`
splits it back): `rel_gaze` (J, H, 2), the neighbours' gazes rotated into m's
frame (m's gaze along +x at each step); `rel_pos` (J, H, 2), their positions
relative to m in that frame, metres; `neighbour_actions` (J, H, A) one-hot;
`own_actions` (H, A) one-hot; `mask` (J,) 1 for a real neighbour, 0 for padding.
Before H steps exist the history repeats the initial state.
`observation_format="dict"` gives the same fields as a `Dict` space.

## Rewards

`reward="expert"` (default): the probability the expert assigns to the action the
agent took, so that RL agents learn the social protocol. `reward="none"`: zeros.

## Infos

`infos[agent] = {"group_id": int, "expert_action": int}`: the ground-truth group
(for evaluation only, never in observations) and the expert's sampled action for
the coming step, so `env.step({a: infos[a]["expert_action"] for a in env.agents})`
runs the expert.

## Arguments

``` python
social_party_v0.parallel_env(scenario="static", layouts="procedural", data_dir=None,
    n_neighbours=12, history=15, max_cycles=600, reward="expert",
    observation_format="flat", params=None, render_mode=None, rules=None,
    pad_agents=False)
```

`scenario`: `"static"` or `"dynamic"`.
`layouts`: `"procedural"`, `"procedural-wide"` (scenes of every density, up to 20 people),
`"synthetic"`, `"coffee_break"`, `"cocktail_party"`, `"real"`,
a folder of `.mat` files in the public format, or a sequence of `Layout`.
`data_dir`: folder of the data sets (default: `$SOCIAL_PARTY_DATA`).
`n_neighbours`: J. `history`: H (steps). `max_cycles`: steps before truncation.
`params`: a `WorldParams` with every rule's constant.
`rules`: the expert's rule set, `"paper"` (default) or `"attentive"`.
`render_mode`: `None`, `"rgb_array"` or `"human"`.
`pad_agents`: `True` lists every possible agent at every step (see "Fixed agent set").

## Fixed agent set

A party has 5 to 14 people, so `agents` changes from episode to episode. Libraries that
need one fixed set of agents (SuperSuit's vector envs, TorchRL, BenchMARL, Tianshou) take
`parallel_env(pad_agents=True)`: `agents == possible_agents` at every step; a slot with
nobody in the scene gets zero observations and zero reward, its actions are ignored, and
`infos[slot]["present"]` is 0 (1 for real people). It is `wrappers.pad_agents_v0(parallel_env())`.

## Many parties at once

`vector_env(num_envs=B, backend="numpy"|"torch", device=None, **arguments above)` steps B
parties as one batch: arrays `(B, max_agents, ...)`, absent slots masked by
`infos["present"]`, same-step auto-reset with `infos["final_observation"]`; party b of
`reset(seed=s)` is `parallel_env().reset(seed=s + b)`, bit for bit (`docs/env.md`).

## Limits

`max_cycles` <= 100,000 (`env.MAX_CYCLES`). A layout may span at most 25 m between its two
farthest people (`env.MAX_LAYOUT_SPAN_M`): the observation Box bounds `rel_pos` at +/-30 m
(`env.POSITION_BOUND_M`), so that bounds-based normalisers see real distances; a layout in
other units (a folder in millimetres read at `scale=1.0`) is refused at `reset()`.

## Version History

* v0: initial release (0.1.0)
"""

from __future__ import annotations

import inspect
from typing import Any

from pettingzoo.utils import wrappers
from pettingzoo.utils.conversions import parallel_to_aec_wrapper

from social_party_env.core.params import WorldParams
from social_party_env.env import SocialPartyEnv
from social_party_env.vector import SocialPartyVectorEnv
from social_party_env.wrappers import PadAgents, pad_agents_v0

__all__ = ["env", "parallel_env", "raw_env", "vector_env", "metadata"]

metadata = SocialPartyEnv.metadata


def parallel_env(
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
    pad_agents: bool = False,
) -> SocialPartyEnv | PadAgents:
    """The native parallel env (simultaneous moves).

    Args:
        scenario: ``"static"`` (6 actions) or ``"dynamic"`` (adds walking to another group).
        layouts: ``"procedural"``, ``"procedural-wide"``, ``"synthetic"``, ``"coffee_break"``,
            ``"cocktail_party"``, ``"real"``, a folder of ``.mat`` files in the public format, or a sequence of
            :class:`~social_party_env.Layout`.
        data_dir: folder of the data sets (default: ``$SOCIAL_PARTY_DATA``).
        n_neighbours: J, neighbour slots per observation (1 .. 64).
        history: H, steps of history per observation (1 .. 256).
        max_cycles: steps before truncation (1 .. 100,000).
        reward: ``"expert"`` (the expert's probability of the action taken) or ``"none"``.
        observation_format: ``"flat"`` (one float32 vector) or ``"dict"`` (a ``Dict`` space).
        params: a :class:`~social_party_env.WorldParams` with every rule's constant
            (default: ``WorldParams(scenario=scenario, rules=rules)``).
        render_mode: ``None``, ``"rgb_array"`` or ``"human"``.
        rules: the expert's rule set, ``"paper"`` (the authors' simulator, the default) or
            ``"attentive"``; ``None``: ``params.rules``, else ``"paper"``.
        pad_agents: list every possible agent at every step (absent slots zero-filled,
            ``infos[a]["present"] == 0``), for libraries that need a fixed agent set; the
            result is ``wrappers.pad_agents_v0`` over the env.

    Returns:
        A :class:`~social_party_env.env.SocialPartyEnv`, or a
        :class:`~social_party_env.wrappers.PadAgents` over one with ``pad_agents=True``.
    """
    base = SocialPartyEnv(
        scenario=scenario, layouts=layouts, data_dir=data_dir, n_neighbours=n_neighbours,
        history=history, max_cycles=max_cycles, reward=reward, observation_format=observation_format,
        params=params, render_mode=render_mode, rules=rules,
    )
    if not isinstance(pad_agents, bool):
        raise TypeError(f"pad_agents must be True or False, got {pad_agents!r}")
    return pad_agents_v0(base) if pad_agents else base


def vector_env(num_envs: int = 8, *, backend: str = "numpy", device: Any = None, **kwargs: Any) -> SocialPartyVectorEnv:
    """``num_envs`` parties stepped as one batch (:mod:`social_party_env.vector`).

    Arguments as for :func:`parallel_env` (but ``observation_format``, ``render_mode`` and
    ``pad_agents``: the arrays are flat and every slot is listed), plus ``backend``
    (``"numpy"`` or ``"torch"``) and ``device`` (torch: where the arrays live, e.g.
    ``"cuda"``). ``reset(seed=s)`` seeds party b with ``s + b``: party b is then
    ``parallel_env().reset(seed=s + b)``, step for step, bit for bit.
    """
    for name in ("observation_format", "render_mode", "pad_agents"):
        if name in kwargs:
            raise TypeError(f"vector_env() takes no {name!r}: its arrays are flat, every slot listed, nothing drawn")
    return SocialPartyVectorEnv(num_envs=num_envs, backend=backend, device=device, **kwargs)


def raw_env(**kwargs: Any):
    """The bare AEC (turn-based) conversion of :func:`parallel_env`, without any wrapper.

    Arguments as for :func:`parallel_env` (``pad_agents=True``: every possible agent takes its
    turn, absent slots zero-filled). Returns PettingZoo's
    ``pettingzoo.utils.conversions.parallel_to_aec_wrapper`` over the parallel env, as is
    (``pettingzoo.utils.parallel_to_aec`` would add an ``OrderEnforcingWrapper``);
    :func:`env` adds PettingZoo's standard wrappers.
    """
    return parallel_to_aec_wrapper(parallel_env(**kwargs))


def env(**kwargs: Any):
    """The AEC version with PettingZoo's standard wrappers: :func:`raw_env` inside
    ``AssertOutOfBoundsWrapper`` (actions checked) and ``OrderEnforcingWrapper`` (``reset``
    before ``step``).

    Arguments as for :func:`parallel_env` (``pad_agents=True`` too, as for :func:`raw_env`).
    """
    return wrappers.OrderEnforcingWrapper(wrappers.AssertOutOfBoundsWrapper(raw_env(**kwargs)))


def _aec_signature() -> inspect.Signature:
    """:func:`parallel_env`'s keyword arguments, ``pad_agents`` included (every slot takes its turn)."""
    signature = inspect.signature(parallel_env)
    keep = [p.replace(kind=inspect.Parameter.KEYWORD_ONLY) for p in signature.parameters.values()]
    return signature.replace(parameters=keep, return_annotation=inspect.Signature.empty)


# help() and IDEs show the real arguments, declared once in parallel_env
raw_env.__signature__ = env.__signature__ = _aec_signature()  # type: ignore[attr-defined]
