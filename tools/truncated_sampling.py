"""The main job's BC and DAgger in closed loop, sampling with the unlikely actions cut off.

Truncation sampling: each guest's probabilities below ``eps`` are set to 0 (its most likely
action is always kept) and the rest renormalised, so that the small mass a softmax leaves
on actions the expert never takes (a listener starting to speak) is never drawn, while the
expert's own small probabilities (distraction 0.05, leaving a group 0.1) are above ``eps``
for ``eps`` below them. Rolled out as the main job's closed loop is (its held-out layouts,
one episode each, its env seeds, 150 steps); ``eps`` 0 is the job's own table:

    PYTHONPATH=. python tools/truncated_sampling.py JOB_FOLDER [--eps 0 0.02 0.05]

A diagnosis tool (docs/closed_loop.md, "Levers at this version's defaults"), not part of the package.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import torch

from mgpi_agent.policy import MGpiPolicy
from mgpi_agent.rollout import closed_loop


class TruncatedPolicy(MGpiPolicy):
    """:class:`MGpiPolicy` sampling from its distribution with every probability below ``eps`` cut."""

    eps = 0.0

    @torch.no_grad()
    def __call__(self, observations):
        if not observations:
            return {}
        probs = torch.softmax(self.logits(observations), dim=-1)
        keep = (probs >= self.eps) | (probs == probs.max(dim=-1, keepdim=True).values)
        chosen = torch.multinomial(torch.where(keep, probs, torch.zeros_like(probs)), 1, generator=self.generator)
        return {agent: int(a) for agent, a in zip(observations, chosen[:, 0].tolist(), strict=True)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("job", type=Path, help="folder of a finished `mgpi run`")
    parser.add_argument("--eps", type=float, nargs="+", default=[0.0, 0.02, 0.05], help="cut-offs to try")
    args = parser.parse_args()
    report = json.loads((args.job / "report.json").read_text())
    table, job = report["closed_loop"], report["config"]
    final = report["dagger"]["checkpoint"]
    print("| eps | policy | one talker | several | none | action TV | turn-length TV | reward |\n|---|---|---|---|---|---|---|---|")
    for eps in args.eps:
        policies = {}
        for name, path in (("bc", report["mgpi"]["checkpoint"]), ("dagger", final)):
            policy = TruncatedPolicy.from_checkpoint(path if Path(path).is_absolute() else args.job / path)
            policy.eps = eps
            policies[name] = policy
        result = closed_loop(policies, {"max_cycles": table["steps"], "scenario": job["train"]["scenario"]},
                             episodes=len(table["layouts"]), seeds=table["seeds"], layouts=table["layouts"])
        for name in ("bc", "dagger"):
            row = result["policies"][name]
            print(f"| {eps:g} | {name} | {row['one_talker_fraction']:.3f} | {row['several_talkers_fraction']:.3f} | "
                  f"{row['no_talker_fraction']:.3f} | {row['action_frequency_tv']:.3f} | {row['turn_length_tv']:.3f} | "
                  f"{row['mean_expert_reward']:.3f} |", flush=True)


if __name__ == "__main__":
    main()
