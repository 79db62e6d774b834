"""Where a learned policy breaks the turn-taking in closed loop: per-rule error analysis.

The policy drives every guest (decentrally, as ``mgpi rollout`` runs it); at every step
each guest's state is put in the expert rule that decides it (``paper`` rules, first
match wins, as in :func:`social_party_env.core.paper.action_probs`) and the policy's
distribution there is compared with the expert's ``action_probs``. Then every
(step, group) with no talker or several talkers after the step is blamed on the guests
whose action differed from the expert's most likely one, by their rule. For a KPM-gated
policy, last, the extra talkers' probability of talking on against the weight the pooling
gives the talker who keeps the floor, and against its distance.

    PYTHONPATH=. python tools/closed_loop_errors.py CHECKPOINT [--layouts 667,4000] [--steps 300]
        [--seeds 0,1] [--temperature 1.0] [--greedy] [--expert-drives]
    PYTHONPATH=. python tools/closed_loop_errors.py --addressee-gaze [--layouts ...]

A diagnosis tool (docs/closed_loop.md, "Why the turn-taking breaks"), not part of the package.
"""

from __future__ import annotations

import argparse
from collections import Counter, defaultdict

import numpy as np
import torch

from mgpi_agent.demonstrations import episode_seed
from mgpi_agent.policy import MGpiPolicy
from mgpi_agent.recorder import _Buffers, episode_generators
from social_party_env.core import expert as expert_rules
from social_party_env.core import paper
from social_party_env.core import world as world_rules
from social_party_env.core.actions import Action
from social_party_env.core.observation import (
    Observation,
    ObservationLayout,
    observe_with_neighbours,
)
from social_party_env.core.params import WorldParams
from social_party_env.core.state import IS_ADDRESSING, IS_TALKING, RESPONDING, SPEAKING
from social_party_env.layouts import make_layout_source

NAMES = [a.name[:6] for a in Action][:6]


def rule_of(world, params: WorldParams) -> np.ndarray:
    """The paper rule deciding each slot's next action (a short name per slot)."""
    view, actions, steps = world.view, world.actions, world.steps_in_action
    n = world.n_agents
    out = np.full(n, "listener", dtype=object)
    decided = np.zeros(n, dtype=bool)

    def put(where, name):
        where = where & ~decided
        out[where] = name
        decided[:] |= where

    responding = actions == RESPONDING
    talking = IS_TALKING[actions]
    put(responding, "responder->speak")
    put(talking & (view.others & responding[None, :]).any(axis=1), "talker in hand-over->listen")
    keeps, shares, _ = paper.floor_claims(world, params.observable_steps)
    put(shares, "talker tied for the floor")
    put(keeps & (actions == SPEAKING) & (steps >= world.turn_length), "speaker->address")
    put(keeps & (actions == SPEAKING), "speaker->speak on")
    put(keeps & IS_ADDRESSING[actions], "addresser->speak")
    put(talking, "extra talker->listen")
    waiting = (world.waiting_since >= 0) & view.participant
    waited = world.t + 1 - world.waiting_since
    put(waiting & (waited > params.observable_steps), "lapsed addressee")
    put(waiting & (waited >= world.response_delay), "addressee->respond")
    put(waiting, "addressee waiting")
    put((view.holder < 0) & view.participant & (view.n_others > 0), "nobody talks")
    put(actions == Action.DISTRACTED, "distracted")
    return out


