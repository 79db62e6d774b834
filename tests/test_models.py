"""Tests of the MGpi network, its baselines, and checkpoints."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterator
from pathlib import Path

import pytest
import torch
import torch.nn.functional as F

from mgpi_agent.models import (
    ARCHITECTURES,
    CHECKPOINT_FORMAT_VERSION,
    ModelConfig,
    NoKPMGateError,
    build_model,
    count_flops_per_sample,
    load_checkpoint,
    save_checkpoint,
)
from mgpi_agent.models.checkpoint import CHECKPOINT_FORMAT
from mgpi_agent.models.networks import action_durations, with_gaze_alignment
from social_party_env.core.observation import Observation, ObservationLayout

ALL_ARCHITECTURES = sorted(ARCHITECTURES)
NEIGHBOUR_ARCHITECTURES = ["eqpool", "histkpm", "mgpi", "nso", "socpool"]
GATED_ARCHITECTURES = ["histkpm", "mgpi", "nso"]


def small_config(architecture: str, n_actions: int = 6, gaze_alignment: bool = False,
                 durations: bool = False, two_hop: bool = False, history_gate: bool = False,
                 context_steps: int = 0) -> ModelConfig:
    return ModelConfig(
        architecture=architecture,
        n_actions=n_actions,
        hidden_size=8,
        gate_hidden_size=8,
        policy_hidden_size=8,
        gaze_alignment=gaze_alignment,
        action_durations=durations,
        two_hop_gate=two_hop,
        history_gate=history_gate,
        context_gate_steps=context_steps,
    )


def random_observation(
    generator: torch.Generator,
    batch: tuple[int, ...],
    n_neighbours: int,
    history: int,
    n_actions: int,
    real_probability: float = 0.7,
) -> Observation:
    """Observations like the env's: padded slots hold zeros; positions within ~2 m."""
    angle = torch.rand(*batch, n_neighbours, history, generator=generator) * 2 * math.pi
    rel_gaze = torch.stack([torch.cos(angle), torch.sin(angle)], dim=-1)
    rel_pos = (torch.rand(*batch, n_neighbours, history, 2, generator=generator) - 0.5) * 4.0
    neighbour_actions = F.one_hot(
        torch.randint(n_actions, (*batch, n_neighbours, history), generator=generator), n_actions
    ).float()
    own_actions = F.one_hot(
        torch.randint(n_actions, (*batch, history), generator=generator), n_actions
    ).float()
    mask = (torch.rand(*batch, n_neighbours, generator=generator) < real_probability).float()
    m4 = mask[..., None, None]
    return Observation(rel_gaze * m4, rel_pos * m4, neighbour_actions * m4, own_actions, mask)


def with_padding(
    observation: Observation, extra_slots: int, generator: torch.Generator, fill: str = "garbage"
) -> Observation:
    """Append ``extra_slots`` padded neighbour slots (mask 0) holding garbage or NaN."""

    def pad(tensor: torch.Tensor, neighbour_dim: int) -> torch.Tensor:
        shape = list(tensor.shape)
        shape[neighbour_dim] = extra_slots
        if fill == "nan":
            junk = torch.full(shape, float("nan"))
        else:
            junk = torch.randn(shape, generator=generator) * 100.0
        return torch.cat([tensor, junk], dim=neighbour_dim)

    mask = torch.cat(
        [observation.mask, torch.zeros(*observation.mask.shape[:-1], extra_slots)], dim=-1
    )
    return Observation(
        pad(observation.rel_gaze, -3),
        pad(observation.rel_pos, -3),
        pad(observation.neighbour_actions, -3),
        observation.own_actions,
        mask,
    )


