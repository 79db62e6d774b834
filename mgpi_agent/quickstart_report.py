"""``report.md`` of the main job (``mgpi run``), rendered from its ``report.json`` payload."""

from __future__ import annotations

from typing import Any

from mgpi_agent.rollout import group_size_lines

__all__ = ["render_report"]


def _f(value: Any, spec: str = ".3f") -> str:
    return "–" if value is None else format(value, spec)


#: (row, key) of the closed-loop table; TVs are against the expert's run of the same seed.
CLOSED_LOOP_ROWS = (
    ("one-talker fraction of group-steps", "one_talker_fraction"),
    ("several-talkers fraction", "several_talkers_fraction"),
    ("no-talker fraction", "no_talker_fraction"),
    ("action-frequency TV", "action_frequency_tv"),
    ("transition-matrix TV", "transition_tv"),
    ("turn-length TV", "turn_length_tv"),
    ("response-delay TV", "response_delay_tv"),
    ("group-size TV (over time)", "group_size_tv"),
    ("mean turn length (steps)", "mean_turn_length"),
    ("mean response delay (steps)", "mean_response_delay"),
    ("moves per episode", "moves_per_episode"),
    ("joins per episode", "joins_per_episode"),
    ("mean expert reward", "mean_expert_reward"),
)
#: The goal of issue 11: within this of the expert's own value.
GOAL = 0.05


def _pm(row: dict[str, Any], key: str) -> str:
    mean, std = row.get(key), row["std"].get(key)
    return "–" if mean is None else f"{mean:.3f} ± {std:.3f}"


def _goal_lines(cl: dict[str, Any]) -> list[str]:
    """Whether DAgger (and BC) are within GOAL of the expert, and DAgger better than BC."""
    e, bc, dg = cl["expert"], cl["bc"], cl["dagger"]
    keys = ("one_talker_fraction", "several_talkers_fraction", "no_talker_fraction")

    def gap(row: dict[str, Any], key: str) -> float:
        return abs(row[key] - e[key]) if row.get(key) is not None and e.get(key) is not None else float("inf")

    gaps = {name: [gap(row, k) for k in keys] + [row.get("action_frequency_tv") or float("inf")]
            for name, row in (("bc", bc), ("dagger", dg))}
    within = all(v <= GOAL for v in gaps["dagger"])
    better = all(d < b for d, b in zip(gaps["dagger"], gaps["bc"]))
    return [f"Goal (DAgger's one-, several- and no-talker fractions within {GOAL} of the expert's and its "
            f"action-frequency TV <= {GOAL}): **{'reached' if within else 'not reached'}** "
            f"(largest gap {max(gaps['dagger']):.3f}; BC's {max(gaps['bc']):.3f}). DAgger closer to the expert "
            f"than BC on each of the four: **{'yes' if better else 'no'}**."]


def _dagger_sentence(d: dict[str, Any], c: dict[str, Any]) -> str:
    rounds = len(d["rounds"]) - 1
    if rounds == 0:
        return "no DAgger round ran (--dagger-rounds 0): the DAgger column is BC again."
    return (f"DAgger ran {rounds} round(s) from it (beta {', '.join(format(r['beta'], '.3g') for r in d['rounds'][1:])}; "
            f"{c['dagger_epochs']} epoch(s) of {c['dagger_samples'] or 'every'} samples per round, "
            f"{'soft' if c['dagger_soft_labels'] else 'hard'} labels).")


def _closed_loop_lines(p: dict[str, Any]) -> list[str]:
    cl, d = p["closed_loop"], p["dagger"]
    c = {**p["config"]["train"], **p["config"]}
    lines = [
        f"{cl['episodes']} episode(s) of {cl['steps']} steps per seed on held-out layouts {cl['layouts']}, seeds "
        f"{cl['seeds']}, the same env seeds for all; the policies sample from their softmax, each guest from its "
        f"own observation. BC is the MGpi run above; {_dagger_sentence(d, c)} Mean ± std over the seeds; the TVs "
        "are against the expert's run of the same seed (the expert's own row: the expert run again with other seeds).",
        "",
        "| statistic | expert | BC | DAgger |",
        "|---|---|---|---|",
    ]
    lines += [f"| {name} | {_pm(cl['expert'], key)} | {_pm(cl['bc'], key)} | {_pm(cl['dagger'], key)} |"
              for name, key in CLOSED_LOOP_ROWS]
    lines += group_size_lines({name: cl[name] for name in ("expert", "bc", "dagger")})
    lines += ["", *_goal_lines(cl), "",
              "![Expert (left), BC and DAgger, same layout and seed](rollout.gif)"]
    return lines


#: The group step's detectors, as the report names them.
DETECTOR_NAMES = {"kpm_gate": "KPM gate of the final policy", "pose_only": "pose only"}


