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
            if model.joint_encoder is not None:  # histkpm: one GRU over [gaze, position, actions]
                joint = torch.cat([nonverbal, obs.neighbour_actions[w, m, j]], dim=-1)
                messages.append(last_state(model.joint_encoder, joint))
            else:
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
        size = config.hidden_size * (1 if model.joint_encoder is not None else 2)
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


def test_shared_path_refuses_windows_that_do_not_match() -> None:
    model = model_for("mgpi")
    obs, index, _ = windows(3)
    with pytest.raises(ValueError, match=r"^neighbour_index needs window batches: own_actions \(W, N, H, A\) and "):
        model(obs, neighbour_index=index[:1])  # 4-D observations, but the index of one window of two


def test_social_pooling_averages_per_cell_and_drops_the_off_grid() -> None:
    """Hand-placed neighbours (2 x 2 grid of 1 m cells): two share cell (0, 0), one is in
    cell (1, 1), one is 5 m away (off the grid), one slot is padding."""
    model = model_for("socpool")
    H = 2
    rel_pos = torch.zeros(1, 5, H, 2, dtype=torch.float64)
    rel_pos[0, :, -1] = torch.tensor([[-0.5, -0.5], [-0.2, -0.9], [0.5, 0.5], [5.0, 0.0], [0.0, 0.0]])
    rel_pos[0, :, 0] = torch.tensor([[0.3, 0.1], [-0.4, 0.2], [1.0, 0.0], [2.0, 2.0], [0.0, 0.0]])
    rel_gaze = torch.zeros_like(rel_pos)
    rel_gaze[..., 0] = 1.0
    rel_gaze[0, 1, :, :] = torch.tensor([0.0, 1.0], dtype=torch.float64)
    neighbour_actions = torch.nn.functional.one_hot(torch.tensor([[[1, 2], [3, 0], [4, 4], [5, 6], [0, 0]]]), A).double()
    own_actions = torch.nn.functional.one_hot(torch.tensor([[2, 3]]), A).double()
    mask = torch.tensor([[1.0, 1.0, 1.0, 1.0, 0.0]], dtype=torch.float64)
    obs = type(windows(1)[0])(rel_gaze, rel_pos, neighbour_actions, own_actions, mask)
    with torch.no_grad():
        torch.testing.assert_close(model(obs)[0], reference_logits(model, obs_with_window(obs), 0, 0))


def obs_with_window(obs):
    """Sample observations ``(B, ...)`` as one window ``(1, B, ...)`` for :func:`reference_logits`."""
    return type(obs)(*(field[None] for field in obs))


def test_flop_count_by_hand() -> None:
    from mgpi_agent.models import count_flops_per_sample

    # h = 2, A = 3, H = 4: GRU(I) = H * 3h * (I + h) = 24 (I + 2): GRU(4) = 144, GRU(3) = 120;
    # J = 2: Social-STM 2 * (144 + 120) = 528; gate 2 * (4 * 5 + 5) = 50; Self-STM 120;
    # policy P_in * 7 + 7 * 3 with P_in = 2h (+ h with a Self-STM), or 3^2 * 2h (+ h) for socpool
    multiply_adds = {
        "mgpi": 528 + 50 + 120 + 6 * 7 + 21,
        "nso": 528 + 50 + 4 * 7 + 21,
        "sso": 120 + 2 * 7 + 21,
        "eqpool": 528 + 120 + 6 * 7 + 21,
        "socpool": 528 + 120 + 38 * 7 + 21,
        # one joint GRU(4 + 3) = 24 * 9 = 216 per neighbour; P_in = h + h
        "histkpm": 2 * 216 + 50 + 120 + 4 * 7 + 21,
    }
    for architecture, count in multiply_adds.items():
        config = ModelConfig(architecture, n_actions=3, hidden_size=2, gate_hidden_size=5, policy_hidden_size=7,
                             socpool_grid=3)
        assert count_flops_per_sample(config, n_neighbours=2, history=4) == 2 * count, architecture


@pytest.mark.parametrize("architecture", sorted(ARCHITECTURES))
def test_a_single_neighbour_alone_in_the_batch(architecture: str) -> None:
    """One observer with one real neighbour (the batch's only neighbour row): the mean over
    real neighbours divides by 1, and that one row is encoded."""
    model = model_for(architecture)
    rng = np.random.default_rng(3)
    positions = torch.as_tensor(rng.normal(size=(1, 3, 2, 2)))
    gazes = torch.nn.functional.normalize(torch.as_tensor(rng.normal(size=(1, 3, 2, 2))), dim=-1)
    actions = torch.as_tensor(rng.integers(0, A, size=(1, 3, 2)))
    obs = observe_with_neighbours(positions, gazes, actions, torch.ones(1, 2, dtype=torch.bool),
                                  n_neighbours=3, n_actions=A, observers=torch.tensor([[0]]))[0]
    obs = type(obs)(*(field.double() for field in obs))
    assert obs.mask.sum() == 1
    with torch.no_grad():
        torch.testing.assert_close(model(obs)[0, 0], reference_logits(model, obs, 0, 0), atol=1e-10, rtol=1e-10)


def test_unused_modules_are_none_and_the_gate_error_names_the_gated() -> None:
    sso = model_for("sso")
    assert sso.nonverbal_encoder is None and sso.conversational_encoder is None and sso.gate is None
    assert sso.joint_encoder is None and model_for("mgpi").joint_encoder is None
    histkpm = model_for("histkpm")
    assert histkpm.nonverbal_encoder is None and histkpm.conversational_encoder is None
    assert model_for("nso").self_encoder is None
    with pytest.raises(Exception, match=r"^architecture 'sso' has no KPM gate; only \['histkpm', 'mgpi', 'nso'\] have one$"):
        sso.kpm_gate(torch.zeros(1, 2), torch.zeros(1, 2))
