"""The library examples run end to end with ``--tiny``, so that an API change shows up in CI."""

from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path
from types import ModuleType

import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _load(name: str) -> ModuleType:
    spec = importlib.util.spec_from_file_location(f"example_{name}", EXAMPLES / f"{name}.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


def _check(results: dict[str, float], out: Path, png: str, key: str = "ppo") -> None:
    assert (out / png).is_file() and (out / png).stat().st_size > 0
    for name in ("random", "expert", key):
        assert 0.0 <= results[name] <= 1.0 and math.isfinite(results[name])
    assert results["expert"] > results["random"]


def test_sb3_ppo_tiny(tmp_path: Path) -> None:
    pytest.importorskip("stable_baselines3", reason="Stable-Baselines3 is not installed (pip install -e '.[sb3]')")
    from social_party_env.sb3_vec_env import PartySlotsVecEnv

    module = _load("sb3_ppo")
    assert isinstance(module.make_vec_env("static", 1, 2, 5), PartySlotsVecEnv)  # the adapter, no SuperSuit
    results = module.main(["--tiny", "--out", str(tmp_path)])
    _check(results, tmp_path, "sb3_ppo_reward.png")


def test_torchrl_ppo_tiny(tmp_path: Path) -> None:
    pytest.importorskip("torchrl", reason="TorchRL is not installed (pip install -e '.[torchrl]')")
    pytest.importorskip("tensordict", reason="tensordict is not installed (pip install -e '.[torchrl]')")
    from social_party_env.torchrl_env import SocialPartyTorchRLEnv

    module = _load("torchrl_ppo")
    assert isinstance(module.make_torchrl_env("static", 2, 2, 5, seed=0), SocialPartyTorchRLEnv)
    results = module.main(["--tiny", "--out", str(tmp_path)])
    _check(results, tmp_path, "torchrl_ppo_reward.png")


def test_torchrl_advantage_is_standardised_over_present_slots_only() -> None:
    torch = pytest.importorskip("torch")
    pytest.importorskip("tensordict", reason="tensordict is not installed (pip install -e '.[torchrl]')")
    from tensordict import TensorDict

    mask = torch.tensor([[True, True, False], [True, False, False]])
    advantage = torch.tensor([[1.0, 2.0, 100.0], [3.0, -50.0, 7.0]]).unsqueeze(-1)
    batch = TensorDict({"advantage": advantage, ("agents", "mask"): mask}, batch_size=[2])
    _load("torchrl_ppo").masked_advantage(batch)
    result = batch["advantage"].squeeze(-1)
    assert torch.equal(result[~mask], torch.zeros(3))  # empty slots: no advantage at all
    expected = torch.tensor([1.0, 2.0, 3.0])
    torch.testing.assert_close(result[mask], (expected - expected.mean()) / expected.std())


def test_evaluate_random_and_expert() -> None:
    """The examples' evaluation alone: the expert beats random on the same seeds; their
    counts refuse what is no integer >= 1."""
    import argparse

    from social_party_env.scoring import (
        expert_policy,
        mean_expert_reward,
        positive_int,
        random_policy,
    )

    kwargs = {"scenario": "dynamic", "seeds": [0, 1], "history": 2, "max_cycles": 30}
    random = mean_expert_reward(random_policy(7, 0), **kwargs)
    expert = mean_expert_reward(expert_policy, **kwargs)
    assert expert > 0.8 > 0.4 > random
    assert positive_int("3") == 3
    for bad in ("0", "-2", "two", "1.5"):
        with pytest.raises(argparse.ArgumentTypeError, match="expected an integer >= 1"):
            positive_int(bad)
