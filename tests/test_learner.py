"""The learner: demonstrations, training windows, training, resume, evaluation, CLI."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from mgpi_agent.cli import main as cli_main
from mgpi_agent.data import WindowDataset, two_fold_split
from mgpi_agent.demonstrations import (
    DemoConfig,
    DemoSet,
    Episode,
    episode_arrays,
    load_demonstrations,
    simulate,
)
from mgpi_agent.experiments import evaluate_checkpoint
from mgpi_agent.metrics import evaluate
from mgpi_agent.recorder import record_episode
from mgpi_agent.run import check_resume
from mgpi_agent.train import TrainConfig, final_weights, set_learning_rate, train
from social_party_env import Layout, social_party_v0
from social_party_env.core.observation import FIELDS
from social_party_env.core.params import WorldParams

TINY = DemoConfig(layouts=(("procedural", 4),), scenarios=("static", "dynamic"), steps=30, seed=3)


@pytest.fixture(scope="module")
def tiny_demos(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return simulate(TINY, tmp_path_factory.mktemp("tiny"), progress=False)


def tiny_train_config(**changes: object) -> TrainConfig:
    values: dict[str, object] = dict(
        n_neighbours=2, history=4, hidden_size=8, batch_size=256, epochs=3,
        samples_per_epoch=512, learning_rate=3e-3, progress=False,
    )
    values.update(changes)
    return TrainConfig(**values)  # type: ignore[arg-type]


# --------------------------------------------------------------------------- demonstrations


def test_demonstrations_are_reproducible_and_resume(tiny_demos: Path, tmp_path: Path) -> None:
    again = simulate(TINY, tmp_path / "again", progress=False)
    files = sorted(p.name for p in tiny_demos.iterdir() if p.name != ".simulate.lock")
    assert files == sorted(p.name for p in again.iterdir() if p.name != ".simulate.lock")
    assert len(files) == 1 + 2 * 4
    for name in files:  # bit for bit, metadata and zip headers included
        assert (tiny_demos / name).read_bytes() == (again / name).read_bytes(), name

    # resume: a missing episode is simulated again, finished ones are left alone
    episodes = sorted(again.glob("*.npz"))
    episodes[2].unlink()
    kept = episodes[0].stat().st_mtime_ns
    simulate(TINY, again, progress=False)
    assert episodes[2].read_bytes() == (tiny_demos / episodes[2].name).read_bytes()
    assert episodes[0].stat().st_mtime_ns == kept

    with pytest.raises(ValueError, match="another config"):
        simulate(DemoConfig(layouts=(("procedural", 4),), steps=31, seed=3), again, progress=False)

    demo_set = load_demonstrations(tiny_demos)
    assert demo_set.scenarios == ("dynamic", "static")
    e = demo_set.select(scenario="static").episodes[0]
    n = e.n_agents
    assert e.positions.shape == (31, n, 2) and e.positions.dtype == np.float32
    assert e.actions.shape == (31, n) and e.actions.dtype == np.int8
    assert e.group_ids.dtype == np.int16 and e.expert_probs.shape == (30, n, 6)
    np.testing.assert_allclose(e.expert_probs.sum(-1), 1.0, atol=1e-5)
    # the demonstrated next action always has positive expert probability
    taken = np.take_along_axis(e.expert_probs, e.actions[1:, :, None].astype(np.int64), -1)
    assert (taken > 0).all()


def test_load_demonstrations_errors(tiny_demos: Path, tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError):
        load_demonstrations(tmp_path / "missing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match="empty"):
        load_demonstrations(tmp_path / "empty")
    (tmp_path / "foreign").mkdir()
    (tmp_path / "foreign" / "notes.txt").write_text("hello")
    with pytest.raises(ValueError, match="not a demonstration folder"):
        load_demonstrations(tmp_path / "foreign")
    (tmp_path / "foreign" / "manifest.json").write_text(json.dumps({"format": "other"}))
    with pytest.raises(ValueError, match="not a demonstration manifest"):
        load_demonstrations(tmp_path / "foreign")
    old = tmp_path / "old"
    old.mkdir()
    manifest = json.loads((tiny_demos / "manifest.json").read_text())
    manifest["format_version"] = 0
    (old / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(ValueError, match="format version"):
        load_demonstrations(old)


# --------------------------------------------------------------------------- windows


def test_windows_equal_the_env_observations(tiny_demos: Path) -> None:
    demo_set = load_demonstrations(tiny_demos, scenario="dynamic")
    J, H = 5, 7
    dataset = WindowDataset(demo_set, J, H)
    k = 1
    episode = demo_set.episodes[k]
    env = social_party_v0.parallel_env(
        scenario="dynamic", layouts=episode.layout_source, n_neighbours=J, history=H,
        max_cycles=episode.steps,
    )
    observations, infos = env.reset(seed=episode.seed, options={"layout": episode.layout_index})
    flat = []
    for _ in range(episode.steps):
        flat.append(np.stack([observations[a] for a in env.agents]))
        observations, _, _, _, infos = env.step({a: infos[a]["expert_action"] for a in env.agents})
    expected = env.observation_layout.split(np.stack(flat))  # (T, n, ...)

    index = torch.nonzero(dataset.samples[:, 0] == k).squeeze(1)
    batch = dataset.batch(index)
    _, t, agent = dataset.samples[index].T.numpy()
    for name in FIELDS:
        got = getattr(batch.observation, name).numpy()
        np.testing.assert_allclose(got, getattr(expected, name)[t, agent], atol=1e-5, err_msg=name)
    np.testing.assert_array_equal(batch.target.numpy(), episode.actions[t + 1, agent])
    np.testing.assert_array_equal(batch.expert_probs.numpy(), episode.expert_probs[t, agent])


def test_two_fold_split_is_by_layout_and_balanced(tiny_demos: Path) -> None:
    demo_set = load_demonstrations(tiny_demos)
    a, b = two_fold_split(demo_set, seed=0)
    layouts_a = {e.layout_key for e in a}
    layouts_b = {e.layout_key for e in b}
    assert not layouts_a & layouts_b
    assert len(layouts_a) == len(layouts_b) == 2
    assert len(a) + len(b) == len(demo_set)  # both scenarios of a layout stay together
    assert two_fold_split(demo_set, seed=0)[0].episodes == a.episodes


# --------------------------------------------------------------------------- learning


def pair_layouts(n_layouts: int, n_pairs: int, rng: np.random.Generator) -> list[Layout]:
    """Pairs facing each other, far apart: the nearest neighbour is the partner."""
    layouts = []
    for k in range(n_layouts):
        positions, orientations, groups = [], [], []
        for p in range(n_pairs):
            centre = np.array([6.0 * p, 6.0 * rng.random()])
            angle = rng.uniform(-np.pi, np.pi)
            half = 0.4 * np.array([np.cos(angle), np.sin(angle)])
            positions += [centre - half, centre + half]
            orientations += [angle, angle + np.pi]
            groups += [p, p]
        layouts.append(Layout(np.array(positions), np.array(orientations), np.array(groups), "pairs", k))
    return layouts


@pytest.fixture(scope="module")
def pairs() -> tuple[DemoSet, DemoSet]:
    """In a pair, WHEN the listener responds is set by how long its partner has been
    addressing it (the expert's response delay): visible to a model that observes the
    neighbour, invisible in the listener's own history (all LISTENING for longer than H).
    The attentive rules, whose addressing lasts the whole delay, make that the sharpest."""
    layouts = pair_layouts(8, 3, np.random.default_rng(0))
    params = WorldParams("static", rules="attentive")
    episodes = [
        Episode(**episode_arrays(record_episode(layouts[k], params, 100 + k, 120)),
                scenario="static", layout_source="pairs", rules="attentive",
                layout_index=k, seed=100 + k, n_actions=6, episode=k)
        for k in range(8)
    ]
    return DemoSet(tuple(episodes[:6])), DemoSet(tuple(episodes[6:]))


PAIR_J, PAIR_H = 2, 8  # each agent sees its partner (slot 0) and one person of another pair (slot 1)


@pytest.fixture(scope="module")
def pair_runs(pairs: tuple[DemoSet, DemoSet]) -> dict[str, tuple[list[dict[str, float]], dict, torch.nn.Module]]:
    train_set, test_set = pairs
    runs = {}
    for arch in ("mgpi", "sso"):
        config = TrainConfig(architecture=arch, n_neighbours=PAIR_J, history=PAIR_H, hidden_size=16,
                             batch_size=512, epochs=5, learning_rate=1e-2, progress=False)
        result = train(config, train_set)
        runs[arch] = (result.epoch_log, evaluate(result.model, test_set, PAIR_J, PAIR_H), result.model)
    return runs


def test_training_lowers_the_loss_well_below_uniform(pair_runs: dict) -> None:
    uniform = math.log(6)
    for history, test, _ in pair_runs.values():
        assert history[-1]["loss"] < 0.5 * uniform
        assert test["cross_entropy"] < 0.5 * uniform
        assert history[-1]["loss"] < history[0]["loss"]


def test_mgpi_beats_sso_when_neighbours_matter(pair_runs: dict) -> None:
    """MGpi closes a good part of SSO's gap to the expert, thanks to the partner's history.

    Planting either bug below made this fail (checked by hand, see docs/testing.md):
    the gate's output ignored (MGpi closes 17 % of the gap instead of 39 %), or the
    neighbours' action histories replaced by the observer's own (11 %).
    """
    mgpi, sso = pair_runs["mgpi"][1], pair_runs["sso"][1]
    floor = sso["expert_cross_entropy"]
    closed = (sso["cross_entropy"] - mgpi["cross_entropy"]) / (sso["cross_entropy"] - floor)
    assert closed > 0.25, f"MGpi closes only {closed:.0%} of SSO's gap to the expert"
    assert mgpi["map"] > sso["map"]


def test_the_trained_gate_picks_the_partner_over_the_stranger(pairs: tuple[DemoSet, DemoSet], pair_runs: dict) -> None:
    """The gate is trained through the pooling: the partner in front weighs far more than a
    person of another pair (with the gate's output ignored, or the partner's history
    unavailable, both stay near their initial weight)."""
    model = pair_runs["mgpi"][2]
    dataset = WindowDataset(pairs[1], PAIR_J, PAIR_H)
    batch = dataset.window_batch(torch.arange(len(dataset.windows)))
    obs = batch.observation
    with torch.no_grad():
        gate = model.kpm_gate(obs.rel_gaze[..., -1, :], obs.rel_pos[..., -1, :])[batch.valid]  # (S, 2)
    partner, stranger = float(gate[:, 0].mean()), float(gate[:, 1].mean())
    assert partner - stranger > 0.5, f"gate: partner {partner:.2f}, stranger {stranger:.2f}"


def test_expert_cross_entropy_is_the_floor(pair_runs: dict) -> None:
    for _, test, _ in pair_runs.values():
        assert test["expert_cross_entropy"] <= test["cross_entropy"]
        assert test["gap_to_expert"] >= 0
        assert np.asarray(test["confusion"]).sum() == test["n_samples"]


# --------------------------------------------------------------------------- resume


class Killed(Exception):
    pass


def assert_same_payload(a: object, b: object, where: str = "checkpoint") -> None:
    """``a`` and ``b`` hold the same values (tensors bit for bit, with their dtypes)."""
    assert type(a) is type(b), where
    if isinstance(a, dict):
        assert list(a) == list(b), where  # type: ignore[arg-type]
        for key in a:
            assert_same_payload(a[key], b[key], f"{where}[{key!r}]")  # type: ignore[index]
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b), where  # type: ignore[arg-type]
        for i, (x, y) in enumerate(zip(a, b)):  # type: ignore[call-overload]
            assert_same_payload(x, y, f"{where}[{i}]")
    elif isinstance(a, torch.Tensor):
        assert a.dtype == b.dtype and torch.equal(a, b), where  # type: ignore[union-attr]
    else:
        assert a == b, where


@pytest.mark.parametrize(("lr_schedule", "weight_average"), [("constant", 0.0), ("cosine", 0.0), ("constant", 0.9)])
def test_resume_after_interruption_ends_like_an_uninterrupted_run(tiny_demos: Path, tmp_path: Path,
                                                                  lr_schedule: str, weight_average: float) -> None:
    whole = train(tiny_train_config(out_dir=str(tmp_path / "whole"), lr_schedule=lr_schedule,
                                    weight_average=weight_average), tiny_demos)

    def kill_after_first_epoch(row: dict[str, float]) -> None:
        if row["epoch"] == 1:
            raise Killed

    config = tiny_train_config(out_dir=str(tmp_path / "killed"), lr_schedule=lr_schedule,
                               weight_average=weight_average)
    with pytest.raises(Killed):
        train(config, tiny_demos, on_epoch_end=kill_after_first_epoch)
    assert len((tmp_path / "killed" / "log.jsonl").read_text().splitlines()) == 1
    resumed = train(config, tiny_demos)
    assert resumed.resumed_from_epoch == 1
    a, b = final_weights(whole), final_weights(resumed)
    assert a.keys() == b.keys()
    for name in a:
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)
    for row_a, row_b in zip(whole.epoch_log, resumed.epoch_log, strict=True):
        assert row_a["loss"] == row_b["loss"] and row_a["map"] == row_b["map"]
    assert len((tmp_path / "killed" / "log.jsonl").read_text().splitlines()) == 3
    # the same run, in another folder and resumed, saves the same checkpoint: no wall times, no path
    # (not the same file bytes: torch.save writes a random serialization id)
    assert_same_payload(torch.load(tmp_path / "killed" / "checkpoint.pt", weights_only=True),
                        torch.load(tmp_path / "whole" / "checkpoint.pt", weights_only=True))
    assert all(row["seconds"] > 0 for row in resumed.epoch_log)  # the resumed epochs' times from log.jsonl
    # a finished run started again does nothing more
    assert train(config, tiny_demos).resumed_from_epoch == 3
    if lr_schedule == "cosine":  # its step size decayed over 3 epochs: a 4-epoch run is another run
        with pytest.raises(ValueError, match=r"epochs \(--epochs\): 3 there, 4 now"):
            train(dataclasses.replace(config, epochs=4), tiny_demos)


def test_weight_average_returns_the_moving_average_of_the_steps_weights(tiny_demos: Path,
                                                                        monkeypatch: pytest.MonkeyPatch) -> None:
    """With ``weight_average=d`` the run returns ``w_0`` after one step and then ``d * avg +
    (1 - d) * w_t``: replayed here from the same run's last-step weights, which a run without
    the average trains bit for bit (the average never feeds back into the steps)."""
    steps: list[dict[str, np.ndarray]] = []
    config = tiny_train_config(epochs=1, weight_average=0.5)
    plain = train(dataclasses.replace(config, weight_average=0.0), tiny_demos)
    averaged = train(config, tiny_demos)
    assert averaged.model is not plain.model
    a, p = final_weights(averaged), final_weights(plain)
    assert any(not np.array_equal(a[k], p[k]) for k in a)  # the average is not the last step
    # the last-step weights of the averaged run are the plain run's: replay one more run and record
    from mgpi_agent import train as train_module

    original = train_module._State.after_step

    def recording(state: train_module._State) -> None:
        steps.append({k: v.detach().clone().numpy() for k, v in state.model.state_dict().items()})
        original(state)

    monkeypatch.setattr(train_module._State, "after_step", recording)
    again = train(config, tiny_demos)
    for name in p:
        np.testing.assert_array_equal(steps[-1][name], p[name], err_msg=name)
        expected = steps[0][name].astype(np.float64)
        for w in steps[1:]:
            expected = 0.5 * expected + 0.5 * w[name]
        np.testing.assert_allclose(final_weights(again)[name], expected, rtol=1e-5, atol=1e-6, err_msg=name)
    with pytest.raises(ValueError, match="weight_average must be in"):
        TrainConfig(weight_average=1.0)


def test_the_cosine_schedule_decays_the_step_size_to_zero_at_the_last_step() -> None:
    optimizer = torch.optim.Adam([torch.nn.Parameter(torch.zeros(1))], lr=1.0)
    config = TrainConfig(learning_rate=0.004, lr_schedule="cosine")
    rates = []
    for step in range(5):
        set_learning_rate(optimizer, config, step, 4)
        rates.append(optimizer.param_groups[0]["lr"])
    assert rates == pytest.approx([0.004, 0.004 * (1 + math.cos(math.pi / 4)) / 2, 0.002,
                                   0.004 * (1 - math.cos(math.pi / 4)) / 2, 0.0])
    set_learning_rate(optimizer, TrainConfig(learning_rate=0.004), 3, 4)
    assert optimizer.param_groups[0]["lr"] == 0.004  # constant
    with pytest.raises(ValueError, match="lr_schedule"):
        TrainConfig(lr_schedule="linear")


# --------------------------------------------------------------------------- bad input


def test_bad_inputs(tiny_demos: Path, tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="unknown architecture"):
        TrainConfig(architecture="transformer")
    with pytest.raises(ValueError, match="history H=40 exceeds"):
        train(tiny_train_config(history=40), tiny_demos)
    with pytest.raises(ValueError, match="empty"):
        (tmp_path / "empty").mkdir()
        train(tiny_train_config(), tmp_path / "empty")

    run = tmp_path / "run"
    train(tiny_train_config(epochs=1, out_dir=str(run)), tiny_demos)
    with pytest.raises(ValueError, match="n_neighbours"):  # resuming with another J
        train(tiny_train_config(epochs=2, n_neighbours=3, out_dir=str(run)), tiny_demos)
    with pytest.raises(ValueError, match=r"architecture \(--architecture\): 'mgpi' there, 'sso' now"):
        train(tiny_train_config(architecture="sso", out_dir=str(run)), tiny_demos)
    # a static model on dynamic demonstrations: A mismatch
    static_model = train(tiny_train_config(epochs=1), tiny_demos).model
    with pytest.raises(ValueError, match="A=6"):
        evaluate(static_model, load_demonstrations(tiny_demos, scenario="dynamic"), 2, 4)

    (run / "checkpoint.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="corrupt"):
        train(tiny_train_config(epochs=2, out_dir=str(run)), tiny_demos)
    with pytest.raises(ValueError, match="corrupt"):
        evaluate_checkpoint(run / "checkpoint.pt", tiny_demos)


# --------------------------------------------------------------------------- CLI


def test_cli_train_and_evaluate_write_json(tiny_demos: Path, tmp_path: Path) -> None:
    with pytest.raises(SystemExit) as exit_info:
        cli_main(["train", "--help"])
    assert exit_info.value.code == 0
    run = tmp_path / "cli"
    common = ["-J", "2", "-H", "4", "--hidden-size", "8", "--no-progress"]
    assert cli_main(["train", "--demos", str(tiny_demos), "--out", str(run), "--epochs", "1",
                     "--samples-per-epoch", "256", "--fold", "0", "--json", str(tmp_path / "t.json"),
                     *common]) == 0
    assert json.loads((tmp_path / "t.json").read_text())["test_metrics"]["n_samples"] > 0
    assert cli_main(["evaluate", "--checkpoint", str(run / "checkpoint.pt"), "--demos", str(tiny_demos),
                     "--fold", "0", "--confusion-png", str(tmp_path / "cm.png"),
                     "--json", str(tmp_path / "e.json")]) == 0
    metrics = json.loads((tmp_path / "e.json").read_text())
    assert metrics["expert_cross_entropy"] <= metrics["cross_entropy"]
    assert (tmp_path / "cm.png").read_bytes()[:4] == b"\x89PNG"
    assert cli_main(["train", "--demos", str(tmp_path / "nowhere"), "--out", str(run)]) == 2


def markdown_rows(markdown: str, title: str) -> dict[str, list[str]]:
    """The rows of the Markdown table whose header starts with ``| title |``: name -> cells."""
    lines = markdown.splitlines()
    start = next(k for k, line in enumerate(lines) if line.startswith(f"| {title} |"))
    rows = {}
    for line in lines[start + 2:]:
        if not line.startswith("|"):
            break
        name, *cells = (c.strip() for c in line.strip("|").split("|"))
        rows[name] = cells
    return rows


def test_tables_write_markdown_with_the_papers_numbers(tiny_demos: Path, tmp_path: Path) -> None:
    from mgpi_agent.experiments import TABLE_NAMES, TablesConfig, tables
    from mgpi_agent.paper import paper_value

    config = TablesConfig(
        train=TrainConfig(epochs=1, batch_size=256, samples_per_epoch=256, device="cpu", progress=False),
        scenarios=("static",), architectures=("sso", "mgpi"), n_neighbours=(2,), appendix_histories=(),
    )
    payload = tables(tiny_demos, config, tmp_path)
    markdown = (tmp_path / "tables.md").read_text()
    assert markdown == payload["markdown"]
    assert json.loads((tmp_path / "tables.json").read_text())["runs"] == payload["runs"]
    assert "## Table 1: static scenario, H=15" in markdown
    assert {(r["architecture"], r["n_neighbours"]) for r in payload["runs"]} == {("sso", 2), ("mgpi", 2)}
    run = {r["architecture"]: r for r in payload["runs"]}
    names = {arch: TABLE_NAMES[arch] for arch in ("sso", "mgpi")}
    tables_of = (('Model (mean per-class recall: the paper\'s "mAP")', "mean_recall"), ("Model (cross-entropy)", "cross_entropy"))
    for title, metric in tables_of:
        rows = markdown_rows(markdown, title)
        for arch, name in names.items():
            # our measured number, then the paper's in parentheses (its "mAP" is a mean recall)
            ours = f"{run[arch][metric]:.2f}"
            assert rows[name] == [f"{ours} ({paper_value('static', metric, arch, 2, 15):.2f})"], (title, name)
            assert 0 < run[arch][metric] < (1 if metric == "mean_recall" else 10)
    true_map = markdown_rows(markdown, "Model (mAP: mean average precision)")
    for arch, name in names.items():  # the true mAP has no paper number beside it
        assert true_map[name] == [f"{run[arch]['map']:.2f}"]
    floor = np.mean([run[a]["expert_cross_entropy"] for a in names])
    assert markdown_rows(markdown, "Model (cross-entropy)")["Expert (floor)"] == [f"{floor:.2f}"]
    gaps = markdown_rows(markdown, "Model (gap to expert CE)")
    for arch, name in names.items():
        assert gaps[name] == [f"{run[arch]['gap_to_expert']:.2f}"]
        assert run[arch]["gap_to_expert"] == pytest.approx(run[arch]["cross_entropy"] - run[arch]["expert_cross_entropy"])
    again = tables(tiny_demos, config, tmp_path)  # every run is reused
    assert again["runs"] == payload["runs"]


def test_the_appendix_tables_put_their_histories_side_by_side(tiny_demos: Path, tmp_path: Path) -> None:
    """After its per-H sections, each scenario's appendix has one table with a column per
    (J, H), every cell the mAP and cross-entropy of that H's section."""
    from mgpi_agent.experiments import TABLE_NAMES, TablesConfig, tables

    config = TablesConfig(
        train=TrainConfig(epochs=1, batch_size=256, samples_per_epoch=256, device="cpu", progress=False, history=4),
        scenarios=("static",), architectures=("sso",), n_neighbours=(2,), appendix_histories=(3, 2),
        appendix_source="all",
    )
    payload = tables(tiny_demos, config, tmp_path)
    assert "## Table A1, side by side: static scenario (mAP / cross-entropy)" in payload["markdown"]
    side = payload["markdown"].split("side by side")[1]
    rows = markdown_rows("| model" + side.split("| model", 1)[1], "model")
    run = {r["history"]: r for r in payload["runs"] if r["table"] == "appendix"}
    assert rows[TABLE_NAMES["sso"]] == [f"{run[h]['map']:.2f} / {run[h]['cross_entropy']:.2f}" for h in (3, 2)]
    assert payload["markdown"].index("H=2") < payload["markdown"].index("side by side")


def test_a_run_saved_before_an_option_existed_resumes_at_its_default(tmp_path: Path) -> None:
    current = {"architecture": "mgpi", "decision_weight": 0.0, "lr_schedule": "constant"}
    check_resume(tmp_path, {"architecture": "mgpi"}, current)  # the older run trained at the defaults
    with pytest.raises(ValueError, match=r"decision_weight \(--decision-weight\): None there, 2.0 now"):
        check_resume(tmp_path, {"architecture": "mgpi"}, {**current, "decision_weight": 2.0})


def test_evaluate_fold_must_be_the_runs_own(tiny_demos: Path, tmp_path: Path) -> None:
    """--fold tests on the other fold of the run's own split: the other fold of a fold-0 run is
    its training layouts, and another demonstration set's folds are not the run's."""
    run = train(tiny_train_config(epochs=1, out_dir=str(tmp_path / "run")), tiny_demos, fold=0)
    assert evaluate_checkpoint(run.checkpoint, tiny_demos, fold=0)["n_samples"] > 0
    with pytest.raises(ValueError, match="was trained on fold 0: --fold 1 would test it on its own training"):
        evaluate_checkpoint(run.checkpoint, tiny_demos, fold=1)
    other = simulate(dataclasses.replace(TINY, seed=7), tmp_path / "other", progress=False)
    with pytest.raises(ValueError, match="trained on other demonstrations"):
        evaluate_checkpoint(run.checkpoint, other, fold=0)
    assert evaluate_checkpoint(run.checkpoint, other)["n_samples"] > 0  # no --fold: any data


def test_a_run_of_one_layout_source_is_rescored_on_its_held_out_fold(tmp_path: Path, datasets_dir: str) -> None:
    """A table cell of ``--appendix-source synthetic`` trains on the Synthetic episodes alone;
    ``evaluate --fold --layout-source synthetic`` tests it on that subset's held-out fold."""
    demos = simulate(DemoConfig(layouts=(("procedural", 2), ("synthetic", 4)), scenarios=("static",), steps=25,
                                seed=1, data_dir=datasets_dir), tmp_path / "demos", progress=False)
    subset = load_demonstrations(demos).select(layout_sources=["synthetic"])
    config = TrainConfig(epochs=1, batch_size=128, hidden_size=8, samples_per_epoch=300, device="cpu",
                         out_dir=str(tmp_path / "run"), progress=False)
    result = train(config, subset, fold=0)
    again = evaluate_checkpoint(result.checkpoint, demos, fold=0, layout_source="synthetic", device="cpu")
    assert again["map"] == pytest.approx(result.test_metrics["map"], abs=1e-12)
    with pytest.raises(ValueError, match="A table cell trained on one layout source needs it: --layout-source"):
        evaluate_checkpoint(result.checkpoint, demos, fold=0, device="cpu")


def test_an_emptied_checkpoint_is_trained_again_to_the_same_weights(tiny_demos: Path, tmp_path: Path) -> None:
    """Writes are atomic, so an empty checkpoint.pt is a file emptied by hand: no run, trained
    again from the start (deterministic: the same weights), not refused as corrupt."""
    config = TrainConfig(epochs=1, batch_size=128, hidden_size=8, samples_per_epoch=300, device="cpu",
                         out_dir=str(tmp_path / "run"), progress=False)
    demos = load_demonstrations(tiny_demos, scenario="static")
    first = final_weights(train(config, demos))
    (tmp_path / "run" / "checkpoint.pt").write_bytes(b"")
    again = final_weights(train(config, demos))
    assert all(np.array_equal(first[k], again[k]) for k in first)


def test_cli_train_on_its_default_one_thread_gives_the_same_weights_twice(tiny_demos: Path, tmp_path: Path) -> None:
    """`mgpi train` sets torch's CPU threads (--threads, default 1), so the same command gives
    the same weights, bit for bit; a bad --threads is refused."""
    import torch

    previous = torch.get_num_threads()
    try:
        common = ["--demos", str(tiny_demos), "-J", "2", "-H", "4", "--hidden-size", "8", "--no-progress",
                  "--epochs", "2", "--samples-per-epoch", "512"]
        for name in ("a", "b"):
            assert cli_main(["train", *common, "--out", str(tmp_path / name)]) == 0
            assert torch.get_num_threads() == 1
        a, b = (torch.load(tmp_path / k / "checkpoint.pt", weights_only=True)["state_dict"] for k in "ab")
        assert all(torch.equal(a[key], b[key]) for key in a)
        with pytest.raises(SystemExit):
            cli_main(["train", *common, "--out", str(tmp_path / "c"), "--threads", "0"])
    finally:
        torch.set_num_threads(previous)


def test_more_samples_per_epoch_than_the_demonstrations_hold_draws_each_once(tiny_demos: Path,
                                                                              tmp_path: Path) -> None:
    """An epoch draws every window once at most (DAgger asks for "up to" so many of a growing
    set); the log records the samples that ran."""
    config = TrainConfig(n_neighbours=2, history=4, hidden_size=8, epochs=1, samples_per_epoch=10**9,
                         progress=False, out_dir=str(tmp_path / "run"))
    everything = dataclasses.replace(config, samples_per_epoch=None, out_dir=str(tmp_path / "all"))
    assert train(config, tiny_demos).epoch_log[0]["samples"] == train(everything, tiny_demos).epoch_log[0]["samples"]


def test_demonstrations_of_a_folder_of_layouts_are_files_of_the_demonstration_folder(tmp_path: Path) -> None:
    """A layout source given as a path names its episode files by its last part and a hash of
    the path, not by the path (which would put them in sub-folders), and loads back."""
    import scipy.io

    from mgpi_agent.demonstrations import DemoConfig, simulate

    scene = tmp_path / "my layouts" / "seq"
    scene.mkdir(parents=True)
    frames = np.empty((1, 2), dtype=object)
    frames[0, 0] = np.array([[1, 0.0, 0.0, 0.0], [2, 0.8, 0.0, np.pi], [3, 4.0, 4.0, 1.0]])
    frames[0, 1] = np.array([[1, 0.1, 0.0, 0.0], [2, 0.8, 0.1, np.pi], [3, 4.0, 4.0, 1.0]])
    groups = np.empty((1, 2), dtype=object)
    for k in range(2):
        cell = np.empty((1, 1), dtype=object)
        cell[0, 0] = np.array([[1.0, 2.0]])
        groups[0, k] = cell
    scipy.io.savemat(scene / "features.mat", {"features": frames, "timestamp": np.arange(2.0)})
    scipy.io.savemat(scene / "groundtruth.mat", {"GTgroups": groups, "GTtimestamp": np.arange(2.0)})
    out = tmp_path / "demos"
    simulate(DemoConfig(layouts=((str(tmp_path / "my layouts"), 2),), steps=5, scenarios=("static",)), out,
             progress=False)
    files = sorted(p.relative_to(out).as_posix() for p in out.rglob("*.npz"))
    assert len(files) == 2 and all("/" not in f and f.startswith("ep0000") and "_my-layouts-" in f for f in files)
    assert len(load_demonstrations(out)) == 2


def test_the_split_seed_is_part_of_a_run_only_when_a_fold_uses_it(tiny_demos: Path, tmp_path: Path) -> None:
    config = tiny_train_config(epochs=1, out_dir=str(tmp_path / "all"))
    train(config, tiny_demos)  # every episode: no split
    again = train(dataclasses.replace(config, split_seed=5, epochs=2), tiny_demos)
    assert again.resumed_from_epoch == 1
    older = {"fold": None, "split_seed": 3, "architecture": "mgpi"}  # a version that kept it without a fold
    check_resume(tmp_path, older, {"fold": None, "architecture": "mgpi"})
    folded = dataclasses.replace(config, out_dir=str(tmp_path / "fold"))
    train(folded, tiny_demos, fold=0)
    with pytest.raises(ValueError, match=r"split_seed \(--split-seed\): 0 there, 5 now"):
        train(dataclasses.replace(folded, split_seed=5, epochs=2), tiny_demos, fold=0)
