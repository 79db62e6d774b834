"""tools/closed_loop_errors.py: its rules are the expert's, and its closed loop is ``mgpi rollout``'s."""

from __future__ import annotations

import argparse
import importlib.util
import re
from pathlib import Path

import numpy as np
import pytest
import torch

from mgpi_agent.demonstrations import DemoConfig, episode_seed, simulate
from mgpi_agent.policy import MGpiPolicy
from mgpi_agent.recorder import episode_generators
from mgpi_agent.rollout import EXPERT, rollout
from mgpi_agent.train import TrainConfig, train
from social_party_env.core import expert as expert_rules
from social_party_env.core import world as world_rules
from social_party_env.core.actions import Action
from social_party_env.core.params import WorldParams
from social_party_env.layouts import make_layout_source

TOOL = Path(__file__).resolve().parents[1] / "tools" / "closed_loop_errors.py"


@pytest.fixture(scope="module")
def tool():
    spec = importlib.util.spec_from_file_location("closed_loop_errors", TOOL)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_each_rule_is_what_the_expert_does_there(tool) -> None:
    """On the expert's own episode, every rule's name agrees with the expert's distribution,
    and the rules only other policies reach never occur."""
    params = WorldParams(scenario="static")
    _, world_rng, expert_rng = episode_generators(episode_seed(0, 0))
    world = world_rules.initial(make_layout_source("procedural")[4000], params, world_rng)
    seen = set()
    for _ in range(80):
        probs = expert_rules.action_probs(world, params)
        for rule, p in zip(tool.rule_of(world, params), probs):
            seen.add(rule)
            if rule == "speaker->address":
                assert p[Action.STRONGLY_ADDRESSING] + p[Action.WEAKLY_ADDRESSING] == 1.0
            if rule == "addressee->respond":
                assert p[Action.RESPONDING] == 1.0
            if rule in ("speaker->speak on", "responder->speak", "addresser->speak"):
                assert p[Action.SPEAKING] == 1.0
        world = world_rules.transition(world, expert_rules.sample_actions(probs, expert_rng), params, world_rng)
    assert {"speaker->address", "addressee->respond", "listener"} <= seen
    assert not seen & {"extra talker->listen", "nobody talks", "lapsed addressee"}


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """``(demos, checkpoint)``: two static demonstrations and an MGpi run of seconds on them."""
    folder = tmp_path_factory.mktemp("tiny_run")
    demos = simulate(DemoConfig(layouts=(("procedural", 2),), scenarios=("static",), steps=30), folder / "demos",
                     progress=False)
    checkpoint = train(TrainConfig(epochs=1, batch_size=256, hidden_size=16, samples_per_epoch=500, device="cpu",
                                   out_dir=str(folder / "run"), progress=False), demos).checkpoint
    return Path(demos), Path(checkpoint)


@pytest.fixture
def one_thread():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def test_its_closed_loop_is_the_rollouts(tool, tiny_run, one_thread, capsys: pytest.CaptureFixture) -> None:
    checkpoint = tiny_run[1]
    args = argparse.Namespace(checkpoint=checkpoint, layouts=[667, 4000], seeds=[3], steps=40, temperature=1.0,
                              greedy=False, expert_drives=False)
    tool.run(args)
    stats = rollout(MGpiPolicy.from_checkpoint(checkpoint), {"scenario": "static", "max_cycles": 40}, episodes=2,
                    seed=3, layouts=[667, 4000])
    printed = dict(re.findall(r"'(one|none|several)': ([0-9.]+)", capsys.readouterr().out.splitlines()[0]))
    assert float(printed["one"]) == pytest.approx(stats["one_talker_fraction"], abs=1e-3)
    assert float(printed.get("none", 0.0)) == pytest.approx(stats["no_talker_fraction"], abs=1e-3)
    assert np.isclose(float(printed.get("several", 0.0)), stats["several_talkers_fraction"], atol=1e-3)


