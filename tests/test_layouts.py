"""Layout sources: public data sets, folders, procedural scenes, resolution."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
import scipy.io

from social_party_env.layouts import (
    DATA_ENV_VAR,
    DATASET_SCALES,
    ConcatLayouts,
    DatasetLayouts,
    InMemoryLayouts,
    Layout,
    LayoutSource,
    ProceduralLayouts,
    ProceduralParams,
    make_layout_source,
)
from social_party_env.layouts.statistics import layout_samples, layout_statistics, markdown_table

# reference outputs of GCFF, one file per sequence, pooled like the loaders pool them
REFERENCE_FILES = {
    "synthetic": ("out_Synth.txt",),
    "coffee_break": ("out_CB1.txt", "out_CB2.txt"),
    "cocktail_party": ("out_CP.txt",),
}


# --------------------------------------------------------------------------- helpers


@pytest.fixture(scope="module")
def data_dir() -> Path:
    value = os.environ.get(DATA_ENV_VAR)
    if not value:
        pytest.skip("set SOCIAL_PARTY_DATA to the data sets folder")
    return Path(value)


@pytest.fixture(scope="module")
def reference_dir(data_dir: Path) -> Path:
    from mgpi_agent.groups.gcff_reference import find_reference_dir  # the one lookup rule

    ref = find_reference_dir(data_dir.parent / "reference" / "gcff")
    if ref is None:
        pytest.skip("GCFF reference outputs not found (set SOCIAL_PARTY_REFERENCE)")
    return ref


@pytest.fixture(scope="module")
def real_sources(data_dir: Path) -> dict[str, DatasetLayouts]:
    return {name: DatasetLayouts(name, data_dir) for name in REFERENCE_FILES}


def parse_reference(path: Path) -> list[dict]:
    frames: list[dict] = []
    with path.open() as fh:
        for line in fh:
            tok = line.split()
            if not tok:
                continue
            if tok[0] == "FRAME":
                frames.append({"timestamp": int(tok[2]), "n": int(tok[3]), "P": [], "G": []})
            elif tok[0] == "P":
                frames[-1]["P"].append([float(t) for t in tok[1:]])
            elif tok[0] == "G":
                frames[-1]["G"].append(tuple(int(t) for t in tok[1:]))
    return frames


def cell_row(items: list[np.ndarray]) -> np.ndarray:
    out = np.empty((1, len(items)), dtype=object)
    for i, item in enumerate(items):
        out[0, i] = item
    return out


def write_scene(
    folder: Path,
    frames: list[np.ndarray],
    groups: list[list[list[int]]],
    timestamps: list[int] | None = None,
    gt_timestamps: list[int] | None = None,
) -> Path:
    """A folder in the data sets' format: features rows [id, x, y, theta]."""
    folder.mkdir(parents=True, exist_ok=True)
    ts = np.arange(1, len(frames) + 1) if timestamps is None else np.asarray(timestamps)
    gts = ts[: len(groups)] if gt_timestamps is None else np.asarray(gt_timestamps)
    scipy.io.savemat(
        folder / "features.mat",
        {
            "features": cell_row([np.asarray(f, dtype=np.float64) for f in frames]),
            "timestamp": ts[None],
        },
    )
    gt = [cell_row([np.asarray(g, dtype=np.float64)[None] for g in frame]) for frame in groups]
    scipy.io.savemat(
        folder / "groundtruth.mat", {"GTgroups": cell_row(gt), "GTtimestamp": gts[None]}
    )
    return folder


SCENE = [
    np.array([[1, 0.0, 0.0, 0.0], [2, 0.8, 0.0, np.pi], [3, 3.0, 3.0, 1.0], [4, 5.0, 5.0, 2.0]]),
    np.array([[2, 0.7, 0.1, np.pi], [1, 0.1, 0.0, 0.1], [4, 5.0, 4.0, 2.0]]),
    np.array([[9, 9.0, 9.0, 0.0]]),  # a tracked frame with no annotation
]
SCENE_GROUPS = [[[1, 2]], [[1, 2, 3]]]  # id 3 is annotated in frame 2 but not tracked