@pytest.fixture(autouse=True)
def single_thread() -> Iterator[None]:
    """Tiny tensors: one intra-op thread is faster, and immune to a busy machine."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


# ----------------------------------------------------------------------------- shapes, config


@pytest.mark.parametrize("architecture", ALL_ARCHITECTURES)
@pytest.mark.parametrize("n_actions", [6, 7])
def test_output_shape_for_any_leading_dims(architecture: str, n_actions: int) -> None:
    generator = torch.Generator().manual_seed(0)
    model = build_model(small_config(architecture, n_actions))
    observation = random_observation(generator, (2, 3), 5, 4, n_actions)
    logits = model(observation)
    assert logits.shape == (2, 3, n_actions)
    assert torch.isfinite(logits).all()
    probs = model.probs(observation)
    torch.testing.assert_close(probs.sum(-1), torch.ones(2, 3))


def test_flat_env_observations_go_through_the_layout() -> None:
    generator = torch.Generator().manual_seed(1)
    layout = ObservationLayout(n_neighbours=4, history=3, n_actions=7)
    observation = random_observation(generator, (10,), 4, 3, 7)
    flat = layout.flatten(observation)
    model = build_model(small_config("mgpi", 7))
    torch.testing.assert_close(model(layout.split(flat)), model(observation))


def test_unknown_architecture_lists_valid_names() -> None:
    with pytest.raises(ValueError, match="mgpi.*nso|eqpool.*mgpi"):
        ModelConfig(architecture="transformer")
    with pytest.raises(ValueError, match="positive int"):
        ModelConfig(hidden_size=0)
    with pytest.raises(ValueError, match="unknown ModelConfig fields"):
        ModelConfig.from_dict({"architecture": "mgpi", "layers": 3})


def test_wrong_action_count_is_a_clear_error() -> None:
    generator = torch.Generator().manual_seed(2)
    model = build_model(small_config("mgpi", 7))
    with pytest.raises(ValueError, match="A=6"):
        model(random_observation(generator, (3,), 2, 2, 6))


# ----------------------------------------------------------------------------- masking, J, H


@pytest.mark.parametrize("architecture,gaze_alignment,durations,two_hop,history_gate",
                         [(a, False, False, False, False) for a in ALL_ARCHITECTURES]
                         + [("mgpi", True, False, False, False), ("histkpm", True, False, False, False)]
                         + [(a, False, True, False, False) for a in ("mgpi", "socpool", "sso")]
                         + [(a, False, False, True, False) for a in GATED_ARCHITECTURES]
                         + [(a, False, False, False, True) for a in GATED_ARCHITECTURES]
                         + [("mgpi", False, True, False, True)])
@pytest.mark.parametrize("fill", ["garbage", "nan"])
@pytest.mark.parametrize("context_steps", [0, 3])
def test_padded_slots_change_nothing(architecture: str, fill: str, gaze_alignment: bool, durations: bool,
                                     two_hop: bool, history_gate: bool, context_steps: int) -> None:
    if context_steps and architecture not in GATED_ARCHITECTURES:
        pytest.skip("the context gate is a term of the KPM gate")
    generator = torch.Generator().manual_seed(3)
    torch.manual_seed(3)
    model = build_model(small_config(architecture, gaze_alignment=gaze_alignment, durations=durations,
                                     two_hop=two_hop, history_gate=history_gate, context_steps=context_steps))
    observation = random_observation(generator, (16,), 4, 5, 6, real_probability=1.0)
    observation = observation._replace(mask=observation.mask.clone())
    observation.mask[0] = 0.0  # one sample with no neighbour at all
    padded = with_padding(observation, extra_slots=8, generator=generator, fill=fill)
    expected = model(observation)
    logits = model(padded)
    torch.testing.assert_close(logits, expected, rtol=1e-5, atol=1e-6)
    logits.sum().backward()
    assert all(torch.isfinite(p.grad).all() for p in model.parameters() if p.grad is not None)


@pytest.mark.parametrize("architecture,two_hop,history_gate,context_steps",
                         [(a, False, False, 0) for a in NEIGHBOUR_ARCHITECTURES]
                         + [("mgpi", True, False, 0), ("mgpi", False, True, 0), ("mgpi", False, False, 4),
                            ("histkpm", False, True, 2)])
def test_neighbour_order_does_not_matter(architecture: str, two_hop: bool, history_gate: bool,
                                         context_steps: int) -> None:
    generator = torch.Generator().manual_seed(4)
    torch.manual_seed(4)
    model = build_model(small_config(architecture, two_hop=two_hop, history_gate=history_gate,
                                     context_steps=context_steps))
    observation = random_observation(generator, (12,), 6, 4, 6)
    permutation = torch.randperm(6, generator=generator)
    permuted = Observation(
        observation.rel_gaze[:, permutation],
        observation.rel_pos[:, permutation],
        observation.neighbour_actions[:, permutation],
        observation.own_actions,
        observation.mask[:, permutation],
    )
    torch.testing.assert_close(model(permuted), model(observation), rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("architecture", ALL_ARCHITECTURES)
def test_any_number_of_neighbours_and_history_at_test_time(architecture: str) -> None:
    generator = torch.Generator().manual_seed(5)
    model = build_model(small_config(architecture))
    train_time = random_observation(generator, (8,), 4, 15, 6)
    model(train_time).sum().backward()  # "trained" at J=4
    with torch.no_grad():
        many = model(random_observation(generator, (8,), 12, 15, 6))
        short = model(random_observation(generator, (8,), 12, 3, 6))
    assert many.shape == short.shape == (8, 6)


def test_neighbours_change_the_output_unless_the_architecture_ignores_them() -> None:
    generator = torch.Generator().manual_seed(6)
    observation = random_observation(generator, (8,), 3, 4, 6, real_probability=1.0)
    alone = observation._replace(mask=torch.zeros_like(observation.mask))
    for architecture in ALL_ARCHITECTURES:
        torch.manual_seed(6)
        model = build_model(small_config(architecture))
        differs = not torch.allclose(model(observation), model(alone))
        assert differs == (architecture != "sso"), architecture


def test_nso_ignores_own_actions_and_sso_uses_them() -> None:
    generator = torch.Generator().manual_seed(7)
    observation = random_observation(generator, (8,), 3, 4, 6)
    other_self = observation._replace(own_actions=observation.own_actions.roll(1, dims=0))
    for architecture, uses_self in [("nso", False), ("sso", True), ("mgpi", True)]:
        model = build_model(small_config(architecture))
        assert (not torch.allclose(model(observation), model(other_self))) == uses_self


def test_socpool_drops_neighbours_off_the_grid() -> None:
    generator = torch.Generator().manual_seed(8)
    torch.manual_seed(8)
    config = small_config("socpool")
    model = build_model(config)
    observation = random_observation(generator, (4,), 2, 3, 6, real_probability=1.0)
    half_width = config.socpool_grid / 2 * config.socpool_cell_size_m
    far = observation.rel_pos.clone()
    far[:, 1, -1] = torch.tensor([half_width + 0.01, 0.0])  # just ahead of the grid's edge
    far_observation = observation._replace(rel_pos=far)
    only_first = far_observation._replace(mask=torch.tensor([[1.0, 0.0]]).expand(4, 2))
    torch.testing.assert_close(model(far_observation), model(only_first))
    near = far.clone()
    near[:, 1, -1] = torch.tensor([half_width - 0.01, 0.0])
    assert not torch.allclose(model(observation._replace(rel_pos=near)), model(only_first))


# ----------------------------------------------------------------------------- KPM gate


@pytest.mark.parametrize("architecture", GATED_ARCHITECTURES)
def test_gate_is_in_unit_interval_even_for_extreme_inputs(architecture: str) -> None:
    generator = torch.Generator().manual_seed(9)
    model = build_model(small_config(architecture))
    with torch.no_grad():
        for parameter in model.gate.parameters():
            parameter.mul_(20.0)  # push the hard-sigmoid into saturation both ways
        weights = model.kpm_gate(
            torch.randn(1000, 2, generator=generator) * 10,
            torch.randn(1000, 2, generator=generator) * 10,
        )
    assert weights.shape == (1000,)
    assert weights.min() >= 0.0 and weights.max() <= 1.0
    assert weights.min() == 0.0 and weights.max() == 1.0


@pytest.mark.parametrize("architecture", GATED_ARCHITECTURES)
def test_kpm_gate_is_the_gate_used_in_forward(architecture: str) -> None:
    generator = torch.Generator().manual_seed(10)
    model = build_model(small_config(architecture))
    observation = random_observation(generator, (3, 5), 6, 4, 6)
    seen: list[torch.Tensor] = []
    handle = model.gate[-1].register_forward_hook(lambda module, inputs, output: seen.append(output))
    logits, gate_logits = model(observation, with_gate_logits=True)
    handle.remove()
    assert len(seen) == 1
    inside = seen[0].reshape(3, 5, 6)
    standalone = model.kpm_gate(observation.rel_gaze[..., -1, :], observation.rel_pos[..., -1, :])
    assert standalone.shape == (3, 5, 6)
    real = observation.mask > 0
    torch.testing.assert_close(inside[real], standalone[real])
    # the logits it returns are the gate's before its hard sigmoid; the actions' logits are forward's
    current = torch.cat([observation.rel_gaze[..., -1, :], observation.rel_pos[..., -1, :]], dim=-1)
    logit_standalone = model.gate[:-1](current).squeeze(-1)  # the gate before its hard sigmoid
    torch.testing.assert_close(gate_logits[real], logit_standalone[real])
    assert torch.equal(logits, model(observation))


@pytest.mark.parametrize("architecture", ["sso", "eqpool", "socpool"])
def test_architectures_without_gate_say_so(architecture: str) -> None:
    model = build_model(small_config(architecture))
    assert not model.has_kpm_gate
    with pytest.raises(NoKPMGateError, match=architecture):
        model.kpm_gate(torch.zeros(3, 2), torch.zeros(3, 2))


def reloaded(tmp_path: Path, model: torch.nn.Module, config: ModelConfig, seed: int) -> ModelConfig:
    """Save and load ``model``; assert the loaded one computes the same logits; its config."""
    loaded, loaded_config, _ = load_checkpoint(save_checkpoint(tmp_path / "model.pt", model, config, {}))
    observation = random_observation(torch.Generator().manual_seed(seed), (5,), 3, 4, 6)
    with torch.no_grad():
        torch.testing.assert_close(loaded(observation), model(observation), rtol=0, atol=0)
    return loaded_config


def test_gaze_alignment_gives_the_mutual_gaze_cosines() -> None:
    # in my frame (my gaze +x): a neighbour ahead looking back at me, one to my left looking
    # away along +x, one behind me looking at me from 2 m, and a padded slot (all zeros)
    rel_gaze = torch.tensor([[-1.0, 0.0], [1.0, 0.0], [1.0, 0.0], [0.0, 0.0]])
    rel_pos = torch.tensor([[1.0, 0.0], [0.0, 1.0], [-2.0, 0.0], [0.0, 0.0]])
    features = with_gaze_alignment(rel_gaze, rel_pos)
    assert features.shape == (4, 6)
    torch.testing.assert_close(features[:, :4], torch.cat([rel_gaze, rel_pos], dim=-1))
    looks_at_me, i_look_at_it = features[:, 4], features[:, 5]
    torch.testing.assert_close(looks_at_me, torch.tensor([1.0, 0.0, 1.0, 0.0]))
    torch.testing.assert_close(i_look_at_it, torch.tensor([1.0, 0.0, -1.0, 0.0]))


@pytest.mark.parametrize("architecture", ["mgpi", "histkpm"])
def test_gaze_alignment_is_kept_by_checkpoints_and_widens_only_the_encoder(tmp_path: Path,
                                                                          architecture: str) -> None:
    config = small_config(architecture, gaze_alignment=True)
    model = build_model(config)
    encoder = model.joint_encoder if architecture == "histkpm" else model.nonverbal_encoder
    plain = small_config(architecture)
    assert encoder.input_size == (build_model(plain).joint_encoder.input_size if architecture == "histkpm"
                                  else 4) + 2
    assert model.gate[0].in_features == 4  # the gate keeps the paper's inputs
    assert reloaded(tmp_path, model, config, seed=12).gaze_alignment
    H, h = 15, 8
    assert (count_flops_per_sample(config, 12, H) - count_flops_per_sample(plain, 12, H)
            == 2 * 12 * H * 3 * h * 2)  # two more inputs of one GRU per neighbour
    with pytest.raises(ValueError, match="gaze_alignment"):
        ModelConfig(gaze_alignment=1)


def test_action_durations_count_the_trailing_run_of_the_current_action() -> None:
    eye = torch.eye(4)
    histories = torch.stack([
        eye[[0, 1, 1, 2, 2]],  # two trailing steps of action 2
        eye[[3, 3, 3, 3, 3]],  # the whole window in action 3
        eye[[1, 2, 1, 1, 0]],  # just changed to action 0
        torch.zeros(5, 4),     # a padded slot
    ])
    expected = torch.stack([eye[2] * 2 / 5, eye[3] * 5 / 5, eye[0] * 1 / 5, torch.zeros(4)])
    torch.testing.assert_close(action_durations(histories), expected)


@pytest.mark.parametrize("architecture", ["mgpi", "socpool", "sso"])
def test_action_durations_are_kept_by_checkpoints_and_reach_the_policy(tmp_path: Path, architecture: str) -> None:
    config = small_config(architecture, durations=True)
    model, plain = build_model(config), build_model(small_config(architecture))
    cells = 16 if architecture == "socpool" else (0 if architecture == "sso" else 1)
    assert model.policy[0].in_features == plain.policy[0].in_features + (cells + 1) * 6
    assert reloaded(tmp_path, model, config, seed=13).action_durations
    H, p = 15, 8
    assert (count_flops_per_sample(config, 12, H) - count_flops_per_sample(small_config(architecture), 12, H)
            == 2 * (cells + 1) * 6 * p)  # the policy head's extra inputs
    with pytest.raises(ValueError, match="action_durations"):
        ModelConfig(action_durations="yes")


# ----------------------------------------------------------------------------- FLOPs


def test_flop_count_follows_the_documented_formula() -> None:
    config = ModelConfig(architecture="mgpi", n_actions=7)  # h=64, g=32, p=64
    J, H, h, A = 12, 15, 64, 7
    gru = lambda inputs: H * 3 * h * (inputs + h)  # noqa: E731
    expected = (J * (gru(4) + gru(A)) + J * (4 * 32 + 32) + gru(A) + (2 * h + h) * 64 + 64 * A) * 2
    assert count_flops_per_sample(config, J, H) == expected
    sso = ModelConfig(architecture="sso", n_actions=7)
    assert count_flops_per_sample(sso, 2, H) == count_flops_per_sample(sso, 12, H)
    for architecture in ALL_ARCHITECTURES:
        assert count_flops_per_sample(ModelConfig(architecture=architecture), J, H) > 0


# ----------------------------------------------------------------------------- checkpoints


@pytest.mark.parametrize("architecture", ALL_ARCHITECTURES)
def test_checkpoint_round_trip(tmp_path: Path, architecture: str) -> None:
    generator = torch.Generator().manual_seed(11)
    config = small_config(architecture)
    model = build_model(config)
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-3)
    observation = random_observation(generator, (6,), 3, 4, 6)
    model(observation).sum().backward()
    optimizer.step()
    extra = {
        "optimizer": optimizer.state_dict(),
        "epoch": 3,
        "torch_rng": torch.get_rng_state(),
        "note": "hello",
    }
    path = save_checkpoint(tmp_path / "run" / "model.pt", model, config, extra)
    assert sorted(p.name for p in path.parent.iterdir()) == ["model.pt"]  # no temp file left

    loaded, loaded_config, loaded_extra = load_checkpoint(path)
    assert loaded_config == config
    with torch.no_grad():
        torch.testing.assert_close(loaded(observation), model(observation), rtol=0, atol=0)
    assert loaded_extra["epoch"] == 3 and loaded_extra["note"] == "hello"
    torch.testing.assert_close(loaded_extra["torch_rng"], extra["torch_rng"])
    resumed = torch.optim.Adam(loaded.parameters(), lr=1e-3)
    resumed.load_state_dict(loaded_extra["optimizer"])


def test_corrupt_and_foreign_files_are_value_errors(tmp_path: Path) -> None:
    corrupt = tmp_path / "corrupt.pt"
    corrupt.write_bytes(b"this is not a checkpoint")
    with pytest.raises(ValueError, match="corrupt.pt.*corrupt"):
        load_checkpoint(corrupt)

    truncated = tmp_path / "truncated.pt"
    config = small_config("mgpi")
    save_checkpoint(truncated, build_model(config), config)
    truncated.write_bytes(truncated.read_bytes()[:200])
    with pytest.raises(ValueError, match="truncated.pt"):
        load_checkpoint(truncated)

    foreign = tmp_path / "foreign.pt"
    torch.save({"weights": torch.zeros(3)}, foreign)
    with pytest.raises(ValueError, match="foreign.pt is not an MGpi checkpoint"):
        load_checkpoint(foreign)

    with pytest.raises(FileNotFoundError):
        load_checkpoint(tmp_path / "missing.pt")
    with pytest.raises(FileNotFoundError, match="a run folder: its checkpoint is"):
        load_checkpoint(tmp_path)


def test_a_device_the_machine_lacks_is_said_so_not_called_corruption(tmp_path: Path) -> None:
    from mgpi_agent.devices import DeviceError

    path = tmp_path / "good.pt"
    config = small_config("mgpi")
    save_checkpoint(path, build_model(config), config)
    with pytest.raises(DeviceError, match="'cdua' is not a torch device name"):
        load_checkpoint(path, map_location="cdua")
    if not torch.cuda.is_available():
        with pytest.raises(DeviceError, match="no CUDA"):
            load_checkpoint(path, map_location="cuda")


def test_other_format_version_is_a_value_error(tmp_path: Path) -> None:
    path = tmp_path / "future.pt"
    config = small_config("mgpi")
    torch.save(
        {
            "format": CHECKPOINT_FORMAT,
            "format_version": CHECKPOINT_FORMAT_VERSION + 1,
            "config": config.to_dict(),
            "state_dict": build_model(config).state_dict(),
            "extra": {},
        },
        path,
    )
    with pytest.raises(ValueError, match="future.pt.*format version"):
        load_checkpoint(path)


def test_weights_not_matching_the_stated_architecture(tmp_path: Path) -> None:
    path = tmp_path / "mislabelled.pt"
    mgpi = small_config("mgpi")
    torch.save(
        {
            "format": CHECKPOINT_FORMAT,
            "format_version": CHECKPOINT_FORMAT_VERSION,
            "config": small_config("socpool").to_dict(),
            "state_dict": build_model(mgpi).state_dict(),
            "extra": {},
        },
        path,
    )
    with pytest.raises(ValueError, match="mislabelled.pt.*'socpool'"):
        load_checkpoint(path)


def test_unloadable_extra_is_refused_and_old_file_kept(tmp_path: Path) -> None:
    np = pytest.importorskip("numpy")
    path = tmp_path / "model.pt"
    config = small_config("mgpi")
    model = build_model(config)
    save_checkpoint(path, model, config, {"epoch": 1})
    with pytest.raises(ValueError, match="weights_only"):
        save_checkpoint(path, model, config, {"epoch": 2, "state": np.random.get_state()})
    assert load_checkpoint(path)[2] == {"epoch": 1}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["model.pt"]


# ----------------------------------------------------------------------------- learning


def front_neighbour_task(
    generator: torch.Generator, n_samples: int, n_actions: int, history: int
) -> tuple[Observation, torch.Tensor]:
    """Two real neighbours, one ahead (x > 0) and one behind, in random slot order, plus
    a padded slot; the target is the last action of the neighbour ahead."""
    observation = random_observation(
        generator, (n_samples,), 3, history, n_actions, real_probability=1.0
    )
    rel_pos = observation.rel_pos.clone()
    rel_pos[:, 0, :, 0] = rel_pos[:, 0, :, 0].abs() + 0.2  # neighbour 0 ahead ...
    rel_pos[:, 1, :, 0] = -rel_pos[:, 1, :, 0].abs() - 0.2  # ... neighbour 1 behind
    mask = torch.tensor([1.0, 1.0, 0.0]).expand(n_samples, 3)
    swap = torch.rand(n_samples, generator=generator) < 0.5
    order = torch.where(swap[:, None], torch.tensor([1, 0, 2]), torch.tensor([0, 1, 2]))
    rows = torch.arange(n_samples)[:, None]
    target = observation.neighbour_actions[:, 0, -1].argmax(-1)
    shuffled = Observation(
        observation.rel_gaze[rows, order] * mask[..., None, None],
        rel_pos[rows, order] * mask[..., None, None],
        observation.neighbour_actions[rows, order] * mask[..., None, None],
        observation.own_actions,
        mask,
    )
    return shuffled, target


@pytest.mark.parametrize(("architecture", "generalises"), [("mgpi", True), ("eqpool", False)])
def test_learns_a_target_given_by_the_neighbour_in_front(
    architecture: str, generalises: bool
) -> None:
    """A few hundred Adam steps fit the task; with the KPM gate they also generalise.

    (Measured: MGpi and NSO reach ~1e-4 held-out loss; EQPOOL and SOCPOOL fit the
    training set but memorise it, held-out loss above log(A): without a gate the
    "who is ahead" selection has to be learnt inside the messages.)
    """
    generator = torch.Generator().manual_seed(12)
    torch.manual_seed(12)
    n_actions = 6
    train_observation, train_target = front_neighbour_task(generator, 512, n_actions, 3)
    test_observation, test_target = front_neighbour_task(generator, 256, n_actions, 3)
    model = build_model(ModelConfig(architecture=architecture, n_actions=n_actions, hidden_size=16))
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-2)
    for _ in range(250):
        loss = F.cross_entropy(model(train_observation), train_target)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    with torch.no_grad():
        test_loss = F.cross_entropy(model(test_observation), test_target)
    assert loss.item() < 0.25 * math.log(n_actions)
    if generalises:
        assert test_loss.item() < 0.5 * math.log(n_actions)


def test_two_hop_gate_reaches_a_mate_through_the_one_beside_it() -> None:
    """``two_hop_gate``: each neighbour's weight is ``max(K_j, max_k min(K_k, K_kj))``, ``K_kj``
    the pairwise gate of j in k's frame, as the env would observe j from k; computed here by
    hand from the model's own pairwise gate."""
    from mgpi_agent.models.config import KPM_GATED
    from mgpi_agent.models.networks import POOLING

    assert set(KPM_GATED) == {name for name, pooling in POOLING.items() if pooling == "kpm"}
    torch.manual_seed(5)
    model = build_model(small_config("mgpi", two_hop=True))
    generator = torch.Generator().manual_seed(5)
    observation = random_observation(generator, (7,), 4, 3, 6, real_probability=0.8)
    gaze, pos, real = observation.rel_gaze[:, :, -1], observation.rel_pos[:, :, -1], observation.mask > 0.5
    direct = model.kpm_gate(gaze, pos)
    expected = torch.zeros_like(direct)
    for b in range(7):
        for j in range(4):
            best = direct[b, j]
            for k in range(4):
                if k == j or not (real[b, k] and real[b, j]):
                    continue
                c, s = gaze[b, k]
                offset = pos[b, j] - pos[b, k]
                seen = (torch.stack([c * gaze[b, j, 0] + s * gaze[b, j, 1], c * gaze[b, j, 1] - s * gaze[b, j, 0]]),
                        torch.stack([c * offset[0] + s * offset[1], c * offset[1] - s * offset[0]]))
                best = torch.maximum(best, torch.minimum(direct[b, k], model.kpm_gate(*seen)))
            expected[b, j] = best * real[b, j]
    got = model._two_hop(direct, gaze * real[..., None], pos * real[..., None], real) * real
    torch.testing.assert_close(got, expected)
    assert torch.all(got >= direct * real - 1e-7)  # a path never weighs a neighbour less
    pairwise = build_model(small_config("mgpi"))
    pairwise.load_state_dict(model.state_dict())  # the same weights: only the pooling differs
    assert not torch.allclose(pairwise(observation), model(observation))
    with pytest.raises(ValueError, match="two_hop_gate needs a KPM-gated architecture"):
        ModelConfig(architecture="eqpool", two_hop_gate=True)


