"""Action shares and run lengths: the authors' simulator against this env's rule sets.

Runs the authors' public simulator (github ``navysanghvi/MGpi``: ``sim_interact.py`` for
the static scenario, ``sim_interact_dyn.py`` for the dynamic one) and this env under
``rules="paper"`` and ``rules="attentive"`` on the same procedural layouts, and prints,
for each, the share of every action over all agent-steps and the mean length of a run
of one action (steps). The authors' code is NOT part of this repository: pass a
checkout of it (or its bare git directory) with ``--authors``. It is Python 2 code; it
is loaded at run time with the few mechanical Python 3 / NumPy 2 renames it needs
(``cPickle``, ``np.int``, ``np.Inf``, mixed tabs, float indices), which change none of
its rules. Layouts are converted to the authors' units at ``--units-per-metre``
(default 100, as in ``docs/fidelity.md``).

    git clone https://github.com/navysanghvi/MGpi /tmp/MGpi
    python benchmarks/compare_rules.py --authors /tmp/MGpi --scenario static --layouts 40 --steps 600
    python benchmarks/compare_rules.py --authors /tmp/MGpi --scenario dynamic --layouts 40 --steps 600

Without ``--authors`` only this env's rule sets are measured.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import re
import subprocess
import sys
import types
from pathlib import Path

import numpy as np

from social_party_env.core import expert
from social_party_env.core import world as world_rules
from social_party_env.core.actions import SCENARIO_ACTIONS
from social_party_env.core.params import WorldParams
from social_party_env.layouts import make_layout_source

_AUTHOR_FILES = {"static": "sim_interact.py", "dynamic": "sim_interact_dyn.py"}


def _author_source(authors: Path, scenario: str) -> str:
    name = _AUTHOR_FILES[scenario]
    if (authors / name).is_file():
        return (authors / name).read_text()
    git_dir = authors if (authors / "HEAD").is_file() else authors / ".git"
    return subprocess.run(
        ["git", "--git-dir", str(git_dir), "show", f"HEAD:{name}"],
        check=True, capture_output=True, text=True,
    ).stdout


def _python3(source: str) -> str:
    """Mechanical renames only: Python 2 / NumPy 1 spellings that Python 3 / NumPy 2 refuse."""
    source = source.expandtabs(8).replace("import cPickle", "import pickle as cPickle")
    source = re.sub(r"\bnp\.int\(", "int(", source).replace("np.Inf", "np.inf")
    # the dynamic file indexes arrays with a float-valued agent index stored in a float array
    source = source.replace("self.now['spk'][self.now['new'][i]]", "self.now['spk'][int(self.now['new'][i])]")
    source = source.replace("self.now['res'][self.now['new'][i]]", "self.now['res'][int(self.now['new'][i])]")
    return source


def load_authors(authors: Path, scenario: str) -> types.ModuleType:
    import matplotlib

    matplotlib.use("Agg")
    module = types.ModuleType(f"authors_{scenario}")
    exec(compile(_python3(_author_source(authors, scenario)), _AUTHOR_FILES[scenario], "exec"), module.__dict__)
    return module


def authors_actions(module: types.ModuleType, layout, steps: int, seed: int, units: float) -> np.ndarray:
    """``(T + 1, n)`` action indices of the authors' simulator on ``layout``."""
    np.random.seed(seed)  # the authors' code draws from NumPy's global generator
    gaze = np.stack([np.cos(layout.orientations), np.sin(layout.orientations)], axis=1)
    with contextlib.redirect_stdout(io.StringIO()):
        sim = module.GroupInteract(
            start_pos=layout.positions * units, start_gaze=gaze, gID=layout.group_ids.astype(float)
        )
        sim.run_all(epi_len=steps)
    # sim.mode is (n, n_modes, T + 1): the static code stores people group by group, the
    # dynamic code in input order; the statistics below do not depend on the order
    return np.asarray(sim.mode)[: layout.n_agents].argmax(axis=1).T


