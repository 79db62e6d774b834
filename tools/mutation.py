"""Mutation testing of the core modules with mutmut (a dev tool, not part of CI).

Each module is mutated alone, in its own scratch copy of the repository, and every
mutant runs only the fast tests that concern that module, so one module's score
can be measured in minutes on one core:

    pip install -e ".[mutation]"
    nice -n 15 python tools/mutation.py observation metric --workdir /tmp/mutation

The per-module survivors are listed in ``<workdir>/<module>/survivors.txt``
(``mutmut show NAME`` inside ``<workdir>/<module>`` prints a mutant's diff) and the
scores in ``<workdir>/scores.txt``; docs/testing.md records the last run.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

# module name -> (file to mutate, the fast tests that exercise it, the functions scored: None = all)
MODULES: dict[str, tuple[str, tuple[str, ...], tuple[str, ...] | None]] = {
    "observation": (
        "social_party_env/core/observation.py",
        ("tests/test_observation.py", "tests/test_observation_hand.py"),
        None,
    ),
    "metric": (
        "mgpi_agent/groups/metric.py",
        ("tests/test_group_metric.py", "tests/test_metrics_hand.py"),
        None,
    ),
    "networks": (
        "mgpi_agent/models/networks.py",
        ("tests/test_models.py", "tests/test_model_paths.py"),
        None,
    ),
    "data": (
        "mgpi_agent/data.py",
        (
            "tests/test_windows.py",
            "tests/test_learner.py::test_windows_equal_the_env_observations",
            "tests/test_learner.py::test_two_fold_split_is_by_layout_and_balanced",
        ),
        None,
    ),
    "metrics": (
        "mgpi_agent/metrics.py",
        ("tests/test_metrics_hand.py",),
        ("classification_metrics", "mean_recall"),
    ),
    "rollout": (
        "mgpi_agent/rollout.py",
        ("tests/test_metrics_hand.py",),
        ("_runs", "_episode_counts", "_mean", "trajectory_stats", "stats_distance"),
    ),
    "paper": ("social_party_env/core/paper.py", ("tests/test_rules_paper.py", "tests/test_batch_core.py"), None),
    "attentive": (
        "social_party_env/core/attentive.py",
        ("tests/test_rules_attentive.py", "tests/test_rules.py", "tests/test_observation_hand.py",
         "tests/test_batch_core.py"),
        None,
    ),
    "state": (
        "social_party_env/core/state.py",
        ("tests/test_rules_paper.py", "tests/test_observation_hand.py", "tests/test_batch_core.py"),
        None,
    ),
    "expert": ("social_party_env/core/expert.py", ("tests/test_rules_paper.py", "tests/test_rules.py"), None),
    "temporal": ("mgpi_agent/groups/temporal.py", ("tests/test_group_temporal.py",), None),
    "gcff": ("mgpi_agent/groups/gcff.py", ("tests/test_group_gcff.py",), None),
    "frames": ("mgpi_agent/groups/frames.py", ("tests/test_group_frames.py",), None),
    "params": ("social_party_env/core/params.py", ("tests/test_rules_paper.py",), None),
    "window": ("social_party_env/core/window.py", ("tests/test_window.py",), None),
    "vector": ("social_party_env/vector.py", ("tests/test_vector_env.py", "tests/test_window.py"), None),
    "detector": (
        "mgpi_agent/groups/detector.py",
        ("tests/test_group_detector.py", "tests/test_group_adaptive.py", "tests/test_group_ensemble.py",
         "tests/test_group_protocols.py", "tests/test_group_temporal.py", "tests/test_group_metric.py",
         "tests/test_group_fformation.py", "tests/test_metrics_hand.py"),
        None,
    ),
}
# extra pytest arguments per module: the networks' training tests take seconds per mutant
# and test nothing the per-neighbour reference tests miss
PYTEST_ARGS: dict[str, tuple[str, ...]] = {"networks": ("-k", "not learns_a_target")}
PACKAGES = ("social_party_env", "mgpi_agent")


def prepare(name: str, workdir: Path) -> Path:
    """A scratch copy of the packages and tests, with a setup.cfg for this module."""
    scratch = workdir / name
    if scratch.exists():
        shutil.rmtree(scratch)
    scratch.mkdir(parents=True)
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc")
    for folder in (*PACKAGES, "tests"):
        shutil.copytree(REPO / folder, scratch / folder, ignore=ignore)
    # no [tool.mutmut] in pyproject.toml, so mutmut reads setup.cfg
    shutil.copy2(REPO / "pyproject.toml", scratch / "pyproject.toml")
    write_setup_cfg(name, scratch)
    return scratch


def write_setup_cfg(name: str, scratch: Path) -> None:
    """mutmut's configuration for ``name``: what to mutate, and the tests to run."""
    target, tests, _ = MODULES[name]
    present = [t for t in tests if (REPO / t.split("::")[0]).exists()]
    lines = [
        "[mutmut]",
        "source_paths =\n    " + "\n    ".join(f"{p}/" for p in PACKAGES),
        f"only_mutate = {target}",
        "pytest_add_cli_args_test_selection =\n    " + "\n    ".join(present),
        "pytest_add_cli_args =\n    " + "\n    ".join(("-p", "no:cacheprovider", "-m", "not slow", *PYTEST_ARGS.get(name, ()))),
        "process_isolation = forkserver",
        "",
    ]
    (scratch / "setup.cfg").write_text("\n".join(lines))