@pytest.mark.parametrize("option", ["two_hop_gate", "history_gate"])
def test_a_grid_gives_the_gate_options_to_its_gated_architectures_only(option: str) -> None:
    from mgpi_agent.config import TrainConfig
    from mgpi_agent.train import model_config_of

    config = TrainConfig(**{option: True})
    assert [getattr(config.for_architecture(a), option) for a in ("mgpi", "nso", "histkpm", "sso", "eqpool")] == [
        True, True, True, False, False]
    assert getattr(model_config_of(config.for_architecture("nso"), 6), option)
    flag = "--" + option.replace("_", "-")
    with pytest.raises(ValueError, match=f"{flag} changes the KPM gate, and sso has no KPM gate"):
        TrainConfig(architecture="sso", **{option: True})
    with pytest.raises(ValueError, match=f"ModelConfig.{option} needs a KPM-gated architecture"):
        ModelConfig(architecture="eqpool", **{option: True})


def test_two_hop_gate_sees_each_neighbour_as_the_env_would_from_the_other() -> None:
    """The two-hop path's ``K_kj`` is the gate of j observed from k by the env itself
    (``pairwise_relative`` on world positions and gazes), not only a formula restated."""
    from social_party_env.core.observation import pairwise_relative

    torch.manual_seed(6)
    model = build_model(small_config("mgpi", two_hop=True))
    generator = torch.Generator().manual_seed(6)
    positions = (torch.rand(5, 2, generator=generator) - 0.5) * 3.0  # the observer is person 0
    angles = torch.rand(5, generator=generator) * 2 * math.pi
    gazes = torch.stack([torch.cos(angles), torch.sin(angles)], dim=-1)
    rel_gaze, rel_pos = (torch.as_tensor(a, dtype=torch.float32)
                         for a in pairwise_relative(positions.double().numpy(), gazes.double().numpy()))
    gate = model.kpm_gate(rel_gaze, rel_pos)  # (observer, observed)
    seen_gaze, seen_pos = rel_gaze[0, 1:][None], rel_pos[0, 1:][None]  # neighbours 1..4 in 0's frame
    weights = model._two_hop(gate[0, 1:][None], seen_gaze, seen_pos, torch.ones(1, 4, dtype=torch.bool))[0]
    for j in range(4):
        paths = [torch.minimum(gate[0, 1 + k], gate[1 + k, 1 + j]) for k in range(4) if k != j]
        torch.testing.assert_close(weights[j], torch.maximum(gate[0, 1 + j], torch.stack(paths).max()),
                                   rtol=1e-5, atol=1e-6)