def run(args) -> None:
    policy = MGpiPolicy.from_checkpoint(args.checkpoint, sample=True)
    params = WorldParams(scenario="static", rules=policy.rules or "paper")
    layout = ObservationLayout(policy.layout.n_neighbours, policy.layout.history, params.n_actions)
    source = make_layout_source("procedural")
    stats = defaultdict(lambda: {"n": 0, "tv": 0.0, "reward": 0.0, "confusion": Counter()})
    blame = {"none": Counter(), "several": Counter()}
    group_steps = Counter()
    curves = {"speaker": defaultdict(lambda: np.zeros(3)), "addressee": defaultdict(lambda: np.zeros(3))}
    extra_talkers: list[tuple[float, float, float]] = []
    gated = policy.model.has_kpm_gate
    for seed in args.seeds:
        for i, index in enumerate(args.layouts):
            env_seed = episode_seed(seed, i)
            _, world_rng, expert_rng = episode_generators(env_seed)
            generator = torch.Generator().manual_seed(env_seed % (2**63))
            world = world_rules.initial(source[index], params, world_rng)
            people = world.n_people
            buffers = _Buffers(args.steps, people, params.n_actions)
            buffers.record(world)
            for t in range(args.steps):
                probs = expert_rules.action_probs(world, params)
                expert_actions = expert_rules.sample_actions(probs, expert_rng)
                logits = policy.logits(buffers.observations(t, layout))
                mine = torch.softmax(logits / args.temperature, dim=-1)
                chosen = (logits.argmax(-1) if args.greedy else torch.multinomial(mine, 1, generator=generator)[:, 0])
                chosen = chosen.numpy()
                rules = rule_of(world, params)[:people]
                likely = probs[:people].argmax(axis=1)
                for p in range(people):
                    s = stats[rules[p]]
                    s["n"] += 1
                    s["tv"] += 0.5 * float(np.abs(mine[p].numpy() - probs[p]).sum())
                    s["reward"] += float(probs[p, chosen[p]])
                    s["confusion"][(NAMES[likely[p]], NAMES[chosen[p]])] += 1
                _curves(world, probs, mine.numpy(), people, curves)
                if gated:
                    _extra_talkers(world, params, rules, mine.numpy(), policy.model, buffers, t, layout, extra_talkers)
                joint = world_rules.complete_actions(world, expert_actions[:people] if args.expert_drives else chosen,
                                                     expert_actions)
                before = world
                world = world_rules.transition(world, joint, params, world_rng)
                buffers.record(world)
                _blame(before, world, rules, likely, chosen, people, blame, group_steps)
    _print(stats, blame, group_steps)
    _print_curves(curves)
    if gated:
        _print_extra_talkers(np.array(extra_talkers, dtype=float).reshape(-1, 3))


def _extra_talkers(world, params, rules, mine, model, buffers, t, layout, rows) -> None:
    """For each extra talker (one who should yield) whose group has a floor keeper: the distance
    to the keeper (m), the weight the policy's pooling gives the keeper (its KPM gate, with the
    history term where the model has one; 0 if the keeper is not among the J neighbours), and
    the policy's probability of talking on."""
    people = world.n_people
    extra = np.flatnonzero(rules == "extra talker->listen")
    if extra.size == 0:
        return
    keeps, _, _ = paper.floor_claims(world, params.observable_steps)
    groups = world.group_ids[:people]
    observation, neighbours = observe_with_neighbours(*buffers.window(t, layout.history),
                                                      n_neighbours=layout.n_neighbours, n_actions=layout.n_actions)
    with torch.no_grad():
        _, gate_logits = model(Observation(*(torch.as_tensor(field) for field in observation)), with_gate_logits=True)
    weights = torch.nn.functional.hardsigmoid(gate_logits[0]).numpy()  # (people, J)
    talks = IS_TALKING[: mine.shape[1]]
    for p in extra:
        keepers = [k for k in np.flatnonzero(keeps[:people]) if groups[k] == groups[p] and k != p]
        if keepers:
            k = keepers[0]
            slot = np.flatnonzero(neighbours[0, p] == k)
            distance = float(np.linalg.norm(world.positions[k] - world.positions[p]))
            rows.append((distance, float(weights[p, slot[0]]) if slot.size else 0.0, float(mine[p, talks].sum())))


def _print_extra_talkers(rows: np.ndarray) -> None:
    """P(talk on) of the extra talkers by the gate's K of their floor keeper, and by its distance."""
    print(f"\nextra talkers with a floor keeper in their group ({len(rows)}): the policy's P(talk on) "
          "(expert: 0), by the weight its pooling gives the keeper (K) and by the distance to it")
    for name, column, edges in (("K of the keeper", 1, (0.0, 0.1, 0.3, 0.5, 1.01)),
                                ("distance to it (m)", 0, (0.0, 1.0, 1.6, 2.2, 99.0))):
        for lo, hi in zip(edges[:-1], edges[1:]):
            inside = (rows[:, column] >= lo) & (rows[:, column] < hi)
            if inside.any():
                print(f"  {name} {lo:.1f}-{hi:.1f}: {int(inside.sum()):5d}  mean K {rows[inside, 1].mean():.3f}  "
                      f"P(talk on) {rows[inside, 2].mean():.3f}")


def _curves(world, probs, mine, people, curves) -> None:
    """The hazards of the hand-over: the speaker's P(address) against its steps speaking, the
    addressee's P(respond) against its steps waiting (policy and expert)."""
    view = world.view
    index = np.arange(people)
    speaker = (view.holder[:people] == index) & (world.actions[:people] == SPEAKING)
    for p in np.flatnonzero(speaker):
        row = curves["speaker"][int(world.steps_in_action[p])]
        row += (1.0, mine[p, 3:5].sum(), probs[p, 3:5].sum())
    waiting = (world.waiting_since[:people] >= 0) & view.participant[:people] & ~IS_TALKING[world.actions[:people]]
    for p in np.flatnonzero(waiting):
        row = curves["addressee"][int(world.t + 1 - world.waiting_since[p])]
        row += (1.0, mine[p, RESPONDING], probs[p, RESPONDING])


