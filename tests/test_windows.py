"""The windows training and evaluation use (``WindowDataset.window_batch``) against the env.

Two recorded episodes of different sizes (so one is padded), every window, every
slot, field by field, with the targets and the expert's probabilities; and the
demonstrations' seed.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from hand_reference import reference_observation  # noqa: E402

from mgpi_agent.data import WindowDataset  # noqa: E402
from mgpi_agent.demonstrations import DemoConfig, DemoSet, Episode, load_demonstrations, simulate  # noqa: E402
from social_party_env import social_party_v0  # noqa: E402
from social_party_env.core.observation import FIELDS  # noqa: E402

J, H, STEPS = 3, 4, 12


def record(env, layout: int, seed: int, episode: int):
    """Run the expert; return an :class:`Episode` and what the env showed at each step."""
    observations, infos = env.reset(seed=seed, options={"layout": layout})
    world = env.people  # the people: invisible partners are no agents
    slots = {a: int(a.split("_")[1]) for a in env.agents}
    positions, gazes, actions, groups = [world.positions], [world.gazes], [world.actions], [world.group_ids]
    probs, shown = [], []
    for _ in range(STEPS):
        shown.append({slots[a]: observations[a] for a in env.agents})
        probs.append(env.expert_action_probs())
        observations, _, _, _, infos = env.step({a: infos[a]["expert_action"] for a in env.agents})
        positions.append(env.people.positions)
        gazes.append(env.people.gazes)
        actions.append(env.people.actions)
        groups.append(env.people.group_ids)
    arrays = {
        "positions": np.array(positions, np.float32), "gazes": np.array(gazes, np.float32),
        "actions": np.array(actions, np.int8), "group_ids": np.array(groups, np.int16),
        "expert_probs": np.array(probs, np.float32),
    }
    ep = Episode(**arrays, scenario="dynamic", layout_source="procedural", layout_index=layout, seed=seed,
                 n_actions=env.n_actions, episode=episode)
    return ep, shown


@pytest.fixture(scope="module")
def recorded():
    env = social_party_v0.parallel_env(scenario="dynamic", n_neighbours=J, history=H, max_cycles=STEPS + 5)
    return [record(env, layout, seed, k) for k, (layout, seed) in enumerate([(4, 11), (1, 12)])]


def test_window_batches_equal_the_env_field_by_field(recorded) -> None:
    episodes = [ep for ep, _ in recorded]
    assert episodes[0].n_agents != episodes[1].n_agents  # one episode is padded
    dataset = WindowDataset(DemoSet(tuple(episodes)), J, H)
    env = social_party_v0.parallel_env(scenario="dynamic", n_neighbours=J, history=H)
    layout = env.observation_layout
    batch = dataset.window_batch(torch.arange(len(dataset.windows)))
    checked = 0
    for row, (k, t) in enumerate(dataset.windows.tolist()):
        episode, shown = recorded[k]
        for slot in range(batch.valid.shape[1]):
            assert bool(batch.valid[row, slot]) == (slot < episode.n_agents)
            if slot >= episode.n_agents:
                continue
            want = layout.split(shown[t][slot])
            for name in FIELDS:
                got = getattr(batch.observation, name)[row, slot].numpy()
                np.testing.assert_allclose(got, getattr(want, name), atol=1e-5, err_msg=f"{name} {k} {t} {slot}")
            assert int(batch.target[row, slot]) == int(episode.actions[t + 1, slot])
            np.testing.assert_array_equal(batch.expert_probs[row, slot].numpy(), episode.expert_probs[t, slot])
            checked += 1
    assert checked == sum(ep.steps * ep.n_agents for ep in episodes)
    # padded slots hold finite numbers too: NaN there would poison the gradients
    assert all(bool(torch.isfinite(field).all()) for field in batch.observation)
    assert batch.expert_probs.dtype == torch.float32 and batch.observation.rel_pos.dtype == torch.float32
    # the neighbours the shared path gathers are the ranked neighbours, -1 for padding
    for row in (0, 11, 12, 23):
        k, t = dataset.windows[row].tolist()
        episode = recorded[k][0]
        for slot in range(episode.n_agents):
            want = reference_observation(episode.positions, episode.gazes, episode.actions,
                                         np.ones(episode.n_agents, bool), t, slot, J, H, dataset.n_actions)
            assert batch.neighbour_index[row, slot].tolist() == want["neighbours"]
    # the real samples, in window order, are the dataset's samples
    assert batch.size == len(dataset)


def test_window_batches_say_which_neighbours_share_the_observers_group(recorded) -> None:
    """``same_group`` (the target of ``TrainConfig.gate_supervision``): neighbour j of slot n is in
    n's group at the window's last step, by the recorded group ids; padding never is."""
    dataset = WindowDataset(DemoSet(tuple(ep for ep, _ in recorded)), J, H)
    batch = dataset.window_batch(torch.arange(len(dataset.windows)))
    mates = others = 0
    for row, (k, t) in enumerate(dataset.windows.tolist()):
        episode = recorded[k][0]
        for slot in range(batch.valid.shape[1]):
            for j, neighbour in enumerate(batch.neighbour_index[row, slot].tolist()):
                same = bool(batch.same_group[row, slot, j])
                if neighbour < 0 or slot >= episode.n_agents:
                    assert not same
                    continue
                assert same == (episode.group_ids[t, neighbour] == episode.group_ids[t, slot])
                mates, others = mates + same, others + (not same)
    assert mates > 0 and others > 0  # both kinds of neighbour were checked


def test_window_batches_cover_every_window_once(recorded) -> None:
    dataset = WindowDataset(DemoSet(tuple(ep for ep, _ in recorded)), J, H)
    seen = torch.cat([b.index for b in dataset.window_batches(40, generator=torch.Generator().manual_seed(0))])
    assert sorted(seen.tolist()) == list(range(len(dataset.windows)))
    assert len(dataset.windows) == 2 * STEPS
    in_order = torch.cat([b.index for b in dataset.window_batches(40)])
    assert in_order.tolist() == list(range(len(dataset.windows)))


def test_sample_and_window_batches_agree(recorded) -> None:
    dataset = WindowDataset(DemoSet(tuple(ep for ep, _ in recorded)), J, H)
    windows = dataset.window_batch(torch.arange(len(dataset.windows)))
    samples = dataset.batch(torch.arange(len(dataset)))
    # samples run (episode, t, agent) in order, which is window order restricted to real slots
    for name in FIELDS:
        torch.testing.assert_close(getattr(samples.observation, name), getattr(windows.observation, name)[windows.valid])
    torch.testing.assert_close(samples.target, windows.real_target)
    torch.testing.assert_close(samples.expert_probs, windows.real_expert_probs)


TINY = dict(layouts=(("procedural", 2),), scenarios=("dynamic",), steps=15)


def arrays_of(folder: Path) -> list[np.ndarray]:
    demo = load_demonstrations(folder)
    return [getattr(e, key) for e in demo.episodes for key in ("positions", "gazes", "actions", "expert_probs")]


def test_same_seed_same_demonstrations_other_seed_other(tmp_path: Path) -> None:
    a = arrays_of(simulate(DemoConfig(**TINY, seed=5), tmp_path / "a", progress=False))
    b = arrays_of(simulate(DemoConfig(**TINY, seed=5), tmp_path / "b", progress=False))
    c = arrays_of(simulate(DemoConfig(**TINY, seed=6), tmp_path / "c", progress=False))
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)
    assert any(x.shape != z.shape or not np.array_equal(x, z) for x, z in zip(a[2::4], c[2::4]))  # actions differ
    assert any(not np.array_equal(x, z) for x, z in zip(a[1::4], c[1::4]))  # and so do the gazes


# --------------------------------------------------------------------------- dataset plumbing


def test_dataset_sizes_and_batches(recorded) -> None:
    dataset = WindowDataset(DemoSet(tuple(ep for ep, _ in recorded)), J, H)
    assert len(dataset) == STEPS * (9 + 10)
    assert dataset.mean_people == pytest.approx(9.5)  # 12 windows of 9 people, 12 of 10
    assert dataset.windows_per_batch(19) == 2 and dataset.windows_per_batch(1) == 1
    sizes = [b.size for b in dataset.window_batches(19)]
    assert sizes == [18] * 6 + [20] * 6  # 2 windows (of 9, then of 10 people) per batch
    drawn = torch.cat([b.index for b in dataset.batches(50, generator=torch.Generator().manual_seed(1))])
    assert sorted(drawn.tolist()) == list(range(len(dataset))) and drawn.tolist() != sorted(drawn.tolist())
    assert [b.size for b in dataset.batches(100)] == [100, 100, 28]
    assert torch.cat([b.index for b in dataset.batches(100)]).tolist() == list(range(len(dataset)))
    # the order comes from the generator alone: the same seed gives the same order
    for draw in (dataset.batches, dataset.window_batches):
        orders = [torch.cat([b.index for b in draw(50, generator=torch.Generator().manual_seed(7))]) for _ in "ab"]
        assert orders[0].tolist() == orders[1].tolist()
    some = torch.tensor([5, 0])
    assert dataset.window_batch(some).index.tolist() == [5, 0]


def test_dataset_attributes(recorded) -> None:
    one = WindowDataset(DemoSet((recorded[1][0],)), 1, 1)  # J = H = 1 is allowed
    assert (one.scenario, one.n_actions, one.episodes) == ("dynamic", 7, (("procedural", 1, 1),))
    assert one.device == torch.device("cpu")
    assert one.positions.dtype == one.gazes.dtype == one.expert_probs.dtype == torch.float32
    assert one.positions.shape == (1, STEPS + 1, 10, 2) and one.expert_probs.shape == (1, STEPS, 10, 7)


def test_window_batches_ask_the_model_for_the_shared_path(recorded) -> None:
    dataset = WindowDataset(DemoSet(tuple(ep for ep, _ in recorded)), J, H)
    batch = dataset.window_batch(torch.tensor([0, 20]))
    seen = {}

    def model(observation, neighbour_index=None):
        seen["neighbour_index"] = neighbour_index
        return torch.zeros(*observation.mask.shape[:2], dataset.n_actions)

    assert batch.logits(model).shape == (9 + 10, dataset.n_actions)
    assert seen["neighbour_index"] is batch.neighbour_index and batch.neighbour_index.shape == (2, 10, J)


def test_batch_logits_are_the_models_on_real_slots(recorded) -> None:
    from mgpi_agent.models import ModelConfig, build_model

    dataset = WindowDataset(DemoSet(tuple(ep for ep, _ in recorded)), J, H)
    torch.manual_seed(0)
    model = build_model(ModelConfig("mgpi", n_actions=dataset.n_actions, hidden_size=4)).eval()
    windows = dataset.window_batch(torch.tensor([11, 12, 13]))  # the last of episode 0, two of episode 1
    samples = dataset.batch(torch.arange(11 * 9, 12 * 9))  # episode 0, t = 11
    with torch.no_grad():
        logits = windows.logits(model)
        torch.testing.assert_close(logits[:9], samples.logits(model), atol=1e-5, rtol=1e-5)
    assert logits.shape == (9 + 10 + 10, dataset.n_actions) == (windows.size, dataset.n_actions)


def fake_episode(source: str, layout: int, scenario: str = "static", n: int = 2, steps: int = 3) -> Episode:
    return Episode(
        positions=np.zeros((steps + 1, n, 2), np.float32), gazes=np.ones((steps + 1, n, 2), np.float32),
        actions=np.zeros((steps + 1, n), np.int8), group_ids=np.zeros((steps + 1, n), np.int16),
        expert_probs=np.full((steps, n, 6), 1 / 6, np.float32), scenario=scenario, layout_source=source,
        layout_index=layout, seed=0, n_actions=6 if scenario == "static" else 7,
    )


def test_two_fold_split_by_hand() -> None:
    from mgpi_agent.data import episode_layouts, two_fold_split

    # source a: 3 layouts (both scenarios each), source b: 2 layouts
    episodes = [fake_episode("a", k, s) for k in (0, 1, 2) for s in ("static", "dynamic")]
    episodes += [fake_episode("b", k) for k in (7, 9)]
    first, second = two_fold_split(DemoSet(tuple(episodes)), seed=3)
    layouts = [episode_layouts(fold.episodes) for fold in (first, second)]
    assert not layouts[0] & layouts[1] and len(first) + len(second) == len(episodes)
    # a's odd layout goes to the fold with fewer layouts so far (fold 0, both empty); then b splits 1/1
    assert [sum(src == "a" for src, _ in lay) for lay in layouts] == [2, 1]
    assert [sum(src == "b" for src, _ in lay) for lay in layouts] == [1, 1]
    for fold in (first, second):  # both scenarios of a layout stay together
        for key in episode_layouts(fold.episodes):
            assert sum(e.layout_key == key for e in fold) == (2 if key[0] == "a" else 1)
    assert two_fold_split(DemoSet(tuple(episodes)), seed=3)[0].episodes == first.episodes
    described = DemoSet(tuple(episodes), {"seed": 5}, "/demos")
    folds = two_fold_split(described)
    assert all(fold.config == {"seed": 5} and fold.path == "/demos" for fold in folds)
    def keys(split):
        return [episode_layouts(fold.episodes) for fold in split]

    assert keys(folds) == keys(two_fold_split(described, seed=0))  # the default seed is 0
    assert keys(folds) != keys(two_fold_split(described, seed=1))
    seeds = {tuple(sorted(episode_layouts(two_fold_split(DemoSet(tuple(episodes)), seed=s)[0].episodes))) for s in range(8)}
    assert len(seeds) > 1  # the seed decides which layouts go where
    # with two odd sources the second odd layout goes to the other fold: 3 + 2 layouts each
    odd = episodes + [fake_episode("c", k) for k in (0, 1, 2)]
    sizes = [len(episode_layouts(f.episodes)) for f in two_fold_split(DemoSet(tuple(odd)), seed=0)]
    assert sizes == [4, 4]
    with pytest.raises(ValueError, match="cannot split layout source 'b' into two folds: it has only 1 layout"):
        two_fold_split(DemoSet((fake_episode("b", 7),)))


def test_dataset_refuses_bad_inputs() -> None:
    with pytest.raises(ValueError, match="^cannot build a WindowDataset from an empty demonstration set$"):
        WindowDataset(DemoSet(()), J, H)
    mixed = DemoSet((fake_episode("a", 0, "static"), fake_episode("a", 0, "dynamic")))
    with pytest.raises(ValueError, match=r"mix scenarios \['dynamic', 'static'\] \(A = \[6, 7\]\): select one scenario"):
        WindowDataset(mixed, J, H)
    for bad_j, bad_h in ((0, 4), (3, 0)):
        with pytest.raises(ValueError, match=f"need n_neighbours >= 1 and history >= 1, got J={bad_j}, H={bad_h}"):
            WindowDataset(DemoSet((fake_episode("a", 0),)), bad_j, bad_h)
