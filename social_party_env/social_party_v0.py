"""
# Social Party

Conversation in a crowd: several groups of people, each talking in turn. Every
agent chooses its conversational action (speak, listen, get distracted, strongly
or weakly address someone, respond, and in the dynamic scenario walk to another
group); the world does the rest (gaze, addressees, walking, joining). A scripted
expert follows the turn-taking rules of the MGpi paper (Sanghvi et al., AAMAS 2020).

| Import               | `from social_party_env import social_party_v0`          |
|----------------------|---------------------------------------------------------|
| Actions              | Discrete                                                |
| Parallel API         | Yes                                                     |
| Manual Control       | No                                                      |
| Agents               | `agents = ['guest_0', ..., 'guest_{n-1}']`              |
| Agents (max)         | 14 (procedural); the largest scene of the layout source |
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
    observation_format="flat", params=None, render_mode=None)
```

`scenario`: `"static"` or `"dynamic"`.
`layouts`: `"procedural"`, `"synthetic"`, `"coffee_break"`, `"cocktail_party"`, `"real"`,
a folder of `.mat` files in the public format, or a sequence of `Layout`.
`data_dir`: folder of the data sets (default: `$SOCIAL_PARTY_DATA`).
`n_neighbours`: J. `history`: H (steps). `max_cycles`: steps before truncation.
`params`: a `WorldParams` with every rule's constant.
`render_mode`: `None`, `"rgb_array"` or `"human"`.

## Version History

* v0: initial release (0.1.0)
"""

from __future__ import annotations

from pettingzoo.utils import parallel_to_aec, wrappers

from social_party_env.env import SocialPartyEnv

__all__ = ["env", "parallel_env", "raw_env", "metadata"]

metadata = SocialPartyEnv.metadata


def parallel_env(**kwargs) -> SocialPartyEnv:
    """The native parallel env (simultaneous moves)."""
    return SocialPartyEnv(**kwargs)


def raw_env(**kwargs):
    """The AEC version, without the order-enforcing and bounds wrappers."""
    return parallel_to_aec(parallel_env(**kwargs))


def env(**kwargs):
    """The AEC version with PettingZoo's standard wrappers."""
    aec = raw_env(**kwargs)
    aec = wrappers.AssertOutOfBoundsWrapper(aec)
    return wrappers.OrderEnforcingWrapper(aec)
