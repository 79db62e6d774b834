"""The snippets of docs/integrations.md: each is a file of examples/integrations/, shown verbatim
in the docs and run here where its library is installed (skipped with the install command if not).
"""

from __future__ import annotations

import os
import runpy
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

from social_party_env import social_party_v0

REPO = Path(__file__).resolve().parents[1]
SNIPPETS = REPO / "examples" / "integrations"
DOCS = (REPO / "docs" / "integrations.md").read_text()


@pytest.mark.parametrize("name", sorted(p.name for p in SNIPPETS.glob("*.py")))
def test_snippet_is_in_the_docs_verbatim(name: str) -> None:
    code = (SNIPPETS / name).read_text().strip()
    body = code.split('"""', 2)[-1].strip()  # the docs show the code below the docstring
    assert body in DOCS, f"docs/integrations.md does not show examples/integrations/{name} as it is"


def _run_as_script(name: str) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        runpy.run_path(str(SNIPPETS / name), run_name="__main__")


def test_tianshou_snippet(capsys: pytest.CaptureFixture[str]) -> None:
    pytest.importorskip("tianshou", reason="Tianshou is not installed (pip install -e '.[tianshou]')")
    _run_as_script("tianshou_dqn.py")
    assert "agent turns in the buffer" in capsys.readouterr().out


def test_sb3_adapter_snippet(capsys: pytest.CaptureFixture[str]) -> None:
    pytest.importorskip("stable_baselines3", reason="SB3 is not installed (pip install -e '.[sb3]')")
    _run_as_script("sb3_vec_env.py")
    out = capsys.readouterr().out
    assert "[6, 6]" in out and "per present agent-step" in out


def test_torchrl_adapter_snippet(capsys: pytest.CaptureFixture[str]) -> None:
    pytest.importorskip("torchrl", reason="TorchRL is not installed (pip install -e '.[torchrl]')")
    _run_as_script("torchrl_vector_env.py")
    out = capsys.readouterr().out
    assert "torch.Size([4, 60, 14, 1902])" in out and "4 episode ends" in out


def test_sb3_snippet(capsys: pytest.CaptureFixture[str]) -> None:
    pytest.importorskip("stable_baselines3", reason="SB3 is not installed (pip install -e '.[sb3]')")
    pytest.importorskip("supersuit", reason="SuperSuit is not installed (pip install -e '.[sb3]')")
    _run_as_script("sb3_present_slots.py")
    out = capsys.readouterr().out
    assert "[6, 6]" in out and "per present agent-step" in out


def test_torchrl_parallel_env_snippet() -> None:
    """Run as a script: ``ParallelEnv``'s workers re-import it (the ``__main__`` guard matters)."""
    pytest.importorskip("torchrl", reason="TorchRL is not installed (pip install -e '.[torchrl]')")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")])}
    result = subprocess.run(
        [sys.executable, "-W", "ignore", str(SNIPPETS / "torchrl_parallel_env.py")],
        capture_output=True, text=True, env=env, check=False, timeout=600,
    )
    assert result.returncode == 0, result.stderr[-2000:]
    assert "torch.Size([2, 10, 14, 1902])" in result.stdout


def test_sb3_seed_get_attr_and_present_scores() -> None:
    pytest.importorskip("stable_baselines3")
    pytest.importorskip("supersuit")
    from social_party_env.sb3_tools import evaluate_present, supersuit_vec_env

    vec = supersuit_vec_env(social_party_v0.parallel_env(max_cycles=20, pad_agents=True), n_copies=2)
    assert vec.get_attr("n_actions") == [6] * vec.num_envs
    vec.env_method("close", indices=[0])

    class RandomModel:
        def __init__(self, seed: int) -> None:
            self.rng = np.random.default_rng(seed)

        def predict(self, observations, deterministic=True):
            return self.rng.integers(6, size=len(observations)), None

    first = evaluate_present(RandomModel(0), vec, n_eval_episodes=30, seed=7)
    again = evaluate_present(RandomModel(0), vec, n_eval_episodes=30, seed=7)
    assert first == again  # seeded: the score repeats
    per_step = first[0] / 20
    assert 0.1 < per_step < 0.25  # a random policy's expert reward, padding left out
    with pytest.raises(TypeError, match="pad_agents=True"):
        supersuit_vec_env(social_party_v0.parallel_env())


def test_black_death_never_empties_agents() -> None:
    """What docs/integrations.md says of SuperSuit's black_death_v3 on this truncating env."""
    ss = pytest.importorskip("supersuit")
    env = ss.black_death_v3(social_party_v0.parallel_env(max_cycles=3, pad_agents=True))
    env.reset(seed=0)
    for _ in range(3):
        _, _, _, truncations, _ = env.step({a: 0 for a in env.agents})
    # the episode is over, but black_death_v3 reports it only when terminated AND truncated
    assert not any(truncations.values()) and env.agents and not env.unwrapped.agents
    with pytest.raises(RuntimeError, match="call reset"):
        env.step({a: 0 for a in env.agents})  # step max_cycles + 1
