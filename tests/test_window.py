"""The envs' sliding observation window: the same bits as the stateless ``observe_flat``."""

from __future__ import annotations

import numpy as np
import pytest

from social_party_env import social_party_v0
from social_party_env.core import window as window_module
from social_party_env.core.observation import ObservationLayout, observe_flat, window_times
from social_party_env.core.window import ObservationWindow


def _as_numpy(value):
    return value.cpu().numpy() if hasattr(value, "cpu") else np.asarray(value)


def _stateless(trajectory: dict, t: int, layout: ObservationLayout) -> np.ndarray:
    """``observe_flat`` of the window ending at step ``t`` of a recorded episode."""
    times = window_times(np.array([t]), layout.history)[0]
    window = [trajectory[name][times][None] for name in ("positions", "gazes", "actions")]
    present = np.ones((1, trajectory["actions"].shape[1]), dtype=bool)
    return observe_flat(*window, present, layout)[0]


def test_the_envs_observations_are_observe_flat_of_their_history() -> None:
    """Dynamic scenario, 30 % random actions, auto-resets inside the batch: every step, every
    party's observation (vector_env) and every agent's (parallel_env) is ``observe_flat`` of
    the recorded trajectory, bit for bit (absent slots of the batch: zeros)."""
    B, seed, cycles, steps = 3, 8, 45, 200
    vector = social_party_v0.vector_env(B, scenario="dynamic", max_cycles=cycles, history=6)
    layout = vector.observation_layout
    observations, info = vector.reset(seed=seed)
    singles = [social_party_v0.parallel_env(scenario="dynamic", max_cycles=cycles, history=6) for _ in range(B)]
    alone = [env.reset(seed=seed + b)[0] for b, env in enumerate(singles)]
    rng = np.random.default_rng(2)
    for _ in range(steps):
        for b, env in enumerate(singles):
            want = _stateless(env.trajectory(), env.world.t, layout)
            got = np.stack([alone[b][a] for a in env.agents])
            assert got.tobytes() == want.tobytes()
            assert observations[b, : len(env.agents)].tobytes() == want.tobytes()
            assert not observations[b, len(env.agents) :].any()
        shape = (B, vector.max_agents)
        actions = np.where(rng.random(shape) < 0.3, rng.integers(0, vector.n_actions, shape), info["expert_action"])
        observations, _, _, _, info = vector.step(actions)
        for b, env in enumerate(singles):
            alone[b] = env.step({a: int(actions[b, k]) for k, a in enumerate(env.agents)})[0]
            if not env.agents:
                alone[b] = env.reset()[0]


@pytest.mark.parametrize("backend", ["numpy", "torch"])
@pytest.mark.parametrize("block_parties", [None, 2])
def test_the_window_is_observe_flat_of_the_last_steps(backend, block_parties, monkeypatch) -> None:
    """Random steps of parties with absent slots, signed zeros and restarts of some parties
    (their windows start again from their new first step), steps pushed and never observed,
    more parties than slots, and the parties observed in blocks of 2 (the last one short) as
    well as in one block: the window's observations are ``observe_flat`` of the last H steps
    (clamped at each party's start), bit for bit."""
    xp = np if backend == "numpy" else pytest.importorskip("torch")

    def to(array):
        return array if backend == "numpy" else xp.from_numpy(np.ascontiguousarray(array))

    rng = np.random.default_rng(3)
    B, N, H, A = 9, 7, 4, 6
    if block_parties is not None:
        elements = block_parties * N * N * H
        monkeypatch.setattr(window_module, "WINDOW_BLOCK_ELEMENTS", {"numpy": elements, "cpu": elements})
    layout = ObservationLayout(4, H, A)
    present = rng.random((B, N)) < 0.8
    present[0] = True  # one full party, one nearly empty
    present[1, 1:] = False

    def draw_step():
        positions = (rng.normal(size=(B, N, 2)) * 3).astype(np.float32)
        positions[rng.random((B, N)) < 0.1] = -0.0
        gazes = rng.normal(size=(B, N, 2))
        gazes = (gazes / np.linalg.norm(gazes, axis=-1, keepdims=True)).astype(np.float32)
        gazes[rng.random((B, N)) < 0.1] = (0.0, -1.0)
        return positions, gazes, rng.integers(0, A, (B, N))

    first = draw_step()
    window = ObservationWindow(layout, B, N, to(first[0]))
    window.start(to(np.arange(B)), *(to(part) for part in first))
    history = [[tuple(part[b] for part in first)] for b in range(B)]  # each party's steps since its start
    for step in range(60):
        values = draw_step()
        window.push(*(to(part) for part in values))
        for b in range(B):
            history[b].append(tuple(part[b] for part in values))
        if step % 7 == 3:  # two parties restart from a new first step
            parties = rng.choice(B, 2, replace=False)
            restart = draw_step()
            window.start(to(parties), *(to(part[parties]) for part in restart))
            for b in parties.tolist():
                history[b] = [tuple(part[b] for part in restart)]
        if step % 5 == 1:
            continue  # a step pushed and never observed: the next push must still write it
        got = _as_numpy(window.observe(to(present)))
        for b in range(B):
            times = window_times(np.array([len(history[b]) - 1]), H)[0]
            steps = [np.stack([history[b][t][k] for t in times])[None] for k in range(3)]
            want = observe_flat(*steps, present[b][None], layout)[0]
            assert got[b].tobytes() == want.tobytes()
