"""``report.md`` of the main job (``mgpi run``), rendered from its ``report.json`` payload."""

from __future__ import annotations

from typing import Any

__all__ = ["render_report"]


def _f(value: Any, spec: str = ".3f") -> str:
    return "–" if value is None else format(value, spec)


def render_report(p: dict[str, Any]) -> str:
    """``report.md`` from the payload of :func:`run_quickstart`."""
    c = {**p["config"]["train"], **p["config"]}  # the job's options and its training options
    m, b, r, k, g = p["mgpi"], p["baselines"], p["rollout"], p["kpm_map"], p["groups"]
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
    lines.append(f"| MGpi | {c['baseline_epochs']} | {_f(t0['map'])} | {_f(t0['cross_entropy'])} | "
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
        "## Closed-loop rollout: learned policy vs expert",
        "",
        f"{c['rollout_episodes']} episode(s) of {c['rollout_steps']} steps on held-out layouts "
        f"{r['expert']['layouts']}, same env seeds for both; the learned policy samples from its softmax, "
        "each agent from its own observation.",
        "",
        "| statistic | expert | learned |",
        "|---|---|---|",
    ]
    rows = [("mean expert reward", "mean_expert_reward"), ("one-talker fraction of group-steps", "one_talker_fraction"),
            ("no-talker fraction", "no_talker_fraction"), ("several-talkers fraction", "many_talkers_fraction"),
            ("mean turn length (steps)", "mean_turn_length"), ("mean response delay (steps)", "mean_response_delay"),
            ("moves per episode", "moves_per_episode"), ("joins per episode", "joins_per_episode")]
    e, learned = r["expert"], r["learned"]
    for name, key in rows:
        lines.append(f"| {name} | {_f(e.get(key))} | {_f(learned.get(key))} |")
    for i, name in enumerate(e["action_names"]):
        lines.append(f"| frequency of {name} | {_f(e['action_frequencies'][i])} | "
                     f"{_f(learned['action_frequencies'][i])} |")
    d = r["distance"]
    lines += [
        "",
        f"Total variation between the action frequencies: **{_f(d['action_tv'], '.4f')}**; mean row-wise total "
        f"variation between the transition matrices: **{_f(d['transition_tv'], '.4f')}**.",
        "",
        "![Expert (left) and learned policy (right), same layout and seed](rollout.gif)",
        "",
        "## Learned social attention (KPM gate)",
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
    for key, name in (("kpm_gate", "KPM gate (learned)"), ("pose_only", "pose only")):
        s = g[key]
        lines.append(f"| {name} | {s['eps']:g} | {_f(s['precision_t1'])} | {_f(s['recall_t1'])} | "
                     f"{_f(s['f1_t1'])} | {_f(s['f1_t23'])} |")
    scene = g["scene"]
    lines += ["", f"One held-out scene: true groups {scene['true']}; KPM gate {scene['kpm_gate']}; "
              f"pose only {scene['pose_only']} (row indices, groups of two or more)."]
    if g.get("real"):
        lines += ["", "### Real data sets", "", "| detector | T | " + " | ".join(
            n for n in g["real"]["kpm_gate"]["t1"]) + " |", "|---|---|" + "---|" * len(g["real"]["kpm_gate"]["t1"])]
        for key, name in (("kpm_gate", "KPM gate (learned)"), ("pose_only", "pose only")):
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
