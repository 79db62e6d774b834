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