def test_mate_affinities_reads_the_gate_in_each_guests_frame() -> None:
    """tools/mate_affinities.py: every ordered mate pair of the big groups once, by distance,
    and K is the gate's own output for that pair as the env observes it."""
    from mgpi_agent.groups.gate import load_gate

    spec = importlib.util.spec_from_file_location("mate_affinities", TOOL.parent / "mate_affinities.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    gate = load_gate("mgpi_agent/weights/kpm_gate_default.json")
    layout = make_layout_source("procedural")[78]  # one group of six
    distances, affinity = module.mate_affinities(gate, layout, min_size=4)
    assert distances.size == 6 * 5 and np.all(np.diff(distances) >= 0) and np.all((affinity >= 0) & (affinity <= 1))
    # guest 0 and its nearest mate, by hand: the mate's gaze and position in guest 0's frame
    positions, gazes = layout.positions, layout.gazes
    mate = int(np.argsort(np.linalg.norm(positions - positions[0], axis=1))[1])
    c, s = gazes[0]
    rotation = np.array([[c, s], [-s, c]])
    by_hand = gate((gazes[mate] @ rotation.T)[None], ((positions[mate] - positions[0]) @ rotation.T)[None])[0]
    pair = np.flatnonzero(np.isclose(distances, np.linalg.norm(positions[mate] - positions[0])))
    assert np.any(np.isclose(affinity[pair], by_hand))
    assert module.mate_affinities(gate, layout, min_size=7)[0].size == 0


@pytest.fixture(scope="module")
def oracle_tool():
    spec = importlib.util.spec_from_file_location("oracle_gate", TOOL.parent / "oracle_gate.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_oracle_gate_weighs_mates_one_and_everyone_else_zero(oracle_tool) -> None:
    """tools/oracle_gate.py: with nobody marked a mate the pooled message is that of no neighbour
    at all; marking some changes it; the gate's own output is replaced, not mixed in."""
    from mgpi_agent.models import ModelConfig, build_model
    from social_party_env.core.observation import Observation

    torch.manual_seed(0)
    model = build_model(ModelConfig(architecture="mgpi", n_actions=6, hidden_size=8))
    hook = oracle_tool.OracleGate(model)
    generator = torch.Generator().manual_seed(1)
    B, J, H = 5, 4, 3
    actions = torch.nn.functional.one_hot(torch.randint(0, 6, (B, J + 1, H), generator=generator), 6).float()
    gaze = torch.nn.functional.normalize(torch.randn(B, J, H, 2, generator=generator), dim=-1)
    observation = Observation(gaze, torch.randn(B, J, H, 2, generator=generator), actions[:, :J], actions[:, J],
                              torch.ones(B, J))
    hook.same_group = torch.zeros(B, J, dtype=torch.bool)
    alone = observation._replace(mask=torch.zeros(B, J))
    torch.testing.assert_close(model(observation), model(alone))
    hook.same_group = torch.tensor([[True, False, False, False]] * B)
    assert not torch.allclose(model(observation), model(alone))
    # only the first neighbour counts: moving the others changes nothing
    moved = observation._replace(rel_pos=observation.rel_pos.clone())
    moved.rel_pos[:, 1:] += 5.0
    torch.testing.assert_close(model(moved), model(observation))


def test_the_oracle_tools_closed_loop_is_the_rollouts(oracle_tool, tiny_run, one_thread) -> None:
    """Without the oracle, the tool's closed loop of a trained policy is ``mgpi rollout``'s."""
    from mgpi_agent.models import load_checkpoint

    demos, checkpoint = tiny_run
    model = load_checkpoint(checkpoint)[0].eval()
    fractions = oracle_tool.closed_loop(model, None, [667, 4000], [3], 40, n_neighbours=12, history=15)
    stats = rollout(MGpiPolicy.from_checkpoint(checkpoint), {"scenario": "static", "max_cycles": 40}, episodes=2,
                    seed=3, layouts=[667, 4000])
    assert fractions["one"] == pytest.approx(stats["one_talker_fraction"], abs=1e-3)
    assert fractions["none"] == pytest.approx(stats["no_talker_fraction"], abs=1e-3)
    assert fractions["several"] == pytest.approx(stats["several_talkers_fraction"], abs=1e-3)
    # the oracle's own training and closed loop run, and the same seed gives the same numbers
    from mgpi_agent.data import WindowDataset
    from mgpi_agent.demonstrations import load_demonstrations

    dataset = WindowDataset(load_demonstrations(demos, scenario="static"), 6, 15)
    config = TrainConfig(n_neighbours=6, epochs=1, batch_size=128, hidden_size=8, weight_average=0.9, progress=False)
    runs = [oracle_tool.closed_loop(*oracle_tool.train_bc(dataset, config, oracle=True), [667], [0], 12, 6, 15)
            for _ in range(2)]
    assert runs[0] == runs[1] and sum(runs[0].values()) == pytest.approx(1.0)
    # a frozen gate keeps its weights through the training; the rest trains
    from mgpi_agent.train import model_config_of

    hidden = model_config_of(config, dataset.n_actions).gate_hidden_size
    frozen = torch.nn.Sequential(torch.nn.Linear(4, hidden), torch.nn.ELU(), torch.nn.Linear(hidden, 1))
    policy, hook = oracle_tool.train_bc(dataset, config, oracle=False, frozen_gate=frozen)
    assert hook is None
    for k in (0, 2):
        assert torch.equal(policy.gate[k].weight, frozen[k].weight) and torch.equal(policy.gate[k].bias, frozen[k].bias)
    fresh, _ = oracle_tool.train_bc(dataset, config, oracle=False)
    assert not torch.equal(policy.policy[0].weight, fresh.policy[0].weight)


def test_the_gate_accuracy_counts_each_pair_against_the_simulators_groups(oracle_tool, tiny_run, one_thread) -> None:
    """tools/oracle_gate.py --gate-accuracy: a gate that calls everyone a mate is right on every
    mate and no other; the expert acting keeps the expert's one talker whatever the policy."""
    from mgpi_agent.models import load_checkpoint

    model = load_checkpoint(tiny_run[1])[0].eval()
    with torch.no_grad():
        model.gate[2].bias.fill_(100.0)  # the gate's value far above 0 for everyone
    accuracy = oracle_tool.GateAccuracy()
    driven = oracle_tool.closed_loop(model, None, [667], [3], 30, 6, 15, expert_drives=True, gate_accuracy=accuracy)
    right, counts = accuracy.fractions(), accuracy.counts
    assert right["mates"] == 1.0 and right["others"] == 0.0 and counts["others"][1] > 0
    assert counts["all"][1] == counts["mates"][1] + counts["others"][1]
    assert right["all"] == pytest.approx(counts["mates"][1] / counts["all"][1])
    expert = rollout(EXPERT, {"scenario": "static", "max_cycles": 30}, episodes=1, seed=3, layouts=[667])
    assert driven["one"] == pytest.approx(expert["one_talker_fraction"], abs=1e-3)


def test_the_pretrained_gate_learns_the_simulators_groups_of_held_out_scenes(oracle_tool, monkeypatch) -> None:
    """tools/oracle_gate.py --gate pretrained: a same-group classifier of procedural frames that
    beats "everyone is a stranger" on a layout it did not train on."""
    from mgpi_agent.groups.transfer import pair_features

    monkeypatch.setattr(oracle_tool, "PRETRAIN_STEPS", 300)
    held_out = 4001  # 1 + 50 k: in the training range unless held out
    net = oracle_tool.pretrained_pair_gate([held_out], hidden=16, every=50)
    layout = make_layout_source("procedural")[held_out]
    features = pair_features(layout.positions, layout.orientations)[..., :4]
    same = layout.group_ids[:, None] == layout.group_ids[None, :]
    near = (np.linalg.norm(features[..., 2:], axis=-1) < 3.0) & ~np.eye(layout.n_agents, dtype=bool)
    with torch.no_grad():
        predicted = net(torch.as_tensor(features[near], dtype=torch.float32))[:, 0].numpy() > 0
    accuracy = float((predicted == same[near]).mean())
    assert accuracy > max(same[near].mean(), 1 - same[near].mean())
