"""The network against a per-sample loop over its own modules, and its two forward paths.

``forward(obs)`` (every (observer, neighbour) pair encoded) and
``forward(obs, neighbour_index)`` (each person's action history encoded once and
shared, the path training and evaluation use) must give the same logits, and both
must equal the paper's formula written out one neighbour at a time.
"""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from mgpi_agent.models import ARCHITECTURES, ModelConfig, build_model  # noqa: E402
from social_party_env.core.observation import observe_with_neighbours  # noqa: E402

A = 7


def windows(J: int, seed: int = 0, N: int = 5, W: int = 2, H: int = 3):
    """Observations of ``W`` random windows with every slot observing (slot 3 absent)."""
    rng = np.random.default_rng(seed)
    positions = rng.normal(size=(W, H, N, 2)) * 1.2
    gazes = rng.normal(size=(W, H, N, 2))
    gazes /= np.linalg.norm(gazes, axis=-1, keepdims=True)
    actions = rng.integers(0, A, size=(W, H, N))
    present = np.ones((W, N), bool)
    present[:, 3] = False
    arrays = (torch.as_tensor(a) for a in (positions, gazes, actions, present))
    obs, index = observe_with_neighbours(*arrays, n_neighbours=J, n_actions=A)
    obs = type(obs)(*(field.double() for field in obs))
    return obs, index, torch.as_tensor(present)


def model_for(architecture: str, seed: int = 0):
    torch.manual_seed(seed)
    config = ModelConfig(architecture, n_actions=A, hidden_size=6, gate_hidden_size=5, policy_hidden_size=7,
                         socpool_grid=2, socpool_cell_size_m=1.0)
    return build_model(config).double().eval()


def last_state(gru, sequence):
    return gru(sequence[None])[1][0, 0]


def mlp(sequential, x):
    """``Linear -> ELU -> Linear`` written out."""
    first, _, second = sequential[0], sequential[1], sequential[2]
    hidden = first.weight @ x + first.bias
    hidden = torch.where(hidden > 0, hidden, torch.exp(hidden) - 1)
    return second.weight @ hidden + second.bias


def reference_logits(model, obs, w: int, m: int):
    """The logits of observer ``m`` of window ``w``, one neighbour at a time."""
    config = model.config
    features = []
    if model.pooling is not None:
        real = [j for j in range(obs.mask.shape[-1]) if obs.mask[w, m, j] > 0.5]
        messages, weights, cells = [], [], []
        for j in real:
            nonverbal = torch.cat([obs.rel_gaze[w, m, j], obs.rel_pos[w, m, j]], dim=-1)
            messages.append(torch.cat([
                last_state(model.nonverbal_encoder, nonverbal),
                last_state(model.conversational_encoder, obs.neighbour_actions[w, m, j]),
            ]))
            if model.pooling == "kpm":
                now = torch.cat([obs.rel_gaze[w, m, j, -1], obs.rel_pos[w, m, j, -1]])
                weights.append(torch.clamp(mlp(model.gate, now)[0] / 6 + 0.5, 0, 1))  # hard sigmoid
            else:
                weights.append(torch.tensor(1.0, dtype=torch.float64))
            x, y = (float(v) for v in obs.rel_pos[w, m, j, -1])
            G, c = config.socpool_grid, config.socpool_cell_size_m
            i, k = int(np.floor(x / c + G / 2)), int(np.floor(y / c + G / 2))
            cells.append(i * G + k if 0 <= i < G and 0 <= k < G else None)
        size = 2 * config.hidden_size
        if model.pooling == "grid":
            pooled = []
            for cell in range(config.socpool_grid**2):
                inside = [msg for msg, at in zip(messages, cells) if at == cell]
                pooled.append(sum(inside) / len(inside) if inside else torch.zeros(size, dtype=torch.float64))
            features.append(torch.cat(pooled))
        else:
            total = sum((wt * msg for wt, msg in zip(weights, messages)), torch.zeros(size, dtype=torch.float64))
            features.append(total / max(len(real), 1))
    if model.self_encoder is not None:
        features.append(last_state(model.self_encoder, obs.own_actions[w, m]))
    return mlp(model.policy, torch.cat(features))


@pytest.mark.parametrize("architecture", sorted(ARCHITECTURES))
@pytest.mark.parametrize("J", [2, 6])
def test_both_forward_paths_equal_the_loop_reference(architecture: str, J: int) -> None:
    model = model_for(architecture)
    obs, index, present = windows(J)
    with torch.no_grad():
        plain = model(obs)
        shared = model(obs, neighbour_index=index)
        for w in range(present.shape[0]):
            for m in np.flatnonzero(present[w].numpy()):
                want = reference_logits(model, obs, w, int(m))
                torch.testing.assert_close(plain[w, m], want, atol=1e-10, rtol=1e-10)
                torch.testing.assert_close(shared[w, m], want, atol=1e-10, rtol=1e-10)


def test_shared_path_reads_the_neighbours_histories_not_the_observers() -> None:
    """Swapping two people's action histories changes the shared-path output like the plain one."""
    model = model_for("mgpi")
    obs, index, _ = windows(3)
    own = obs.own_actions.clone()
    own[:, [0, 1]] = own[:, [1, 0]]
    swapped = type(obs)(obs.rel_gaze, obs.rel_pos, obs.neighbour_actions, own, obs.mask)
    with torch.no_grad():
        before = model(obs, neighbour_index=index)
        after = model(swapped, neighbour_index=index)
    # person 2 neither is 0 nor 1, but has both as neighbours: its C messages come from their slots
    assert not torch.allclose(before[:, 2], after[:, 2])


def test_shared_path_refuses_sample_batches() -> None:
    model = model_for("mgpi")
    obs, index, _ = windows(3)
    flat = type(obs)(*(field.reshape(-1, *field.shape[2:]) for field in obs))
    with pytest.raises(ValueError, match="neighbour_index needs window batches"):
        model(flat, neighbour_index=index)


def test_kpm_gate_is_the_written_out_formula() -> None:
    model = model_for("nso")
    rel_gaze = torch.tensor([[1.0, 0.0], [-0.6, 0.8]], dtype=torch.float64)
    rel_pos = torch.tensor([[0.5, -1.0], [3.0, 2.0]], dtype=torch.float64)
    got = model.kpm_gate(rel_gaze, rel_pos)
    for row in range(2):
        x = torch.cat([rel_gaze[row], rel_pos[row]])
        torch.testing.assert_close(got[row], torch.clamp(mlp(model.gate, x)[0] / 6 + 0.5, 0, 1))
