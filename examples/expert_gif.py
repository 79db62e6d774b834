"""The scripted expert drives a party; the episode is written to a GIF.

    python examples/expert_gif.py --scenario dynamic --steps 120 --out outputs/expert.gif

Uses the env's own contract: ``infos[agent]["expert_action"]`` is the expert's
choice for the coming step, so stepping with it runs the expert.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from social_party_env import social_party_v0
from social_party_env.rendering import save_video
from social_party_env.scoring import positive_int
from social_party_env.video import check_video_path


def _video_path(text: str) -> Path:
    try:
        return check_video_path(text)  # before the rendering, not after it
    except (ValueError, ModuleNotFoundError) as error:
        raise argparse.ArgumentTypeError(str(error)) from None


def main(argv: list[str] | None = None) -> Path:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scenario", default="dynamic", choices=["static", "dynamic"])
    parser.add_argument("--layouts", default="procedural", help="layout source (name or folder)")
    parser.add_argument("--steps", type=positive_int, default=120, help="steps to record")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=_video_path, default=Path("outputs/expert.gif"), help=".gif or .mp4")
    args = parser.parse_args(argv)

    env = social_party_v0.parallel_env(
        scenario=args.scenario, layouts=args.layouts, max_cycles=args.steps, render_mode="rgb_array"
    )
    observations, infos = env.reset(seed=args.seed)
    frames = [env.render()]
    while env.agents:
        observations, rewards, terminations, truncations, infos = env.step(
            {agent: infos[agent]["expert_action"] for agent in env.agents}
        )
        frames.append(env.render())
    args.out.parent.mkdir(parents=True, exist_ok=True)
    path = save_video(frames, args.out, fps=env.metadata["render_fps"])
    print(f"wrote {len(frames)} frames to {path}")
    env.close()
    return path


if __name__ == "__main__":
    try:
        main()
    except (ValueError, TypeError, OSError) as error:  # a bad --layouts: one line, not a traceback
        raise SystemExit(f"error: {error}") from None
