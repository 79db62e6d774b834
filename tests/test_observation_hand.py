"""``observe()`` and the gaze update checked against numbers worked out by hand.

The hand-built window has rotated gazes (none along +x), H = 3, and people who
move, so a missing rotation, a rotation by the wrong step's gaze, neighbours ranked
at the wrong step or a history in the wrong order all change some number below.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from hand_reference import reference_observation

from social_party_env.core import Action, WorldParams, initial, observe, transition
from social_party_env.core.observation import observe_with_neighbours
from social_party_env.layouts.layout import Layout

S = np.sqrt(0.5)
A = 5
# (H=3, N=3, 2): person 0 observes while walking and turning; 1 and 2 walk too
POSITIONS = np.array(
    [
        [[0, 0], [3, 0], [0, 5]],  # t-2: person 1 is nearest
        [[1, 0], [2, 0], [1, 4]],  # t-1: person 1 is nearest
        [[1, 1], [1, 3], [2, 2]],  # t: person 2 is nearest (and 0, 1 tie for person 2)
    ],
    dtype=float,
)
GAZES = np.array(
    [
        [[0, 1], [1, 0], [S, S]],
        [[-1, 0], [0, 1], [0, -1]],
        [[0, -1], [-1, 0], [1, 0]],
    ],
    dtype=float,
)
ACTIONS = np.array([[1, 0, 3], [2, 4, 3], [3, 2, 1]])  # (H, N)


def hand_window(xp: str = "numpy"):
    arrays = (POSITIONS[None], GAZES[None], ACTIONS[None], np.ones((1, 3), bool))
    if xp == "torch":
        torch = pytest.importorskip("torch")
        arrays = tuple(torch.as_tensor(a) for a in arrays)
    return arrays


def as_numpy(x) -> np.ndarray:
    return x.numpy() if hasattr(x, "numpy") else np.asarray(x)


@pytest.mark.parametrize("xp", ["numpy", "torch"])
def test_observer_zero_by_hand(xp: str) -> None:
    obs, neighbours = observe_with_neighbours(*hand_window(xp), n_neighbours=2, n_actions=A)
    # ranked at step t (the last): person 2 (1.41 m) before person 1 (2 m)
    assert as_numpy(neighbours)[0, 0].tolist() == [2, 1]
    # person 2 in 0's frame: ahead 5 m while 0 faces +y; on 0's right while 0 faces -x; ...
    np.testing.assert_allclose(as_numpy(obs.rel_pos)[0, 0, 0], [[5, 0], [0, -4], [-1, 1]], atol=1e-6)
    np.testing.assert_allclose(as_numpy(obs.rel_gaze)[0, 0, 0], [[S, -S], [0, 1], [0, 1]], atol=1e-6)
    np.testing.assert_allclose(as_numpy(obs.rel_pos)[0, 0, 1], [[0, -3], [-1, 0], [-2, 0]], atol=1e-6)
    np.testing.assert_allclose(as_numpy(obs.rel_gaze)[0, 0, 1], [[0, -1], [0, -1], [0, -1]], atol=1e-6)
    eye = np.eye(A)
    np.testing.assert_array_equal(as_numpy(obs.own_actions)[0, 0], eye[[1, 2, 3]])  # oldest first
    np.testing.assert_array_equal(as_numpy(obs.neighbour_actions)[0, 0, 0], eye[[3, 3, 1]])
    np.testing.assert_array_equal(as_numpy(obs.neighbour_actions)[0, 0, 1], eye[[0, 4, 2]])
    np.testing.assert_array_equal(as_numpy(obs.mask)[0, 0], [1, 1])


def test_ties_go_to_the_lower_slot_and_the_gaze_along_x_is_the_identity() -> None:
    obs, neighbours = observe_with_neighbours(*hand_window(), n_neighbours=2, n_actions=A)
    assert neighbours[0, 2].tolist() == [0, 1]  # both at sqrt(2) from person 2 at step t
    np.testing.assert_allclose(obs.rel_pos[0, 2, :, 2], [[-1, -1], [-1, 1]], atol=1e-6)
    # person 1 at step t ranks 2 (sqrt 2) before 0 (2 m)
    assert neighbours[0, 1].tolist() == [2, 0]


def test_more_slots_than_people_are_zero_padded() -> None:
    obs, neighbours = observe_with_neighbours(*hand_window(), n_neighbours=4, n_actions=A)
    assert neighbours[0, 0].tolist() == [2, 1, -1, -1]
    np.testing.assert_array_equal(obs.mask[0, 0], [1, 1, 0, 0])
    for field in (obs.rel_pos, obs.rel_gaze, obs.neighbour_actions):
        assert not field[0, :, 2:].any()
    np.testing.assert_allclose(obs.rel_pos[0, 0, 0, 2], [-1, 1], atol=1e-6)


def test_absent_people_are_zeros_not_neighbours() -> None:
    positions, gazes, actions, _ = hand_window()
    present = np.array([[True, False, True]])
    obs, neighbours = observe_with_neighbours(positions, gazes, actions, present, n_neighbours=2, n_actions=A)
    assert neighbours[0, 0].tolist() == [2, -1]
    np.testing.assert_array_equal(obs.mask[0, 0], [1, 0])
    assert np.isfinite(obs.rel_pos).all() and np.isfinite(obs.rel_gaze).all()
    for field in (obs.rel_pos, obs.rel_gaze, obs.neighbour_actions):
        assert not field[0, 0, 1].any()
    np.testing.assert_allclose(obs.rel_pos[0, 0, 0], [[5, 0], [0, -4], [-1, 1]], atol=1e-6)


def test_dtypes() -> None:
    for present in (np.ones((1, 3), bool), np.array([[True, False, True]])):
        for J in (1, 2, 5):
            obs, neighbours = observe_with_neighbours(
                POSITIONS[None], GAZES[None], ACTIONS[None], present, n_neighbours=J, n_actions=A
            )
            assert all(field.dtype == np.float32 for field in obs)
            assert np.issubdtype(neighbours.dtype, np.integer)
            assert obs.rel_pos.shape == (1, 3, J, 3, 2) and obs.own_actions.shape == (1, 3, 3, A)


def test_chosen_observers_see_what_they_see_among_all() -> None:
    everyone = observe(*hand_window(), n_neighbours=2, n_actions=A)
    chosen = observe(*hand_window(), n_neighbours=2, n_actions=A, observers=np.array([[2, 0]]))
    for all_field, chosen_field in zip(everyone, chosen):
        np.testing.assert_array_equal(chosen_field[0], all_field[0, [2, 0]])


@pytest.mark.parametrize("seed", range(4))
def test_random_windows_equal_the_loop_reference(seed: int) -> None:
    rng = np.random.default_rng(seed)
    T, N, H, J = 9, 5, 4, 3
    positions = rng.normal(size=(T, N, 2)) * 2
    gazes = rng.normal(size=(T, N, 2))
    gazes /= np.linalg.norm(gazes, axis=-1, keepdims=True)
    actions = rng.integers(0, A, size=(T, N))
    present = rng.random(N) < 0.8
    present[0] = True
    times = np.arange(T)
    steps = np.clip(times[:, None] - np.arange(H - 1, -1, -1)[None, :], 0, None)
    obs, neighbours = observe_with_neighbours(
        positions[steps], gazes[steps], actions[steps], np.tile(present, (T, 1)), n_neighbours=J, n_actions=A
    )
    for t in times:
        for m in np.flatnonzero(present):
            want = reference_observation(positions, gazes, actions, present, t, m, J, H, A)
            assert neighbours[t, m].tolist() == want["neighbours"]
            for name in ("rel_gaze", "rel_pos", "neighbour_actions", "own_actions", "mask"):
                np.testing.assert_allclose(getattr(obs, name)[t, m], want[name], atol=1e-5, err_msg=name)


# --------------------------------------------------------------------------- the gaze update


def three_in_a_group(scenario: str):
    """Speaker 0 at the origin, listeners 1 at (2, 0) and 2 at (0, 2), none looking at anyone.

    The attentive rules, whose listeners look at the speaker (the paper's keep their own
    look-at points: tests/test_rules_paper.py)."""
    layout = Layout(positions=[[0, 0], [2, 0], [0, 2]], orientations=[0.0, np.pi / 2, 0.0], group_ids=[0, 0, 0])
    params = WorldParams(scenario=scenario, rules="attentive")
    world = initial(layout, params, np.random.default_rng(0))
    actions = np.array([Action.SPEAKING, Action.LISTENING, Action.LISTENING], dtype=np.int64)
    world = replace(world, actions=actions, steps_in_action=np.array([3, 5, 5]))
    return world, params


@pytest.mark.parametrize(("scenario", "shift"), [("static", 0.5), ("dynamic", 0.2)])
def test_gaze_turns_by_the_scenario_shift(scenario: str, shift: float) -> None:
    world, params = three_in_a_group(scenario)
    assert params.shift == shift
    after = transition(world, world.actions, params, np.random.default_rng(1))
    np.testing.assert_array_equal(after.positions, world.positions)  # nobody walks
    # listener 1 looks up (0, 1); its speaker is straight to its left, (-1, 0)
    listener = np.array([-shift, 1 - shift]) / np.hypot(shift, 1 - shift)
    # listener 2 looks along (1, 0); its speaker is straight down, (0, -1)
    listener2 = np.array([1 - shift, -shift]) / np.hypot(shift, 1 - shift)
    # the speaker looks along (1, 0) and turns toward the listeners' centre (1, 1): direction (S, S)
    speaker = np.array([shift * S + 1 - shift, shift * S])
    speaker /= np.linalg.norm(speaker)
    np.testing.assert_allclose(after.gazes, [speaker, listener, listener2], atol=1e-12)


def test_gaze_exactly_opposite_its_target_turns_a_quarter() -> None:
    world, params = three_in_a_group("static")
    # listener 1 looks straight away from its speaker: the 0.5 blend is zero
    gazes = world.gazes.copy()
    gazes[1] = [1.0, 0.0]
    after = transition(replace(world, gazes=gazes), world.actions, params, np.random.default_rng(1))
    np.testing.assert_allclose(np.abs(after.gazes[1]), [0.0, 1.0], atol=1e-12)
    assert np.isfinite(after.gazes).all()


@pytest.mark.parametrize("xp", ["numpy", "torch"])
def test_many_exact_ties_rank_by_slot(xp: str) -> None:
    """64 people on a 3 x 3 grid of spots: most distances tie exactly, and an unstable
    sort (NumPy's default, torch's) would rank them in some other order."""
    rng = np.random.default_rng(0)
    N = 64
    positions = rng.integers(0, 3, size=(1, 1, N, 2)).astype(float)
    gazes = np.tile([0.0, 1.0], (1, 1, N, 1))
    actions = np.zeros((1, 1, N), dtype=np.int64)
    arrays = (positions, gazes, actions, np.ones((1, N), bool))
    if xp == "torch":
        torch = pytest.importorskip("torch")
        arrays = tuple(torch.as_tensor(a) for a in arrays)
    _, neighbours = observe_with_neighbours(*arrays, n_neighbours=N - 1, n_actions=2)
    sq = ((positions[0, 0] - positions[0, 0, 0]) ** 2).sum(-1)
    want = sorted(range(1, N), key=lambda n: (sq[n], n))
    assert as_numpy(neighbours)[0, 0].tolist() == want


def test_split_is_the_inverse_of_flatten_for_any_batch_shape() -> None:
    from social_party_env.core import ObservationLayout

    obs = observe(*hand_window(), n_neighbours=4, n_actions=A)  # leading dims (1, 3)
    layout = ObservationLayout(4, 3, A)
    flat = layout.flatten(obs)
    assert flat.shape == (1, 3, layout.size)
    for index in ((), (0,), (0, 1)):
        for got, field in zip(layout.split(flat[index]), obs):
            np.testing.assert_array_equal(got, field[index])
    with pytest.raises(ValueError, match=rf"flat observation has {layout.size - 1} features, expected {layout.size} for J=4, H=3, A={A}"):
        layout.split(flat[..., :-1])


def test_observe_on_a_cuda_device_stays_there_and_agrees() -> None:
    """Every array observe() makes is made on its inputs' device (runs only with a GPU)."""
    torch = pytest.importorskip("torch")
    if not torch.cuda.is_available():
        pytest.skip("no CUDA device")
    present = np.array([[True, False, True]])
    on_cpu = observe_with_neighbours(POSITIONS[None], GAZES[None], ACTIONS[None], present, n_neighbours=4, n_actions=A)
    arrays = (torch.as_tensor(a, device="cuda") for a in (POSITIONS[None], GAZES[None], ACTIONS[None], present))
    obs, neighbours = observe_with_neighbours(*arrays, n_neighbours=4, n_actions=A)
    for got, want in zip((*obs, neighbours), (*on_cpu[0], on_cpu[1])):
        assert got.device.type == "cuda"
        np.testing.assert_allclose(got.cpu().numpy(), want, atol=1e-6)
    from social_party_env.core import window_times

    assert window_times(torch.tensor([0, 2], device="cuda"), 3).device.type == "cuda"