def function_of(mutant: str) -> str:
    """``pkg.mod.x_func__mutmut_3`` or ``pkg.mod.xǁClassǁmethod__mutmut_3`` -> ``func`` / ``method``."""
    mangled = mutant.rsplit(".", 1)[-1].rsplit("__mutmut_", 1)[0]
    return mangled.split("ǁ")[-1] if "ǁ" in mangled else mangled[2:]


def score(
    scratch: Path, functions: tuple[str, ...] | None, rerun: list[str] | None = None
) -> tuple[dict[str, int], list[str]]:
    """Counts per mutmut status and the names of the surviving mutants (of ``functions``).

    After a rerun of the survivors only (``rerun``), mutmut reports the other mutants as
    "not checked": they were killed by the earlier run, by tests that are still there
    (tests are only ever added), so they count as killed.
    """
    out = subprocess.run(
        [sys.executable, "-m", "mutmut", "results", "--all", "true"],
        cwd=scratch, capture_output=True, text=True, check=True,
    ).stdout
    counts: dict[str, int] = {}
    survivors = []
    for line in out.splitlines():
        if ":" not in line:
            continue
        mutant, status = (s.strip() for s in line.rsplit(":", 1))
        if functions is not None and function_of(mutant) not in functions:
            continue
        if rerun is not None and status == "not checked" and mutant not in rerun:
            status = "killed"
        counts[status] = counts.get(status, 0) + 1
        if status in ("survived", "no tests"):
            survivors.append(f"{mutant}: {status}")
    return counts, survivors


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("modules", nargs="*", default=list(MODULES), help=f"any of {', '.join(MODULES)}")
    parser.add_argument("--workdir", type=Path, default=Path("/tmp/social-party-mutation"))
    parser.add_argument("--max-children", type=int, default=1, help="parallel mutants (default 1 core)")
    parser.add_argument(
        "--rerun-survivors", action="store_true",
        help="keep each module's last run, copy the current tests in and run only its survivors again",
    )
    args = parser.parse_args(argv)
    unknown = sorted(set(args.modules) - set(MODULES))
    if unknown:
        parser.error(f"unknown module(s) {unknown}; choose from {sorted(MODULES)}")
    # one thread per process: --max-children is then the number of cores used
    threads = {name: "1" for name in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")}
    env = {**os.environ, **threads, "PYTHONPATH": "", "MPLBACKEND": "Agg"}
    env.pop("SOCIAL_PARTY_DATA", None)  # the data-set tests are not fast
    for name in args.modules:
        scratch = args.workdir / name
        names: list[str] = []
        if args.rerun_survivors:
            if not (scratch / "survivors.txt").is_file():
                parser.error(f"no earlier run of {name} in {scratch}: run it without --rerun-survivors first")
            shutil.rmtree(scratch / "tests")
            shutil.copytree(REPO / "tests", scratch / "tests", ignore=shutil.ignore_patterns("__pycache__"))
            write_setup_cfg(name, scratch)
            names = [line.split(":")[0] for line in (scratch / "survivors.txt").read_text().splitlines()]
            names = [n for n in names if n]
            if not names:
                continue
        else:
            scratch = prepare(name, args.workdir)
        print(f"== {name}: mutating {MODULES[name][0]} in {scratch} ({len(names) or 'all'} mutants)", flush=True)
        with open(scratch / "mutmut.log", "a" if names else "w") as log:  # mutmut's progress display
            subprocess.run(
                [sys.executable, "-m", "mutmut", "run", "--max-children", str(args.max_children), *names],
                cwd=scratch, env=env, stdout=log, stderr=subprocess.STDOUT, check=False,
            )
        counts, survivors = score(scratch, MODULES[name][2], names or None)
        (scratch / "survivors.txt").write_text("".join(f"{s}\n" for s in survivors))
        total = sum(counts.values())
        killed = counts.get("killed", 0) + counts.get("timeout", 0)
        line = f"{name}: {killed}/{total} killed ({100 * killed / max(total, 1):.1f} %), {counts}"
        (scratch / "score.txt").write_text(line + "\n")
        print(line, flush=True)
        with open(args.workdir / "scores.txt", "a") as f:
            f.write(line + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
