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

from mgpi_agent.data import WindowDataset  # noqa: E402
from mgpi_agent.demonstrations import DemoConfig, DemoSet, Episode, load_demonstrations, simulate  # noqa: E402
from social_party_env import social_party_v0  # noqa: E402
from social_party_env.core.observation import FIELDS  # noqa: E402

J, H, STEPS = 3, 4, 12


def record(env, layout: int, seed: int, episode: int):
    """Run the expert; return an :class:`Episode` and what the env showed at each step."""
    observations, infos = env.reset(seed=seed, options={"layout": layout})
    world = env.world
    slots = {a: int(a.split("_")[1]) for a in env.agents}
    positions, gazes, actions = [world.positions], [world.gazes], [world.actions]
    probs, shown = [], []
    for _ in range(STEPS):
        shown.append({slots[a]: observations[a] for a in env.agents})
        probs.append(env.expert_action_probs())
        observations, _, _, _, infos = env.step({a: infos[a]["expert_action"] for a in env.agents})
        positions.append(env.world.positions)
        gazes.append(env.world.gazes)
        actions.append(env.world.actions)
    arrays = {
        "positions": np.array(positions, np.float32), "gazes": np.array(gazes, np.float32),
        "actions": np.array(actions, np.int8), "group_ids": np.zeros((STEPS + 1, world.n_agents), np.int16),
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
    # the real samples, in window order, are the dataset's samples
    assert batch.size == len(dataset)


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
