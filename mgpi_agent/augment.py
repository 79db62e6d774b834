"""Training as the authors trained: class-balanced loss weights, mirrored scenes, input noise.

The authors' ``train.py`` / ``train_model.py`` (github ``navysanghvi/MGpi``) train with

- **class weights** ``sklearn.utils.compute_class_weight("balanced")`` of the training
  targets, ``n_samples / (n_classes * count)`` (:func:`balanced_class_weights`);
- **mirror augmentation**: every training sample is added a second time reflected, its
  neighbours' relative positions and gazes mirrored (:func:`mirrored`; in this project's
  frame the observer looks along +x, so the reflection negates y);
- **input noise** added once to the recorded data before windows are cut: positions
  ``N(0, 1)`` in the data set's units (about 0.01 m at 100 units per metre) and gazes
  ``N(0, 0.1)``, renormalised (:func:`with_input_noise`).

All three are options of :class:`~mgpi_agent.train.TrainConfig`, on under its paper preset.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import torch

from mgpi_agent.demonstrations import DemoSet
from social_party_env.core.observation import Observation


def balanced_class_weights(targets: np.ndarray, n_actions: int) -> np.ndarray:
    """``(A,)`` float32 ``n_samples / (n_present_classes * count)``; 1 for absent classes."""
    counts = np.bincount(np.asarray(targets, dtype=np.int64).reshape(-1), minlength=n_actions).astype(np.float64)
    present = counts > 0
    weights = np.ones(n_actions)
    weights[present] = counts.sum() / (present.sum() * counts[present])
    return weights.astype(np.float32)


def training_targets(demo_set: DemoSet) -> np.ndarray:
    """Every demonstrated next action of ``demo_set`` (the samples' targets)."""
    return np.concatenate([e.labels.reshape(-1) for e in demo_set.episodes])


def mirrored(observation: Observation) -> Observation:
    """The same observation of the scene reflected across the observer's line of sight."""
    flip = torch.tensor([1.0, -1.0], dtype=observation.rel_pos.dtype, device=observation.rel_pos.device)
    return observation._replace(rel_pos=observation.rel_pos * flip, rel_gaze=observation.rel_gaze * flip)


def with_input_noise(demo_set: DemoSet, position_noise_m: float, gaze_noise: float, seed: int) -> DemoSet:
    """``demo_set`` with Gaussian noise added once to every position (sd in metres) and
    every gaze vector (then renormalised), from a generator seeded by ``seed``."""
    if position_noise_m == 0 and gaze_noise == 0:
        return demo_set
    rng = np.random.default_rng([seed, 0x6E6F697365])  # "noise": a stream of its own
    episodes = []
    for episode in demo_set.episodes:
        positions = episode.positions + position_noise_m * rng.standard_normal(episode.positions.shape)
        gazes = episode.gazes + gaze_noise * rng.standard_normal(episode.gazes.shape)
        gazes /= np.maximum(np.linalg.norm(gazes, axis=-1, keepdims=True), 1e-9)
        episodes.append(dataclasses.replace(
            episode, positions=positions.astype(np.float32), gazes=gazes.astype(np.float32)
        ))
    return dataclasses.replace(demo_set, episodes=tuple(episodes))