# --------------------------------------------------------------------- public data sets


@pytest.mark.datasets
def test_frame_counts_and_names(real_sources: dict[str, DatasetLayouts]) -> None:
    counts = {name: len(src) for name, src in real_sources.items()}
    assert counts == {"synthetic": 100, "coffee_break": 119, "cocktail_party": 320}
    cb = real_sources["coffee_break"]
    assert [len({f.folder for f in cb.frames[:45]}), len({f.folder for f in cb.frames[45:]})] == [
        1,
        1,
    ]
    assert cb.frames[0].folder != cb.frames[45].folder
    for name, src in real_sources.items():
        assert isinstance(src, LayoutSource)
        assert src.scale == DATASET_SCALES[name]
        for k in (0, len(src) - 1):
            layout = src[k]
            assert (layout.source, layout.index) == (name, k)
            assert layout is src[k]  # parsed once, cached
        assert src.max_agents == max(src[k].n_agents for k in range(len(src)))
    with pytest.raises(IndexError):
        real_sources["synthetic"][100]


@pytest.mark.datasets
def test_cocktail_party_missing_ids_are_dropped(real_sources: dict[str, DatasetLayouts]) -> None:
    cp = real_sources["cocktail_party"]
    missing = [(k, f.missing_ids) for k, f in enumerate(cp.frames) if f.missing_ids]
    assert len(missing) == 9 and all(ids == (202,) for _, ids in missing)
    k = missing[0][0]
    layout = cp[k]
    assert 202 not in layout.person_ids.tolist()
    assert any(202 in g for g in cp.annotation(k))


@pytest.mark.datasets
@pytest.mark.parametrize("name", list(REFERENCE_FILES))
def test_matches_gcff_reference(
    name: str, real_sources: dict[str, DatasetLayouts], reference_dir: Path
) -> None:
    src = real_sources[name]
    ref = [fr for f in REFERENCE_FILES[name] for fr in parse_reference(reference_dir / f)]
    assert len(ref) == len(src)
    for k, fr in enumerate(ref):
        layout, frame = src[k], src.frames[k]
        assert frame.timestamp == fr["timestamp"]
        people = np.array(fr["P"]).reshape(-1, 4)
        assert people.shape[0] == fr["n"] == layout.n_agents
        np.testing.assert_array_equal(layout.person_ids, people[:, 0].astype(np.int64))
        # the reference prints 6 decimals in raw units
        np.testing.assert_allclose(layout.positions * src.scale, people[:, 1:3], rtol=0, atol=1e-5)
        np.testing.assert_allclose(layout.orientations, people[:, 3], rtol=0, atol=1e-6)
        # G lines: the annotation verbatim (ids missing from the frame included)
        assert src.annotation(k) == tuple(fr["G"])
        # the layout's groups: the annotation restricted to the people in the frame
        ids = set(layout.person_ids.tolist())
        expected = {frozenset(i for i in g if i in ids) for g in fr["G"]}
        expected = {g for g in expected if len(g) >= 2}
        got = {frozenset(layout.person_ids[g].tolist()) for g in layout.groups(min_size=2)}
        assert got == expected, f"{name} frame {k}"
        grouped = set().union(*expected) if expected else set()
        n_singletons = len(layout.groups()) - len(layout.groups(min_size=2))
        assert n_singletons == len(ids - grouped)


@pytest.mark.datasets
def test_real_pools_three_sets(data_dir: Path) -> None:
    real = make_layout_source("real", data_dir=data_dir)
    assert isinstance(real, ConcatLayouts) and real.name == "real"
    assert len(real) == 539 and real.max_agents == 14
    assert (real[0].source, real[0].index) == ("synthetic", 0)
    assert (real[100].source, real[100].index) == ("coffee_break", 0)
    assert (real[538].source, real[538].index) == ("cocktail_party", 319)
    for name in ("synthetic", "coffee_break", "cocktail_party"):
        assert make_layout_source(name, data_dir=data_dir).name == name


