"""Metrics on tiny inputs whose answers were worked out by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mgpi_agent.rollout import stats_distance, trajectory_stats
from social_party_env.core import Action

S, L, D, SA, WA, R, M = (int(a) for a in Action)

# --------------------------------------------------------------------------- classification

PROBS = np.array(
    [
        [0.9, 0.05, 0.05, 0.0],
        [0.6, 0.3, 0.1, 0.0],
        [0.3, 0.6, 0.1, 0.0],
        [0.1, 0.2, 0.7, 0.0],
    ]
)
TARGETS = np.array([0, 1, 0, 2])  # action 3 never demonstrated


def test_classification_metrics_by_hand() -> None:
    pytest.importorskip("sklearn")
    from mgpi_agent.metrics import classification_metrics

    expert = np.array([[0.5, 0.5, 0, 0], [0.25, 0.75, 0, 0], [1, 0, 0, 0], [0, 0, 1, 0]])
    got = classification_metrics(PROBS, TARGETS, 4, expert_probs=expert)
    # action 0: positives ranked 1st and 3rd -> (1/1 + 2/3) / 2; action 1: ranked 2nd -> 1/2;
    # action 2: ranked 1st -> 1; action 3: no positive, left out of the mean
    assert got["average_precision"][:3] == pytest.approx([5 / 6, 1 / 2, 1.0])
    assert got["average_precision"][3] is None
    assert got["map"] == pytest.approx((5 / 6 + 1 / 2 + 1) / 3)
    assert got["cross_entropy"] == pytest.approx(-(math.log(0.9) + 2 * math.log(0.3) + math.log(0.7)) / 4)
    assert got["accuracy"] == pytest.approx(0.5)  # arg-max 0, 0, 1, 2
    assert got["confusion"] == [[1, 1, 0, 0], [1, 0, 0, 0], [0, 0, 1, 0], [0, 0, 0, 0]]
    assert got["n_samples"] == 4
    expert_ce = -(math.log(0.5) + math.log(0.75) + 0 + 0) / 4
    assert got["expert_cross_entropy"] == pytest.approx(expert_ce)
    assert got["gap_to_expert"] == pytest.approx(got["cross_entropy"] - expert_ce)


def test_classification_metrics_types_and_empty_input() -> None:
    pytest.importorskip("sklearn")
    import warnings

    from mgpi_agent.metrics import classification_metrics

    # targets read back from JSON are floats: they are still action indices
    got = classification_metrics(PROBS, [0.0, 1.0, 0.0, 2.0], 4)
    assert got["accuracy"] == pytest.approx(0.5)
    # the first three: arg-max 0, 0, 1 against 0, 1, 0 (0.5 above is also 1 - 0.5)
    assert classification_metrics(PROBS[:3], TARGETS[:3], 4)["accuracy"] == pytest.approx(1 / 3)
    assert all(type(count) is int for row in got["confusion"] for count in row)  # JSON-ready counts
    with warnings.catch_warnings():  # the mean of no sample
        warnings.simplefilter("ignore", RuntimeWarning)
        empty = classification_metrics(np.zeros((0, 3)), np.zeros(0), 3)
    assert math.isnan(empty["map"]) and empty["average_precision"] == [None, None, None]
    assert empty["n_samples"] == 0 and empty["confusion"] == [[0] * 3] * 3


def test_zero_probability_of_the_target_is_finite() -> None:
    pytest.importorskip("sklearn")
    from mgpi_agent.metrics import classification_metrics

    got = classification_metrics(np.array([[1.0, 0.0], [0.5, 0.5]]), np.array([1, 1]), 2)
    assert got["cross_entropy"] == pytest.approx((-math.log(1e-12) - math.log(0.5)) / 2)
    assert "expert_cross_entropy" not in got


# --------------------------------------------------------------------------- rollout statistics

#            t = 0  1  2  3   4   5  6
CONVERSATION = np.array(
    [
        [L, S, S, S, SA, SA, L],  # a complete turn of 3 steps handed over, addressing for 2
        [L, L, L, L, L, R, S],  # a turn cut by the end of the episode
        [S, L, L, D, D, L, L],  # a turn cut by the start
    ]
).T  # (T+1, n)


def test_trajectory_stats_by_hand() -> None:
    stats = trajectory_stats([{"actions": CONVERSATION, "group_ids": np.zeros_like(CONVERSATION)}], 7)
    assert stats["samples"] == 18  # steps 1..6 of 3 people
    assert stats["action_counts"] == [4, 9, 2, 2, 0, 1, 0]
    counts = stats["action_counts"] + [c for row in stats["transition_counts"] for c in row]
    assert all(type(c) is int for c in counts)  # JSON-ready counts, not 4.0
    np.testing.assert_allclose(stats["action_frequencies"], np.array([4, 9, 2, 2, 0, 1, 0]) / 18)
    # talkers per step 1..6: 1, 1, 1, 1, 2 (addresser and responder), 1
    assert stats["group_steps"] == 6
    assert stats["one_talker_fraction"] == pytest.approx(5 / 6)
    assert stats["no_talker_fraction"] == 0
    assert stats["many_talkers_fraction"] == pytest.approx(1 / 6)
    assert stats["one_talker_fraction_by_group_size"] == {"3": pytest.approx(5 / 6)}
    assert (stats["turns"], stats["mean_turn_length"]) == (1, 3.0)
    assert (stats["addressing_runs"], stats["mean_response_delay"]) == (1, 2.0)
    assert stats["moves_per_episode"] == 0 and stats["joins_per_episode"] == 0
    # leaving SPEAKING: S->S twice, S->STRONGLY_ADDRESSING, S->L (person 2 at step 0)
    np.testing.assert_allclose(stats["transitions"][S], [0.5, 0.25, 0, 0.25, 0, 0, 0])
    assert stats["transition_counts"][SA] == [0, 1, 0, 1, 0, 0, 0]
    assert stats["transitions"][M] == [0.0] * 7  # never left: a zero row, not NaN
    assert stats["transitions"][R] == [1.0, 0, 0, 0, 0, 0, 0]  # left once, to SPEAKING
    assert stats["action_names"] == ["speaking", "listening", "distracted", "strongly_addressing",
                                     "weakly_addressing", "responding", "moving"]
    as_floats = trajectory_stats([{"actions": CONVERSATION.astype(float), "group_ids": np.zeros((7, 3))}], 7)
    assert as_floats == stats  # values read back from JSON are floats


def test_moves_joins_and_runs_cut_by_the_start() -> None:
    actions = np.array(
        [
            [D, M, L, L],  # walks from step 1, joins group 1 at step 2
            [M, M, M, M],  # already walking at step 0: not a move started here
            [D, D, D, M],  # starts walking at step 3
            [S, SA, SA, L],  # a turn cut by the start, handed over; then addressing for 2 steps
        ]
    ).T
    groups = np.array([[0, 0, 1, 1], [1, 1, 1, 1], [2, 2, 2, 2], [3, 3, 3, 3]]).T
    stats = trajectory_stats([{"actions": actions, "group_ids": groups}], 7)
    assert stats["action_counts"] == [0, 3, 2, 2, 0, 0, 5]
    assert (stats["moves_per_episode"], stats["joins_per_episode"]) == (2.0, 1.0)
    assert (stats["turns"], stats["mean_turn_length"]) == (0, None)
    assert (stats["addressing_runs"], stats["mean_response_delay"]) == (1, 2.0)
    # nobody ever has another participant in their group: no step is scored
    assert stats["group_steps"] == 0
    assert stats["one_talker_fraction"] is None and stats["no_talker_fraction"] is None
    assert stats["many_talkers_fraction"] is None and stats["one_talker_fraction_by_group_size"] == {}
    static = trajectory_stats([{"actions": np.array([[L], [S]]), "group_ids": np.zeros((2, 1))}], 6)
    assert static["action_frequencies"] == [1.0, 0, 0, 0, 0, 0] and len(static["action_names"]) == 6


def test_moves_joins_and_groups_too_small_to_score() -> None:
    actions = np.array([[D, M, M, L], [D, D, D, D], [D, D, D, D]]).T
    groups = np.array([[0, 0, 0, 1], [1, 1, 1, 1], [2, 2, 2, 2]]).T  # person 0 walks to person 1
    moving = {"actions": actions, "group_ids": groups}
    still = {"actions": CONVERSATION, "group_ids": np.zeros_like(CONVERSATION)}
    stats = trajectory_stats([moving, still], 7, rewards=[0.25, 0.75])
    assert stats["episodes"] == 2
    assert stats["moves_per_episode"] == 0.5 and stats["joins_per_episode"] == 0.5
    # in the moving episode only step 3 has a group of two participants (0 and 1), with no talker
    assert stats["group_steps"] == 7
    assert stats["no_talker_fraction"] == pytest.approx(1 / 7)
    assert stats["one_talker_fraction"] == pytest.approx(5 / 7)
    assert stats["mean_expert_reward"] == pytest.approx(0.5)
    # by group size: the moving episode's one pair-step (no talker), the conversation's six 3-steps
    assert stats["one_talker_fraction_by_group_size"] == {"2": 0.0, "3": pytest.approx(5 / 6)}
    alone = trajectory_stats([moving], 7)
    assert alone["turns"] == 0 and alone["mean_turn_length"] is None and alone["mean_response_delay"] is None
    assert alone["one_talker_fraction"] == 0 and alone["many_talkers_fraction"] == 0


def test_trajectory_stats_needs_an_episode() -> None:
    with pytest.raises(ValueError, match="^trajectory_stats needs at least one episode$"):
        trajectory_stats([], 7)


def test_stats_distance_by_hand() -> None:
    a = {
        "action_frequencies": [0.5, 0.5, 0.0],
        "transitions": [[1, 0, 0], [0.5, 0.5, 0], [0, 0, 0]],
        "transition_counts": [[2, 0, 0], [1, 1, 0], [0, 0, 0]],
        "turn_length_counts": [0, 2, 2], "response_delay_counts": [1, 0],
        "group_size_distribution": [[1.0, 0.0], [0.5, 0.5]],
    }
    b = {
        "action_frequencies": [0.25, 0.25, 0.5],
        "transitions": [[0, 1, 0], [0.5, 0.5, 0], [0, 0, 1]],
        "transition_counts": [[0, 3, 0], [2, 2, 0], [0, 0, 1]],
        "turn_length_counts": [0, 4, 0], "response_delay_counts": [1, 0],
        "group_size_distribution": [[0.0, 1.0], [0.5, 0.5]],
    }
    got = stats_distance(a, b)
    assert got["action_tv"] == pytest.approx(0.5)
    # turn lengths 50/50 against all at the first: TV 0.5; delays equal; group sizes (1 + 0) / 2
    assert got["turn_length_tv"] == pytest.approx(0.5) and got["response_delay_tv"] == 0
    assert got["group_size_tv"] == pytest.approx(0.5)
    # rows 0 (TV 1) and 1 (TV 0) are compared; row 2 is never left in a
    assert got["transition_tv"] == pytest.approx(0.5)
    assert got["transition_tv_per_action"] == [1.0, 0.0, None]
    assert got["transition_rows_compared"] == 2
    assert stats_distance(a, a)["action_tv"] == 0 and stats_distance(a, a)["transition_tv"] == 0
    # one-step rows count; a row left in only one of the two is not compared
    c = {**a, "transition_counts": [[1, 0, 0], [1, 1, 0], [0, 0, 0]]}
    d = {**b, "transitions": [[0, 1, 0], [0, 0, 0], [0, 0, 1]], "transition_counts": [[0, 1, 0], [0, 0, 0], [0, 0, 1]]}
    one = stats_distance(c, d)
    assert (one["transition_tv"], one["transition_tv_per_action"], one["transition_rows_compared"]) == (1.0, [1.0, None, None], 1)
    never = {**a, "transition_counts": [[0] * 3] * 3}
    assert stats_distance(never, b)["transition_tv"] is None


def test_stats_distance_refuses_different_action_sets() -> None:
    a = {"action_frequencies": [1.0, 0.0], "transitions": [[1, 0], [0, 0]], "transition_counts": [[1, 0], [0, 0]]}
    b = {"action_frequencies": [1.0, 0.0, 0.0], "transitions": [[0] * 3] * 3, "transition_counts": [[0] * 3] * 3}
    with pytest.raises(ValueError, match="2 vs 3 actions"):
        stats_distance(a, b)


# --------------------------------------------------------------------------- group detection F1


def test_group_scores_by_hand() -> None:
    from mgpi_agent.groups.metric import (
        GroupScores,
        frame_precision_recall,
        match_matrix,
        score_datasets,
        score_frames,
    )

    # three detected pairs, one true pair: P = 1/3, R = 1
    assert frame_precision_recall([[1, 2], [3, 4], [5, 6]], [[1, 2]]) == pytest.approx((1 / 3, 1.0))
    assert frame_precision_recall([[1, 2]], [[1, 2], [3, 4], [5, 6]]) == pytest.approx((1.0, 1 / 3))
    # nothing matches: P = R = 0 and F1 is 0, not a division by zero
    none = score_frames([[[1, 2]]], [[[3, 4]]])
    assert (none.precision, none.recall, none.f1) == (0.0, 0.0, 0.0)
    # 2 of 3 shared: a match at T = 2/3 only, passed down by score_frames and score_datasets
    detected, truth = [[[1, 2, 9]]], [[[1, 2, 3]]]
    assert score_frames(detected, truth, 2 / 3).f1 == 1.0 and score_frames(detected, truth).f1 == 0.0
    both = score_datasets({"a": detected, "b": [[[1, 2]], [[5, 6]]]}, {"a": truth, "b": [[[1, 2]], [[7, 8]]]}, 2 / 3)
    # b: frame 1 (1, 1), frame 2 (0, 0) -> P = R = F1 = 0.5; a: 1, 1, 1
    assert both.per_dataset["b"].precision == 0.5 and both.per_dataset["a"].f1 == 1.0
    assert (both.mean.precision, both.mean.recall, both.mean.f1, both.mean.n_frames) == (0.75, 0.75, 0.75, 3)
    empty = match_matrix([], [frozenset({1, 2})], 1.0)
    assert empty.shape == (0, 1) and empty.dtype == bool
    assert GroupScores(0.5, 0.25, 1 / 3, 2).as_row() == ("0.500", "0.250", "0.333")
    assert GroupScores(0.5, 0.25, 1 / 3, 2).as_row(1) == ("0.5", "0.2", "0.3")


def test_group_scores_refuse_empty_inputs() -> None:
    from mgpi_agent.groups.metric import score_datasets, score_frames

    with pytest.raises(ValueError, match=r"^score_frames needs at least one frame$"):
        score_frames([], [])
    with pytest.raises(ValueError, match=r"^score_datasets needs at least one data set$"):
        score_datasets({}, {})
