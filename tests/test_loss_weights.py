"""The training loss's weights: decision-point weights of the state, class weights of the label."""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F

from mgpi_agent.data import Batch
from mgpi_agent.train import TrainConfig, _decision_weights, _objective, _summed_objective
from social_party_env.core.observation import Observation

A, H, J = 3, 2, 1


class FixedLogits(torch.nn.Module):
    """A model whose logits are given: the objective alone is under test."""

    def __init__(self, logits: torch.Tensor) -> None:
        super().__init__()
        self.logits = torch.nn.Parameter(logits.clone())

    def forward(self, observation: Observation, neighbour_index: torch.Tensor | None = None) -> torch.Tensor:
        return self.logits


def batch_of(current_actions: list[int], expert_probs: list[list[float]], targets: list[int]) -> Batch:
    """Samples whose own last action is ``current_actions``; the other fields are irrelevant zeros."""
    S = len(current_actions)
    own = torch.zeros(S, H, A)
    own[torch.arange(S), -1, torch.tensor(current_actions)] = 1.0
    observation = Observation(rel_gaze=torch.zeros(S, J, H, 2), rel_pos=torch.zeros(S, J, H, 2),
                              neighbour_actions=torch.zeros(S, J, H, A), own_actions=own, mask=torch.ones(S, J))
    return Batch(observation, torch.tensor(targets), torch.tensor(expert_probs), torch.arange(S))


BATCH = batch_of(current_actions=[0, 0, 1, 2],
                 expert_probs=[[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.3, 0.5, 0.2], [0.1, 0.1, 0.8]],
                 targets=[0, 1, 1, 2])
LOGITS = torch.tensor([[2.0, 0.0, -1.0], [0.5, 0.2, 0.1], [0.0, 1.0, 0.0], [-1.0, 0.0, 3.0]])


def test_a_state_weighs_by_how_surely_the_expert_leaves_the_current_action() -> None:
    weights = _decision_weights(BATCH, TrainConfig(decision_weight=10.0))
    # keeps for sure: 1; leaves for sure: 1 + 10; keeps with 0.5: 1 + 5; keeps with 0.8: 1 + 2
    assert torch.allclose(weights, torch.tensor([1.0, 11.0, 6.0, 3.0]))
    assert _decision_weights(BATCH, TrainConfig()) is None  # off by default


@pytest.mark.parametrize("soft_labels", [False, True])
@pytest.mark.parametrize("class_weighted", [False, True])
def test_the_weighted_loss_is_the_weighted_mean_and_its_ddp_sum_agrees(soft_labels: bool,
                                                                      class_weighted: bool) -> None:
    config = TrainConfig(decision_weight=10.0, soft_labels=soft_labels)
    class_weights = torch.tensor([0.5, 2.0, 1.0]) if class_weighted else None
    label = BATCH.expert_probs if soft_labels else BATCH.target
    per_sample = F.cross_entropy(LOGITS, label, weight=class_weights, reduction="none")
    weights = torch.tensor([1.0, 11.0, 6.0, 3.0])
    norm = weights * (class_weights[BATCH.target] if class_weighted and not soft_labels else 1.0)
    expected = (per_sample * weights).sum() / norm.sum()

    _, mean = _objective(FixedLogits(LOGITS), BATCH, config, class_weights, "mean")
    assert torch.allclose(mean, expected)
    _, summed, normaliser = _summed_objective(FixedLogits(LOGITS), BATCH, config, class_weights)
    assert torch.allclose(summed / normaliser, expected)


def test_without_decision_weights_the_loss_is_plain_cross_entropy() -> None:
    _, loss = _objective(FixedLogits(LOGITS), BATCH, TrainConfig(soft_labels=True), None, "mean")
    assert torch.equal(loss, F.cross_entropy(LOGITS, BATCH.expert_probs))


def test_the_weights_keep_the_experts_distribution_the_minimiser_at_every_state() -> None:
    """A weight of the state, not of its label: minimising the weighted soft-label loss over free
    logits gives back the expert's distribution (class weights would distort it)."""
    model = FixedLogits(torch.zeros(4, A))
    optimizer = torch.optim.Adam(model.parameters(), lr=0.2)
    config = TrainConfig(decision_weight=10.0, soft_labels=True)
    for _ in range(400):
        optimizer.zero_grad()
        _objective(model, BATCH, config, None, "mean")[1].backward()
        optimizer.step()
    assert torch.allclose(torch.softmax(model.logits, -1)[2:], BATCH.expert_probs[2:], atol=2e-3)


def test_a_negative_decision_weight_is_refused() -> None:
    with pytest.raises(ValueError, match="decision_weight"):
        TrainConfig(decision_weight=-1.0)


# ------------------------------------------------------------------ the gate's supervision

