"""The one observation function: frames, padding, and env == recorded history."""

from __future__ import annotations

import numpy as np
import pytest
from hand_reference import reference_observation

from social_party_env import social_party_v0
from social_party_env.core.observation import (
    ObservationLayout,
    observe,
    pairwise_relative,
    rotate_into_frame,
    window_times,
)


def random_window(rng, B=2, H=5, N=6, A=6):
    pos = rng.normal(size=(B, H, N, 2)) * 2
    gaze = rng.normal(size=(B, H, N, 2))
    gaze /= np.linalg.norm(gaze, axis=-1, keepdims=True)
    actions = rng.integers(0, A, size=(B, H, N))
    return pos, gaze, actions


def test_rotation_puts_observer_gaze_on_plus_x() -> None:
    rng = np.random.default_rng(0)
    gaze = rng.normal(size=(50, 2))
    gaze /= np.linalg.norm(gaze, axis=1, keepdims=True)
    np.testing.assert_allclose(rotate_into_frame(gaze, gaze), np.tile([1.0, 0.0], (50, 1)), atol=1e-12)
    # a person straight ahead at 2 m is at (2, 0) in the observer's frame
    positions = np.array([[1.0, 1.0], [1.0, 3.0]])
    gazes = np.array([[0.0, 1.0], [0.0, -1.0]])
    rel_gaze, rel_pos = pairwise_relative(positions, gazes)
    np.testing.assert_allclose(rel_pos[0, 1], [2.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(rel_gaze[0, 1], [-1.0, 0.0], atol=1e-12)  # facing back at me


def test_neighbours_nearest_first_and_padding() -> None:
    positions = np.array([[0, 0], [3, 0], [1, 0]], float)[None, None]  # (B=1, H=1, N=3, 2)
    gazes = np.tile([1.0, 0.0], (1, 1, 3, 1))
    actions = np.array([[[0, 1, 2]]])
    obs = observe(positions, gazes, actions, np.ones((1, 3), bool), n_neighbours=4, n_actions=6)
    assert obs.mask[0, 0].tolist() == [1, 1, 0, 0]
    np.testing.assert_allclose(obs.rel_pos[0, 0, :, 0], [[1, 0], [3, 0], [0, 0], [0, 0]])
    assert obs.neighbour_actions[0, 0, 0, 0].argmax() == 2 and obs.neighbour_actions[0, 0, 2].sum() == 0
    assert obs.own_actions[0, 1, 0].argmax() == 1


def test_absent_slots_are_never_neighbours() -> None:
    rng = np.random.default_rng(1)
    pos, gaze, act = random_window(rng)
    present = np.ones((2, 6), bool)
    present[:, 5] = False
    obs = observe(pos, gaze, act, present, n_neighbours=8, n_actions=6)
    assert (obs.mask[:, :5].sum(-1) == 4).all()  # the absent slot 5 is nobody's neighbour


def test_window_times_pad_with_initial_state() -> None:
    np.testing.assert_array_equal(window_times(np.array([0, 2]), 4), [[0, 0, 0, 0], [0, 0, 1, 2]])


def test_numpy_and_torch_give_the_same_observations() -> None:
    torch = pytest.importorskip("torch")
    rng = np.random.default_rng(2)
    pos, gaze, act = random_window(rng)
    present = np.ones((2, 6), bool)
    a = observe(pos, gaze, act, present, n_neighbours=12, n_actions=6)
    b = observe(torch.tensor(pos), torch.tensor(gaze), torch.tensor(act), torch.tensor(present), n_neighbours=12, n_actions=6)
    for x, y in zip(a, b):
        np.testing.assert_allclose(x, y.numpy(), atol=1e-6)


@pytest.mark.parametrize("scenario", ["static", "dynamic"])
def test_env_observations_equal_recorded_history(scenario: str) -> None:
    """What the env hands each agent, against the loop reference on the recorded trajectory."""
    H, J = 6, 5
    env = social_party_v0.parallel_env(scenario=scenario, max_cycles=40, history=H, n_neighbours=J)
    obs, infos = env.reset(seed=4)
    seen = [obs]
    while env.agents:
        agents = list(env.agents)
        obs, _, _, _, infos = env.step({a: infos[a]["expert_action"] for a in agents})
        seen.append(obs)
    traj = env.trajectory()
    layout = ObservationLayout(J, H, env.n_actions)
    n = traj["actions"].shape[1]
    present = np.ones(n, bool)
    moved = 0
    for t in range(0, len(seen), 3):
        for agent, flat in seen[t].items():
            m = int(agent.split("_")[1])
            want = reference_observation(
                traj["positions"], traj["gazes"], traj["actions"], present, t, m, J, H, env.n_actions
            )
            got = layout.split(flat)
            for name in ("rel_gaze", "rel_pos", "neighbour_actions", "own_actions", "mask"):
                np.testing.assert_allclose(getattr(got, name), want[name], atol=1e-5, err_msg=f"{name} t={t}")
            moved += int(np.abs(np.diff(want["rel_gaze"], axis=1)).max() > 1e-3)
    assert moved > 0  # the gazes turn during the episode, so the history is not constant


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_rotation_has_the_bits_of_the_plain_formula(dtype) -> None:
    """``rotate_into_frame`` computes ``(c x + s y, c y - s x)`` in another form: the same
    roundings, so the same bits (the env's observations depend on it)."""
    rng = np.random.default_rng(5)
    vectors = (rng.normal(size=(4000, 2)) * 7).astype(dtype)
    vectors[:50] = 0.0  # signed zeros too
    vectors[50:100] *= -0.0
    gaze = rng.normal(size=(4000, 2))
    gaze = (gaze / np.linalg.norm(gaze, axis=1, keepdims=True)).astype(dtype)
    gaze[100:110] = [1.0, 0.0]
    gaze[110:120] = [0.0, -1.0]
    c, s, x, y = gaze[:, 0], gaze[:, 1], vectors[:, 0], vectors[:, 1]
    formula = np.stack([c * x + s * y, c * y - s * x], axis=-1)
    assert rotate_into_frame(vectors, gaze).tobytes() == formula.tobytes()


def test_observe_flat_in_blocks_of_parties_gives_the_same_bits(monkeypatch) -> None:
    """observe_flat works through the parties in blocks on a CPU: one party per block, or the
    whole batch at once, gives the same array (absent slots and chosen observers included)."""
    from social_party_env.core import observation

    rng = np.random.default_rng(6)
    pos, gaze, act = random_window(rng, B=7, H=4, N=6, A=5)
    pos, gaze = pos.astype(np.float32), gaze.astype(np.float32)
    present = rng.random((7, 6)) < 0.8
    layout = ObservationLayout(4, 4, 5)
    observers = np.argsort(rng.random((7, 6)), axis=1)[:, :3]
    results = []
    for elements in (1, 1 << 40):
        monkeypatch.setitem(observation.PARTY_BLOCK_ELEMENTS, "numpy", elements)
        results.append([observation.observe_flat(pos, gaze, act, present, layout, chosen)
                        for chosen in (None, observers, observers[:1])])  # (1, M): the same for every party
    for one_by_one, whole in zip(*results):
        assert one_by_one.tobytes() == whole.tobytes()
    flat = results[0][0]
    assert flat.tobytes() == layout.flatten(observe(pos, gaze, act, present, n_neighbours=4, n_actions=5)).tobytes()