def _print_curves(curves) -> None:
    for name, table in curves.items():
        print(f"\n{name}: steps  count  P_policy  P_expert")
        for k in sorted(table)[:25]:
            n, mine, theirs = table[k]
            print(f"  {k:3d} {int(n):6d}  {mine / n:.3f}  {theirs / n:.3f}")


def _blame(before, after, rules, likely, chosen, people, blame, group_steps) -> None:
    gids = after.group_ids[:people]
    talking = IS_TALKING[after.actions[:people]]
    for g in np.unique(gids):
        members = np.flatnonzero(gids == g)
        if members.size < 2:
            continue
        count = int(talking[members].sum())
        kind = "one" if count == 1 else ("none" if count == 0 else "several")
        group_steps[kind] += 1
        if kind == "one":
            continue
        wrong = [m for m in members if chosen[m] != likely[m]]
        if not wrong:
            blame[kind]["(inherited: nobody deviated this step)"] += 1
        for m in wrong:
            blame[kind][f"{rules[m]}: {NAMES[likely[m]]}->{NAMES[chosen[m]]}"] += 1


def _print(stats, blame, group_steps) -> None:
    total = sum(group_steps.values())
    print("group-steps:", {k: round(v / total, 3) for k, v in group_steps.items()})
    print(f"{'rule':30s} {'share':>6s} {'TV':>6s} {'reward':>6s}  top confusions (expert likely -> policy)")
    n_all = sum(s["n"] for s in stats.values())
    for name, s in sorted(stats.items(), key=lambda kv: -kv[1]["n"]):
        wrong = [(k, v) for k, v in s["confusion"].most_common() if k[0] != k[1]][:3]
        text = ", ".join(f"{a}->{b} {v / s['n']:.2f}" for (a, b), v in wrong)
        print(f"{name:30s} {s['n'] / n_all:6.3f} {s['tv'] / s['n']:6.3f} {s['reward'] / s['n']:6.3f}  {text}")
    for kind in ("none", "several"):
        print(f"\n{kind}-talker group-steps ({group_steps[kind]}), deviations in the step before:")
        for key, v in blame[kind].most_common(8):
            print(f"  {v:5d}  {key}")


def addressee_gaze(args) -> None:
    """Is the addressee observable? On the expert's own episodes, for every listener of a group
    with a pending address: the cosine between the floor holder's gaze and the direction from
    the holder to the listener, for the addressee and for the other listeners."""
    params = WorldParams(scenario="static")
    source = make_layout_source("procedural")
    cosines = {True: [], False: []}
    for seed in args.seeds:
        for i, index in enumerate(args.layouts):
            _, world_rng, expert_rng = episode_generators(episode_seed(seed, i))
            world = world_rules.initial(source[index], params, world_rng)
            for _ in range(args.steps):
                _collect_cosines(world, cosines)
                actions = expert_rules.sample_actions(expert_rules.action_probs(world, params), expert_rng)
                world = world_rules.transition(world, actions, params, world_rng)
    for addressed, values in cosines.items():
        q = np.quantile(values, [0.05, 0.25, 0.5, 0.75, 0.95]).round(3).tolist()
        print(f"{'addressee' if addressed else 'other listener':15s} n={len(values):5d}  "
              f"cos(holder gaze, holder->me) quantiles 5/25/50/75/95 %: {q}")


def _collect_cosines(world, cosines) -> None:
    view, n = world.view, world.n_people
    pending = world.waiting_since >= 0
    for m in range(n):
        holder = view.holder[m]
        if IS_TALKING[world.actions[m]] or not view.participant[m] or not 0 <= holder < n:
            continue
        if not (pending & view.same_group[m]).any():
            continue
        direction = world.positions[m] - world.positions[holder]
        cosines[bool(pending[m])].append(float(world.gazes[holder] @ direction / np.linalg.norm(direction)))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("checkpoint", nargs="?", help="checkpoint.pt of the policy (not with --addressee-gaze)")
    parser.add_argument("--layouts", type=lambda s: [int(x) for x in s.split(",")], default=[667, 4000])
    parser.add_argument("--seeds", type=lambda s: [int(x) for x in s.split(",")], default=[0, 1])
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--temperature", type=float, default=1.0)
    parser.add_argument("--greedy", action="store_true")
    parser.add_argument("--expert-drives", action="store_true",
                        help="the expert acts (open loop): the policy is only scored on the expert's states")
    parser.add_argument("--addressee-gaze", action="store_true",
                        help="instead: how well the holder's gaze singles out the addressee (expert episodes)")
    torch.set_num_threads(1)
    args = parser.parse_args()
    if args.addressee_gaze:
        addressee_gaze(args)
    else:
        run(args)


if __name__ == "__main__":
    main()