def test_the_history_gate_adds_a_term_of_the_neighbours_message_to_the_pairwise_logit() -> None:
    """``history_gate``: the weight of neighbour j is ``hardsigmoid(z_pair(j) + h([N_j, C_j]))``, the
    pairwise term the paper's gate (and ``kpm_gate``) computes; its logits come back from forward."""
    generator = torch.Generator().manual_seed(8)
    torch.manual_seed(8)
    model = build_model(small_config("mgpi", history_gate=True))
    observation = random_observation(generator, (4,), 5, 3, 6)
    seen: list[torch.Tensor] = []
    handle = model.history_gate.register_forward_hook(lambda module, inputs, output: seen.append(inputs[0]))
    _, gate_logits = model(observation, with_gate_logits=True)
    handle.remove()
    messages = seen[0]  # (4, 5, 2h): the Social-STM messages
    pair = model.gate[:-1](torch.cat([observation.rel_gaze[..., -1, :], observation.rel_pos[..., -1, :]], -1))[..., 0]
    real = observation.mask > 0
    torch.testing.assert_close(gate_logits[real], (pair + model.history_gate(messages)[..., 0])[real])
    # zero the history term and the network is the paper's gate again
    plain = build_model(small_config("mgpi"))
    plain.load_state_dict({k: v for k, v in model.state_dict().items() if not k.startswith("history_gate")})
    torch.nn.init.zeros_(model.history_gate[-1].weight)
    torch.nn.init.zeros_(model.history_gate[-1].bias)
    torch.testing.assert_close(model(observation), plain(observation))


