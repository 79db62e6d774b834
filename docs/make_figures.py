"""Regenerate the documentation's figures: ``python docs/make_figures.py``.

Writes ``docs/figures/party_frame.png``: one ``rgb_array`` frame of the static scenario
(procedural layout, ``reset(seed=3)``), after 23 steps of the scripted expert.
"""

from __future__ import annotations

from pathlib import Path

FIGURES = Path(__file__).resolve().parent / "figures"


def party_frame(path: Path, seed: int = 3, steps: int = 23) -> Path:
    import imageio.v3 as iio

    from social_party_env import social_party_v0

    env = social_party_v0.parallel_env(scenario="static", render_mode="rgb_array")
    _, infos = env.reset(seed=seed)
    for _ in range(steps):
        _, _, _, _, infos = env.step({a: infos[a]["expert_action"] for a in env.agents})
    frame = env.render()
    env.close()
    path.parent.mkdir(parents=True, exist_ok=True)
    iio.imwrite(path, frame, optimize=True)
    return path


def main() -> None:
    path = party_frame(FIGURES / "party_frame.png")
    print(f"wrote {path} ({path.stat().st_size // 1024} KB)")


if __name__ == "__main__":
    main()