def window_batch_of_pairs() -> Batch:
    """Two windows of three slots (the second has two real people), J = 2: each observer's
    neighbours, their current positions and gazes, and who is a mate, set by hand."""
    K, N = 2, 3
    rel_pos = torch.zeros(K, N, 2, H, 2)
    rel_gaze = torch.zeros(K, N, 2, H, 2)
    rel_gaze[..., 0] = 1.0
    rel_pos[..., -1, :] = torch.tensor([[[[0.8, 0.0], [2.5, 1.0]], [[0.7, 0.2], [1.5, -0.5]], [[3.0, 0.0], [1.0, 1.0]]],
                                        [[[1.2, 0.3], [9.0, 9.0]], [[0.9, -0.4], [9.0, 9.0]], [[5.0, 5.0], [5.0, 5.0]]]])
    rel_gaze[..., -1, :] = torch.tensor([[-1.0, 0.0]])
    mask = torch.tensor([[[1.0, 1.0], [1.0, 1.0], [1.0, 1.0]], [[1.0, 0.0], [1.0, 0.0], [0.0, 0.0]]])
    valid = torch.tensor([[True, True, True], [True, True, False]])
    same_group = torch.tensor([[[True, False], [True, True], [False, True]], [[True, False], [True, False], [False, False]]])
    own = torch.zeros(K, N, H, A)
    own[..., -1, 0] = 1.0
    observation = Observation(rel_gaze=rel_gaze, rel_pos=rel_pos, neighbour_actions=torch.zeros(K, N, 2, H, A),
                              own_actions=own, mask=mask)
    probs = torch.tensor([[0.7, 0.2, 0.1]]).expand(K, N, A)
    return Batch(observation, torch.zeros(K, N, dtype=torch.long), probs, torch.arange(K), valid=valid,
                 neighbour_index=torch.zeros(K, N, 2, dtype=torch.long), same_group=same_group)


def gated_model():
    from mgpi_agent.models import ModelConfig, build_model
    torch.manual_seed(0)
    return build_model(ModelConfig(architecture="mgpi", n_actions=A, hidden_size=4))


@pytest.mark.parametrize("mirror", [False, True])
def test_the_gate_supervision_adds_each_samples_mean_logistic_loss_of_its_neighbours(mirror: bool) -> None:
    """The loss is CE + W * (per real sample, the mean over its real neighbours of the logistic loss
    of z, the gate before its hard sigmoid, against "a mate"), a weighted mean like the CE's; the
    DDP sum agrees; with the mirror, the mean of both scenes' losses."""
    model, batch, W = gated_model(), window_batch_of_pairs(), 0.7
    config = TrainConfig(gate_supervision=W, soft_labels=True, mirror=mirror)

    def by_hand(observation: Observation) -> torch.Tensor:
        z = model.gate[:-1](torch.cat([observation.rel_gaze[..., -1, :], observation.rel_pos[..., -1, :]], -1))[..., 0]
        y = batch.same_group.float()
        bce = -(y * torch.log(torch.sigmoid(z)) + (1 - y) * torch.log(1 - torch.sigmoid(z)))
        real = (observation.mask > 0.5) & batch.valid[..., None]
        gate = [bce[k, n][real[k, n]].mean() for k in range(2) for n in range(3) if batch.valid[k, n]]
        logits = model(observation, neighbour_index=batch.neighbour_index)[batch.valid]
        return (F.cross_entropy(logits, batch.real_expert_probs, reduction="none") + W * torch.stack(gate)).mean()

    from mgpi_agent import augment
    expected = by_hand(batch.observation)
    if mirror:
        expected = 0.5 * (expected + by_hand(augment.mirrored(batch.observation)))
    _, loss = _objective(model, batch, config, None, "mean")
    torch.testing.assert_close(loss, expected)
    _, summed, normaliser = _summed_objective(model, batch, config, None)
    torch.testing.assert_close(summed / normaliser, expected)
    # off, the loss is the cross-entropy alone
    _, plain = _objective(model, batch, TrainConfig(soft_labels=True, mirror=mirror), None, "mean")
    assert float(plain.detach()) < float(loss.detach())


def test_the_gate_supervision_teaches_the_gate_who_is_a_mate() -> None:
    """Minimising the supervised loss over the gate alone separates the mates from the others."""
    model, batch = gated_model(), window_batch_of_pairs()
    optimizer = torch.optim.Adam(model.gate.parameters(), lr=0.05)
    for _ in range(300):
        optimizer.zero_grad()
        _objective(model, batch, TrainConfig(gate_supervision=1.0), None, "mean")[1].backward()
        optimizer.step()
    observation = batch.observation
    gate = model.kpm_gate(observation.rel_gaze[..., -1, :], observation.rel_pos[..., -1, :]).detach()
    real = (observation.mask > 0.5) & batch.valid[..., None]
    assert float(gate[real & batch.same_group].min()) > 0.9
    assert float(gate[real & ~batch.same_group].max()) < 0.1


def test_the_gate_supervision_needs_window_batches_a_gate_and_a_weight_of_at_least_zero() -> None:
    with pytest.raises(ValueError, match="needs window batches"):
        _objective(gated_model(), BATCH, TrainConfig(gate_supervision=1.0), None, "mean")
    with pytest.raises(ValueError, match="gate_supervision must be >= 0"):
        TrainConfig(gate_supervision=-0.5)
    with pytest.raises(ValueError, match="eqpool has no KPM gate"):
        TrainConfig(architecture="eqpool", gate_supervision=1.0)
    # a grid or the main job gives it to its gated architectures only
    config = TrainConfig(gate_supervision=0.3)
    assert config.for_architecture("nso").gate_supervision == 0.3
    assert config.for_architecture("sso").gate_supervision == 0.0