@pytest.mark.parametrize("architecture", ["mgpi", "histkpm"])
def test_the_history_gate_is_kept_by_checkpoints_and_counted_in_the_flops(tmp_path: Path, architecture: str) -> None:
    config = small_config(architecture, history_gate=True)
    assert reloaded(tmp_path, build_model(config), config, seed=14).history_gate
    message = 8 * (1 if architecture == "histkpm" else 2)  # hidden 8; histkpm's message is one GRU's
    assert (count_flops_per_sample(config, 12, 15) - count_flops_per_sample(small_config(architecture), 12, 15)
            == 2 * 12 * (message * 8 + 8))  # gate_hidden_size 8


def test_the_context_gate_adds_a_set_networks_term_that_reads_every_neighbour() -> None:
    """``context_gate_steps``: the gate's value is the pairwise term plus the context term, which
    reads the last ``steps`` steps only, and whose value for one neighbour changes with another's."""
    generator = torch.Generator().manual_seed(9)
    torch.manual_seed(9)
    model = build_model(small_config("mgpi", context_steps=2))
    observation = random_observation(generator, (6,), 4, 5, 6, real_probability=1.0)
    _, gate_logits = model(observation, with_gate_logits=True)
    pair = model.gate[:-1](torch.cat([observation.rel_gaze[..., -1, :], observation.rel_pos[..., -1, :]], -1))[..., 0]
    context = model.context_gate(observation.rel_gaze, observation.rel_pos, observation.neighbour_actions,
                                 observation.own_actions, observation.mask > 0.5)
    torch.testing.assert_close(gate_logits, pair + context)
    # steps before the last two are not read
    older = observation._replace(rel_pos=torch.cat([observation.rel_pos[..., :3, :] + 5.0,
                                                    observation.rel_pos[..., 3:, :]], dim=-2))
    torch.testing.assert_close(model(older, with_gate_logits=True)[1], gate_logits)
    # moving neighbour 3 changes neighbour 0's term: context beyond the pair
    moved = observation.rel_pos.clone()
    moved[:, 3] += 1.0
    moved_context = model.context_gate(observation.rel_gaze, moved, observation.neighbour_actions,
                                       observation.own_actions, observation.mask > 0.5)
    assert not torch.allclose(moved_context[:, 0], context[:, 0])
    # zero its last layer and the network is the paper's again
    plain = build_model(small_config("mgpi"))
    plain.load_state_dict({k: v for k, v in model.state_dict().items() if not k.startswith("context_gate")})
    torch.nn.init.zeros_(model.context_gate.out[-1].weight)
    torch.nn.init.zeros_(model.context_gate.out[-1].bias)
    torch.testing.assert_close(model(observation), plain(observation))