def render_report(p: dict[str, Any]) -> str:
    """``report.md`` from the payload of :func:`run_quickstart`."""
    c = {**p["config"]["train"], **p["config"]}  # the job's options and its training options
    m, b, k, g = p["mgpi"], p["baselines"], p["kpm_map"], p["groups"]
    lines = [
        "# MGpi quick start report",
        "",
        f"Scenario **{c['scenario']}**; {p['demos']['episodes']} procedural demonstration episodes of "
        f"{c['steps']} steps ({p['demos']['samples']:,} samples), two-fold split by layout (train on fold 0: "
        f"layouts {m['train_layouts']}; test on fold 1: {m['test_layouts']}). J={c['n_neighbours']}, "
        f"H={c['history']}, hidden {c['hidden_size']}, batch {c['batch_size']}.",
        "",
        "## Action prediction on held-out layouts",
        "",
        "| model | epochs | mAP | CE (nats) | accuracy | gap to expert CE |",
        "|---|---|---|---|---|---|",
    ]
    t0, t1 = m["test_at_baseline_epochs"], m["test"]
    lines.append(f"| MGpi | {min(c['baseline_epochs'], c['epochs'])} | {_f(t0['map'])} | {_f(t0['cross_entropy'])} | "
                 f"{_f(t0['accuracy'])} | {_f(t0['gap_to_expert'])} |")
    for name in c["baselines"]:
        s = b[name]
        lines.append(f"| {name.upper()} | {c['baseline_epochs']} | {_f(s['map'])} | {_f(s['cross_entropy'])} | "
                     f"{_f(s['accuracy'])} | {_f(s['gap_to_expert'])} |")
    lines.append(f"| MGpi | {c['epochs']} | {_f(t1['map'])} | {_f(t1['cross_entropy'])} | {_f(t1['accuracy'])} | "
                 f"{_f(t1['gap_to_expert'])} |")
    lines += [
        "",
        f"The expert's own cross-entropy on these samples (the floor) is {_f(t1['expert_cross_entropy'], '.4f')} "
        "nats.",
        "",
        "![Confusion matrix of MGpi on held-out layouts](confusion.png)",
        "",
        "## Closed loop: expert, behaviour cloning and DAgger",
        "",
        *_closed_loop_lines(p),
        "",
        "## Learned social attention (KPM gate of the final policy)",
        "",
        f"Agent at the origin looking {k['agent_looks']}, neighbour facing back toward it. "
        f"K ranges over [{_f(k['k_min'])}, {_f(k['k_max'])}]; 1 m ahead {_f(k['k_1m_ahead'])}, "
        f"1 m behind {_f(k['k_1m_behind'])}.",
        "",
        "![KPM gate map](kpm_map.png)",
        "",
        "## Group identification",
        "",
        f"DBSCAN eps chosen on {g['frames_for_eps']} simulated frames of the training layouts (no real labels); "
        "scored on simulated frames of the held-out layouts.",
        "",
        "| detector | eps | P (T=1) | R (T=1) | F1 (T=1) | F1 (T=2/3) |",
        "|---|---|---|---|---|---|",
    ]
    for key, name in DETECTOR_NAMES.items():
        s = g[key]
        lines.append(f"| {name} | {s['eps']:g} | {_f(s['precision_t1'])} | {_f(s['recall_t1'])} | "
                     f"{_f(s['f1_t1'])} | {_f(s['f1_t23'])} |")
    scene = g["scene"]
    lines += ["", f"One held-out scene: true groups {scene['true']}; KPM gate {scene['kpm_gate']}; "
              f"pose only {scene['pose_only']} (row indices, groups of two or more)."]
    if g.get("real"):
        lines += ["", "### Real data sets", "", "| detector | T | " + " | ".join(
            n for n in g["real"]["kpm_gate"]["t1"]) + " |", "|---|---|" + "---|" * len(g["real"]["kpm_gate"]["t1"])]
        for key, name in DETECTOR_NAMES.items():
            for tname, tlabel in (("t1", "1"), ("t23", "2/3")):
                cells = " | ".join(_f(v["f1"]) for v in g["real"][key][tname].values())
                lines.append(f"| {name} | {tlabel} | {cells} |")
        lines += ["", "(F1 per data set; same eps as above, chosen on simulated frames.)"]
    else:
        lines += ["", "Real data sets: not scored (set `SOCIAL_PARTY_DATA` to the data sets folder)."]
    tm = p["timings_s"]
    lines += ["", "## Run time", "", "| step | seconds |", "|---|---|"]
    lines += [f"| {name} | {tm[name]:.1f} |" for name in tm]
    lines.append("")
    return "\n".join(lines)