def env_actions(layout, params: WorldParams, steps: int, seed: int) -> np.ndarray:
    """``(T + 1, n)`` action indices of this env's expert on ``layout``."""
    rng = np.random.default_rng(seed)
    world = world_rules.initial(layout, params, rng)
    people = world.n_people
    log = [world.actions[:people].copy()]
    for _ in range(steps):
        world = world_rules.transition(world, expert.Expert().act(world, params, rng), params, rng)
        log.append(world.actions[:people].copy())
    return np.stack(log)


def shares_and_runs(episodes: list[np.ndarray], n_actions: int) -> tuple[np.ndarray, np.ndarray]:
    """Share of each action over all agent-steps after reset; mean run length per action."""
    counts = np.zeros(n_actions)
    run_total, run_count = np.zeros(n_actions), np.zeros(n_actions)
    for actions in episodes:
        steps = actions[1:]
        counts += np.bincount(steps.reshape(-1), minlength=n_actions)
        for column in steps.T:
            change = np.flatnonzero(np.diff(column)) + 1
            starts = np.concatenate([[0], change])
            lengths = np.diff(np.concatenate([starts, [column.size]]))
            np.add.at(run_total, column[starts], lengths)
            np.add.at(run_count, column[starts], 1)
    return counts / counts.sum(), np.divide(run_total, run_count, out=np.full(n_actions, np.nan), where=run_count > 0)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--authors", type=Path, help="checkout (or git dir) of github navysanghvi/MGpi")
    parser.add_argument("--scenario", choices=("static", "dynamic"), default="static")
    parser.add_argument("--layouts", type=int, default=40, help="procedural layouts 0 .. N-1 (default 40)")
    parser.add_argument("--steps", type=int, default=600, help="steps per episode (default 600)")
    parser.add_argument("--units-per-metre", type=float, default=100.0, help="authors' units per metre (default 100)")
    args = parser.parse_args(argv)
    source = make_layout_source("procedural")
    layouts = [source[k] for k in range(args.layouts)]
    names = [a.name[:2] if a.name != "STRONGLY_ADDRESSING" else "SA" for a in SCENARIO_ACTIONS[args.scenario]]
    names = [{"WE": "WA", "ST": "SA"}.get(n, n) for n in names]
    n_actions = len(names)
    rows = []
    if args.authors is not None:
        module = load_authors(args.authors, args.scenario)
        episodes = [authors_actions(module, lay, args.steps, k, args.units_per_metre) for k, lay in enumerate(layouts)]
        rows.append(("authors' simulator", *shares_and_runs(episodes, n_actions)))
    for rules in ("paper", "attentive"):
        params = WorldParams(scenario=args.scenario, rules=rules)
        episodes = [env_actions(lay, params, args.steps, k) for k, lay in enumerate(layouts)]
        rows.append((f'rules="{rules}"', *shares_and_runs(episodes, n_actions)))
    print(f"{args.scenario}, procedural layouts 0..{args.layouts - 1}, {args.steps} steps\n")
    print("| | " + " | ".join(names) + " |")
    print("|---|" + "---|" * n_actions)
    for label, share, _ in rows:
        print(f"| {label}, share | " + " | ".join(f"{s:.3f}" for s in share) + " |")
    for label, _, run in rows:
        print(f"| {label}, run length | " + " | ".join(f"{r:.1f}" for r in run) + " |")
    if args.authors is not None:
        reference = rows[0][1]
        for label, share, run in rows[1:]:
            tv = 0.5 * np.abs(share - reference).sum()
            ok = np.abs(run - rows[0][2]) <= np.maximum(1.0, 0.25 * rows[0][2])
            print(f"\n{label}: TV of shares vs authors {tv:.3f}; run lengths within max(1, 25%): "
                  f"{', '.join(n for n, good in zip(names, ok) if not good) or 'all'}"
                  + ("" if ok.all() else " fail"))


if __name__ == "__main__":
    sys.exit(main())