def test_the_context_gate_needs_its_steps_a_gate_and_is_kept_by_checkpoints(tmp_path: Path) -> None:
    config = small_config("nso", context_steps=4)
    model = build_model(config)
    with pytest.raises(ValueError, match="reads the last 4 steps.*H=3: observe with H >= 4"):
        model(random_observation(torch.Generator().manual_seed(1), (2,), 3, 3, 6))
    with pytest.raises(ValueError, match="context_gate_steps needs a KPM-gated architecture"):
        small_config("eqpool", context_steps=4)
    with pytest.raises(ValueError, match="context_gate_steps must be an int >= 0"):
        small_config("mgpi", context_steps=-1)
    assert reloaded(tmp_path, model, config, seed=15).context_gate_steps == 4
    extra = count_flops_per_sample(config, 12, 15) - count_flops_per_sample(small_config("nso"), 12, 15)
    # by hand, 16 inputs (4 steps x gaze and position), width 64, 12 slots: the embedding 16 x 64 + 64 x 64, the
    # attention's projections 4 x 64 x 64, its scores and values 2 x 12 x 64, the output 2 x 64 x 64 + 64
    per_slot = 16 * 64 + 64 * 64 + 4 * 64 * 64 + 2 * 12 * 64 + 2 * 64 * 64 + 64
    assert extra == 2 * 12 * per_slot == 2 * model.context_gate.multiply_adds(12)