def test_env_variable_and_missing_data_dir(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.delenv(DATA_ENV_VAR, raising=False)
    with pytest.raises(ValueError, match=DATA_ENV_VAR):
        DatasetLayouts("synthetic")
    with pytest.raises(ValueError, match=DATA_ENV_VAR):
        make_layout_source("real")
    monkeypatch.setenv(DATA_ENV_VAR, str(tmp_path / "nowhere"))
    with pytest.raises(FileNotFoundError, match="nowhere"):
        DatasetLayouts("coffee_break")
    monkeypatch.setenv(DATA_ENV_VAR, str(tmp_path))
    with pytest.raises(FileNotFoundError, match="CoffeeBreak"):
        DatasetLayouts("coffee_break")


# ------------------------------------------------------------------ user folders, errors


def test_folder_source(tmp_path: Path) -> None:
    folder = write_scene(tmp_path / "my_party", SCENE, SCENE_GROUPS)
    for arg in (str(folder), folder):
        src = make_layout_source(arg)
        assert isinstance(src, DatasetLayouts)
        assert (src.name, len(src), src.max_agents, src.scale) == ("my_party", 2, 4, 1.0)
    first, second = src[0], src[1]
    np.testing.assert_array_equal(first.person_ids, [1, 2, 3, 4])
    np.testing.assert_allclose(first.positions, SCENE[0][:, 1:3])
    np.testing.assert_allclose(first.orientations, SCENE[0][:, 3])
    assert first.groups() == [[0, 1], [2], [3]]
    # id 3 is annotated but not tracked in frame 2: dropped, the rest stay grouped
    np.testing.assert_array_equal(second.person_ids, [2, 1, 4])
    assert second.groups(min_size=2) == [[0, 1]] and second.n_agents == 3
    assert src.frames[1].missing_ids == (3,)
    assert src.annotation(1) == ((1, 2, 3),)
    with pytest.warns(UserWarning, match="0.00.* m from their nearest neighbour at scale=100 .*suggests metres"):
        scaled = DatasetLayouts(folder, scale=100.0, name="cm")  # metres read as centimetres: said
    np.testing.assert_allclose(scaled[0].positions, SCENE[0][:, 1:3] / 100.0)
    assert scaled[0].source == "cm"
    # a folder of sequences is pooled in sorted order
    write_scene(tmp_path / "both" / "a", SCENE, SCENE_GROUPS)
    write_scene(tmp_path / "both" / "b", SCENE, SCENE_GROUPS[:1])
    assert len(DatasetLayouts(tmp_path / "both")) == 3


def test_timestamps_match_not_order(tmp_path: Path) -> None:
    folder = write_scene(
        tmp_path / "ts",
        SCENE,
        [[[1, 4]], [[1, 2]]],
        timestamps=[10, 20, 30],
        gt_timestamps=[20, 10],
    )
    src = DatasetLayouts(folder)
    assert [f.feature_frame for f in src.frames] == [1, 0]
    np.testing.assert_array_equal(src[0].person_ids, [2, 1, 4])


@pytest.mark.parametrize(
    ("change", "error", "match"),
    [
        ("no_features", FileNotFoundError, "features.mat"),
        ("no_variable", ValueError, "GTtimestamp"),
        ("width", ValueError, "4 columns"),
        ("nan_id", ValueError, "ids \\(column 1\\) must be integers"),
        ("timestamp", ValueError, "no frame in"),
        ("empty_folder", FileNotFoundError, "features.mat"),
        ("duplicate", ValueError, "repeated person ids"),
    ],
)
def test_validation_errors(tmp_path: Path, change: str, error: type, match: str) -> None:
    folder = tmp_path / "bad"
    frames = [f.copy() for f in SCENE]
    if change == "width":
        frames[0] = frames[0][:, :3]
    if change == "nan_id":
        frames[1][0, 0] = np.nan
    if change == "duplicate":
        frames[0][1, 0] = 1
    gts = [1, 7] if change == "timestamp" else None
    write_scene(folder, frames, SCENE_GROUPS, gt_timestamps=gts)
    if change == "no_features":
        (folder / "features.mat").unlink()
    if change == "no_variable":
        scipy.io.savemat(folder / "groundtruth.mat", {"GTgroups": cell_row([])})
    if change == "empty_folder":
        for f in folder.iterdir():
            f.unlink()
    with pytest.raises(error, match=match):
        DatasetLayouts(folder)


def test_a_row_without_position_or_orientation_is_a_person_not_tracked(tmp_path: Path) -> None:
    frames = [f.copy() for f in SCENE]
    frames[1][0, 2] = np.nan  # person 2 lost by the tracker in frame 2 (annotated there)
    frames[0] = np.column_stack([frames[0], np.full(4, np.nan)])  # a body column nobody reads
    frames[0][3, 3] = np.inf  # person 4's head orientation
    src = DatasetLayouts(write_scene(tmp_path / "lost", frames, SCENE_GROUPS))
    first, second = src.all_frames[:2]
    assert first.person_ids.tolist() == [1, 2, 3] and first.untracked_ids == (4,)
    assert second.person_ids.tolist() == [1, 4] and second.untracked_ids == (2,)
    assert second.missing_ids == (2, 3) and second.groups == ((1, 2, 3),)  # the annotation verbatim
    assert np.isfinite(np.stack([f.raw for f in src.all_frames[:1]])).all()
    assert "2 rows in 2 frames have a NaN or infinite position or orientation" in src.describe_skipped()
    with pytest.raises(ValueError, match="person ids"):  # but an id must be an id
        frames[1][1, 0] = np.nan
        DatasetLayouts(write_scene(tmp_path / "no_id", frames, SCENE_GROUPS))


def test_validation_error_names_the_file(tmp_path: Path) -> None:
    frames = [f.copy() for f in SCENE]
    frames[0] = frames[0][:, :3]
    folder = write_scene(tmp_path / "named", frames, SCENE_GROUPS)
    with pytest.raises(ValueError, match=r"named[/\\]features\.mat"):
        DatasetLayouts(folder)
    with pytest.raises(ValueError, match="scale"):
        DatasetLayouts(write_scene(tmp_path / "ok", SCENE, SCENE_GROUPS), scale=0.0)


# --------------------------------------------------------------------------- procedural


def test_procedural_is_deterministic() -> None:
    a, b = ProceduralLayouts(seed=3), ProceduralLayouts(seed=3)
    state = np.random.get_state()[1].copy()
    for k in (5, 0, 9_999, 5):
        la, lb = a[k], b[k]
        np.testing.assert_array_equal(la.positions, lb.positions)
        np.testing.assert_array_equal(la.orientations, lb.orientations)
        np.testing.assert_array_equal(la.group_ids, lb.group_ids)
        assert (la.source, la.index) == ("procedural", k)
    np.testing.assert_array_equal(np.random.get_state()[1], state)  # global state untouched
    assert not np.array_equal(a[1].positions, a[2].positions)
    other = ProceduralLayouts(seed=4)[5]
    assert other.n_agents != a[5].n_agents or not np.allclose(other.positions, a[5].positions)
    assert len(ProceduralLayouts()) == 10_000 and ProceduralLayouts(n_layouts=7).max_agents == 14
    with pytest.raises(IndexError):
        ProceduralLayouts(n_layouts=7)[7]


def test_procedural_invariants() -> None:
    src = ProceduralLayouts(n_layouts=400, seed=1)
    params = src.params
    sizes_seen: set[int] = set()
    people: list[int] = []
    cos_to_centre: list[np.ndarray] = []
    for k in range(len(src)):
        layout = src[k]
        n = layout.n_agents
        people.append(n)
        assert params.min_people <= n <= params.max_people
        d = np.linalg.norm(layout.positions[:, None] - layout.positions[None], axis=-1)
        np.fill_diagonal(d, np.inf)
        assert d.min() >= params.min_distance - 1e-9
        assert layout.positions.min() >= params.margin - 1e-9
        groups = layout.groups()
        sizes = [len(g) for g in groups]
        assert max(sizes) <= len(params.group_size_weights) and max(sizes) >= 2
        sizes_seen.update(sizes)
        for g in layout.groups(min_size=2):
            centre = layout.positions[g].mean(axis=0)
            to_centre = centre - layout.positions[g]
            to_centre /= np.linalg.norm(to_centre, axis=1, keepdims=True)
            cos_to_centre.append((to_centre * layout.gazes[g]).sum(axis=1))
    assert sizes_seen == {1, 2, 3, 4, 5, 6}
    assert set(people) == set(range(5, 15))
    cos = np.concatenate(cos_to_centre)
    assert cos.mean() > 0.6  # members face their o-space on average
    assert (cos > 0).mean() > 0.85


def test_procedural_params_validation() -> None:
    with pytest.raises(ValueError, match="min_people"):
        ProceduralParams(min_people=9, max_people=8)
    with pytest.raises(ValueError, match="group_size_weights"):
        ProceduralParams(group_size_weights=(0.0, 0.0))
    small = ProceduralLayouts(n_layouts=20, params=ProceduralParams(min_people=2, max_people=3))
    assert small.max_agents == 3
    assert all(2 <= small[k].n_agents <= 3 for k in range(20))
    # generation speed is measured by benchmarks/bench_layouts.py, not asserted here


# ------------------------------------------------------------------------- resolution


def test_make_layout_source_resolution(tmp_path: Path) -> None:
    default = make_layout_source()
    assert isinstance(default, ProceduralLayouts) and default.name == "procedural"
    assert isinstance(make_layout_source(None), ProceduralLayouts)
    seeded = make_layout_source("procedural", seed=7)
    np.testing.assert_array_equal(seeded[0].positions, ProceduralLayouts(seed=7)[0].positions)
    layout = Layout(np.array([[0.0, 0.0], [1.0, 0.0]]), np.array([0.0, np.pi]), np.array([0, 0]))
    mem = make_layout_source([layout, layout])
    assert isinstance(mem, InMemoryLayouts) and len(mem) == 2
    assert len(make_layout_source(layout)) == 1
    assert make_layout_source(mem) is mem
    with pytest.raises(ValueError) as info:
        make_layout_source("coffee")
    for name in ("procedural", "synthetic", "coffee_break", "cocktail_party", "real"):
        assert name in str(info.value)
    with pytest.raises(ValueError):
        make_layout_source([])
    with pytest.raises(TypeError):
        make_layout_source(42)  # type: ignore[arg-type]
    with pytest.raises(FileNotFoundError):
        make_layout_source(str(tmp_path / "no_such_folder"))


# ------------------------------------------------------------------------- statistics


def test_layout_statistics_on_a_known_scene() -> None:
    # a vis-a-vis pair 1 m apart facing each other, and a singleton 3 m away
    layout = Layout(
        np.array([[0.0, 0.0], [1.0, 0.0], [4.0, 0.0]]),
        np.array([0.0, np.pi, 1.0]),
        np.array([0, 0, 1]),
    )
    s = layout_samples(layout)
    np.testing.assert_allclose(s["pair_distance"], [1.0])
    np.testing.assert_allclose(s["within_group_nearest"], [1.0, 1.0])
    np.testing.assert_allclose(s["ospace_radius"], [0.5, 0.5])
    np.testing.assert_allclose(s["facing_angle"], [0.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(np.sort(s["between_group_nearest"]), [3.0, 3.0, 4.0])
    stats = layout_statistics(InMemoryLayouts([layout], name="toy"))
    assert stats["group_size_hist"] == {1: 0.5, 2: 0.5}
    assert stats["people_per_scene"] == {"min": 3, "mean": 3.0, "max": 3}
    table = markdown_table([stats, layout_statistics(ProceduralLayouts(n_layouts=50), 20)])
    assert "| statistic | toy | procedural |" in table


def test_a_layout_owns_read_only_copies_of_its_arrays() -> None:
    """Layouts built from one reused buffer stay different layouts, and nothing can change a
    layout after the env has it (``source[k]`` is the same layout every time)."""
    rng = np.random.default_rng(0)
    positions, orientations, layouts = np.zeros((4, 2)), np.zeros(4), []
    for _ in range(3):
        positions[:] = rng.uniform(0, 5, (4, 2))
        orientations[:] = rng.uniform(-3, 3, 4)
        layouts.append(Layout(positions, orientations, [0, 0, 1, 1]))
    assert not np.array_equal(layouts[0].positions, layouts[2].positions)
    assert not np.shares_memory(layouts[2].positions, positions)
    for name in ("positions", "orientations", "group_ids", "person_ids"):
        with pytest.raises(ValueError, match="read-only"):
            getattr(layouts[0], name)[0] = 1


def test_group_ids_are_whole_numbers_names_or_minus_one_for_no_group() -> None:
    positions = np.array([[0, 0], [0.9, 0], [5, 5], [9, 1.0]])
    assert Layout(positions, np.zeros(4), [0, 0, -1, -1]).groups() == [[0, 1], [2], [3]]
    assert Layout(positions, np.zeros(4), [7.0, 7.0, -1, 2.0]).groups() == [[0, 1], [2], [3]]
    assert Layout(positions, np.zeros(4), ["b", "b", "a", "c"]).group_ids.tolist() == [0, 0, 1, 2]
    for bad in ([0, 0, np.nan, np.nan], [0, 0.5, 1, 1], [0, 0, np.inf, 1]):
        with pytest.raises(ValueError, match=r"custom\[0\]: group_ids must be whole numbers"):
            Layout(positions, np.zeros(4), bad)
    with pytest.raises(ValueError, match="person_ids must be whole numbers"):
        Layout(positions, np.zeros(4), [0, 0, 1, 1], person_ids=[1.7, 2, 3, 4])
    with pytest.raises(ValueError, match=r"person_ids must be distinct; repeated: \[1\]"):
        Layout(positions, np.zeros(4), [0, 0, 1, 1], person_ids=[1, 1, 2, 3])


def test_layouts_given_as_a_list_are_named_by_their_place_in_it() -> None:
    from social_party_env.layouts.source import InMemoryLayouts

    people = np.array([[0.0, 0.0], [0.8, 0.0]])
    source = InMemoryLayouts([Layout(people, np.zeros(2), [0, 0]), Layout(people, np.zeros(2), [0, 0]),
                              Layout(people, np.zeros(2), [0, 0], source="mine", index=7)])
    assert [(source[k].source, source[k].index) for k in range(3)] == [("custom", 0), ("custom", 1), ("mine", 7)]
    from social_party_env import social_party_v0

    env = social_party_v0.parallel_env(layouts=[source[k] for k in range(2)])
    env.reset(seed=0, options={"layout": 1})
    assert (env.layout.index, env.layout_index) == (1, 1)


def test_a_folder_in_other_units_is_told_its_scale_and_auto_reads_it(tmp_path: Path) -> None:
    """A folder in centimetres (or pixels) read as metres: a warning and the env's refusal
    both name the scale its spacing suggests; scale='auto' reads it; every path that runs
    layouts (rollouts, demonstrations) refuses it as the env does."""
    import warnings

    from mgpi_agent.demonstrations import DemoConfig, simulate
    from mgpi_agent.rollout import rollout
    from social_party_env import social_party_v0
    from social_party_env.layouts.units import spacing_scale

    folder = tmp_path / "cm"
    write_scene(folder, [np.column_stack([f[:, 0], f[:, 1:3] * 100, f[:, 3]]) for f in SCENE], SCENE_GROUPS)
    with pytest.warns(UserWarning, match="its spacing suggests centimetres: DatasetLayouts\\(path, scale=100\\)"):
        DatasetLayouts(folder)
    pixels = tmp_path / "px"
    write_scene(pixels, [np.column_stack([f[:, 0], f[:, 1:3] * 337, f[:, 3]]) for f in SCENE], SCENE_GROUPS)
    with pytest.warns(UserWarning, match="scale='auto' reads it from the spacing"):
        DatasetLayouts(pixels)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # read right: nothing to say
        auto = DatasetLayouts(pixels, scale="auto")
        assert DatasetLayouts(folder, scale=100).scale == 100.0
        assert DatasetLayouts(folder, check_units=False).scale == 1.0  # a reader that chooses the units itself
    assert auto.scale == spacing_scale(auto.raw_spacing) and 0.3 < auto.raw_spacing / auto.scale < 1.5
    for bad in ("metres", -1.0, 0, float("nan"), True):
        with pytest.raises(ValueError, match="units per metre \\(a positive number\\) or 'auto'"):
            DatasetLayouts(folder, scale=bad)
    big = tmp_path / "big"  # people 30 m apart once read in metres: refused, and told the scale
    write_scene(big, [np.column_stack([f[:, 0], f[:, 1:3] * 100 + [[0, 0], [3000, 0], [0, 30], [3000, 30]][: len(f)],
                                       f[:, 3]]) for f in SCENE], SCENE_GROUPS)
    with pytest.warns(UserWarning), pytest.raises(ValueError, match="spans .* m.*its spacing suggests"):
        social_party_v0.parallel_env(layouts=str(big))
    with pytest.warns(UserWarning), pytest.raises(ValueError, match="spans .* m"):
        rollout("expert", {"layouts": str(big), "max_cycles": 5}, episodes=1)
    with pytest.warns(UserWarning), pytest.raises(ValueError, match="spans .* m"):
        simulate(DemoConfig(layouts=((str(big), 1),), steps=5, scenarios=("static",)), tmp_path / "demos")


def test_a_folder_source_string_carries_its_scale_to_the_env_the_cli_and_the_demonstrations(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """``"FOLDER@100"`` reads a folder in centimetres as ``DatasetLayouts(FOLDER, scale=100)``
    wherever a layout source string goes: the env, ``mgpi simulate --layouts`` (whose
    episodes record the string, so a replay reads the same layouts) and the refusals."""
    from mgpi_agent.cli import main as cli_main
    from mgpi_agent.demonstrations import load_demonstrations
    from social_party_env import social_party_v0
    from social_party_env.layouts import make_layout_source, split_folder_scale

    folder = tmp_path / "cm"
    write_scene(folder, [np.column_stack([f[:, 0], f[:, 1:3] * 100, f[:, 3]]) for f in SCENE], SCENE_GROUPS)
    metres = DatasetLayouts(write_scene(tmp_path / "m", SCENE, SCENE_GROUPS))
    source = make_layout_source(f"{folder}@100")
    assert isinstance(source, DatasetLayouts) and source.scale == 100.0
    np.testing.assert_allclose(source[0].positions, metres[0].positions)
    assert make_layout_source(f"{folder}@auto").scale == pytest.approx(100.0, rel=0.6)
    assert split_folder_scale("a@b/c") == ("a@b/c", None)  # an "@" inside the path
    assert split_folder_scale(str(folder)) == (str(folder), None)
    at_folder = tmp_path / "x@2"  # an existing folder whose own name ends in "@2" stays a folder
    at_folder.mkdir()
    assert split_folder_scale(str(at_folder)) == (str(at_folder), None)
    for bad in ("cm", "0", "-3", "nan", "inf"):
        with pytest.raises(ValueError, match="after '@' give the folder's units per metre"):
            make_layout_source(f"{folder}@{bad}")
    env = social_party_v0.parallel_env(layouts=f"{folder}@100")
    env.reset(seed=0)
    assert env.layout.positions.max() < 10
    assert cli_main(["simulate", "--out", str(tmp_path / "demos"), "--layouts", f"{folder}@100:2", "procedural:1",
                     "--scenarios", "static", "--steps", "20", "--no-progress"]) == 0
    episodes = load_demonstrations(tmp_path / "demos").episodes
    assert [(e.layout_source, e.layout_index) for e in episodes] == [(f"{folder}@100", 0), (f"{folder}@100", 1),
                                                                     ("procedural", 0)]
    capsys.readouterr()
    with pytest.raises(SystemExit):
        cli_main(["simulate", "--out", str(tmp_path / "bad"), "--layouts", f"{folder}:0"])
    assert "ask for at least 1 layout" in capsys.readouterr().err