@pytest.mark.parametrize("architecture,history_gate,context_steps",
                         [("mgpi", False, 0), ("mgpi", False, 3), ("histkpm", True, 2), ("nso", True, 0)])
def test_gate_logits_alone_are_forwards(architecture: str, history_gate: bool, context_steps: int) -> None:
    torch.manual_seed(10)
    model = build_model(small_config(architecture, history_gate=history_gate, context_steps=context_steps))
    observation = random_observation(torch.Generator().manual_seed(10), (3, 4), 5, 4, 6)
    expected = model(observation, with_gate_logits=True)[1]
    assert expected.shape == (3, 4, 5)
    torch.testing.assert_close(model.gate_logits(observation), expected, rtol=0, atol=0)
    with pytest.raises(NoKPMGateError):
        build_model(small_config("eqpool")).gate_logits(observation)


@pytest.mark.parametrize("reads_actions", [False, True])
def test_the_context_gate_reads_the_actions_only_when_asked(tmp_path: Path, reads_actions: bool) -> None:
    torch.manual_seed(11)
    config = dataclasses.replace(small_config("mgpi", context_steps=3), context_gate_actions=reads_actions)
    model = build_model(config)
    observation = random_observation(torch.Generator().manual_seed(11), (6,), 4, 5, 6, real_probability=1.0)
    _, logits = model(observation, with_gate_logits=True)
    other = observation._replace(neighbour_actions=observation.neighbour_actions.roll(1, dims=-1),
                                 own_actions=observation.own_actions.roll(1, dims=-1))
    pair = model.gate[:-1](torch.cat([observation.rel_gaze[..., -1, :], observation.rel_pos[..., -1, :]], -1))[..., 0]
    changed = model(other, with_gate_logits=True)[1]
    assert torch.allclose(changed, logits) != reads_actions
    torch.testing.assert_close(changed - pair, model.context_gate(other.rel_gaze, other.rel_pos, other.neighbour_actions,
                                                                  other.own_actions, other.mask > 0.5))
    assert reloaded(tmp_path, model, config, seed=16).context_gate_actions == reads_actions
    with pytest.raises(ValueError, match="context_gate_actions needs a context gate"):
        dataclasses.replace(small_config("mgpi"), context_gate_actions=True)
