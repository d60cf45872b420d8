"""envs.metrics: the paired ratios and both failed-task rules, against hand-computed NumPy references."""

from __future__ import annotations

import numpy as np
import pytest

from envs import metrics

NAN = np.nan
# Five tasks: the policy fails task 2, the baseline fails task 3, the baseline's torque is 0 on task 4.
TORQUE = np.array([2.0, 3.0, NAN, 5.0, 1.0])
BASELINE = np.array([4.0, 2.0, 6.0, NAN, 0.0])


def test_drop_rule_is_the_default_and_keeps_the_tasks_both_solve():
    ratios = metrics.paired_ratios(TORQUE, BASELINE)
    np.testing.assert_array_equal(ratios, np.array([2.0 / 4.0, 3.0 / 2.0]))
    np.testing.assert_array_equal(metrics.paired_tasks(TORQUE, BASELINE), [True, True, False, False, False])
    assert metrics.median(ratios) == np.median([0.5, 1.5]) == 1.0


def test_worst_rule_counts_a_failed_task_as_infinite():
    ratios = metrics.paired_ratios(TORQUE, BASELINE, failed="worst")
    np.testing.assert_array_equal(ratios, np.array([0.5, 1.5, np.inf]))
    assert metrics.median(ratios) == np.median([0.5, 1.5, np.inf]) == 1.5
    s = metrics.summarize(ratios)
    assert (s.tasks, s.solved, s.max, s.p90, s.above_one) == (3, 2, np.inf, np.inf, 2)


def test_a_policy_cannot_win_by_failing_under_the_worst_rule():
    baseline = np.array([1.0, 1.0, 1.0, 1.0])
    honest = np.array([0.9, 0.9, 0.9, 0.9])
    quitter = np.array([0.5, NAN, NAN, NAN])  # solves only its easiest task
    assert metrics.median(metrics.paired_ratios(quitter, baseline)) < metrics.median(metrics.paired_ratios(honest, baseline))
    assert metrics.median(metrics.paired_ratios(quitter, baseline, failed="worst")) == np.inf
    assert metrics.median(metrics.paired_ratios(honest, baseline, failed="worst")) == pytest.approx(0.9)


def test_empty_intersection_gives_no_ratio():
    torque, baseline = np.array([1.0, NAN]), np.array([NAN, 2.0])
    assert metrics.paired_ratios(torque, baseline).size == 0
    assert metrics.median(metrics.paired_ratios(torque, baseline)) is None
    assert metrics.summarize([]) == metrics.RatioSummary(0, 0, None, None, None, 0)
    assert metrics.task_ratios({}, {1000: 3.0}).size == 0
    # Under "worst" the baseline's task stays in, as +inf.
    np.testing.assert_array_equal(metrics.task_ratios({}, {1000: 3.0}, failed="worst"), [np.inf])
    assert metrics.ratio_of_medians(np.array([NAN]), np.array([2.0])) is None


def test_ties_median_and_the_tie_at_one():
    ratios = np.array([1.0, 1.0, 2.0, 2.0])  # an even count of tied values
    s = metrics.summarize(ratios)
    assert s.median == np.median(ratios) == 1.5
    assert s.above_one == int(np.sum(np.array([1.0, 1.0, 2.0, 2.0]) > 1.0)) == 2  # a ratio of exactly 1 is not above
    assert s.p90 == np.percentile([1.0, 1.0, 2.0, 2.0], 90)
    assert metrics.median([3.0, 3.0, 3.0]) == 3.0


def test_summary_against_numpy():
    rng = np.random.default_rng(0)
    torque, baseline = rng.uniform(0.5, 2.0, 40), rng.uniform(0.5, 2.0, 40)
    torque[rng.choice(40, 7, replace=False)] = NAN
    both = ~np.isnan(torque)
    reference = torque[both] / baseline[both]
    s = metrics.summarize(metrics.paired_ratios(torque, baseline))
    assert (s.tasks, s.solved) == (33, 33)
    assert s.median == np.median(reference)
    assert s.p90 == np.percentile(reference, 90)
    assert s.max == reference.max()
    assert s.above_one == int(np.sum(reference > 1.0))


def test_task_ratios_align_mappings_by_task():
    policy = {1000: 2.0, 1001: 9.0, None: 1.0}
    baseline = {1000: 4.0, 1002: 1.0, None: 2.0}
    np.testing.assert_array_equal(sorted(metrics.task_ratios(policy, baseline)), sorted([0.5, 0.5]))
    np.testing.assert_array_equal(metrics.task_ratios(policy, baseline, tasks=[1000, 1002], failed="worst"),
                                  [0.5, np.inf])


def test_ratio_of_medians():
    torque, baseline = np.array([1.0, 2.0, 3.0, NAN]), np.array([2.0, NAN, 4.0, 10.0])
    assert metrics.ratio_of_medians(torque, baseline) == np.median([1.0, 2.0, 3.0]) / np.median([2.0, 4.0, 10.0])
    assert metrics.ratio_of_medians(torque, baseline, paired=True) == np.median([1.0, 3.0]) / np.median([2.0, 4.0])


def test_bad_rule_and_misaligned_arrays_are_refused():
    with pytest.raises(ValueError, match="failed must be one of"):
        metrics.paired_ratios(TORQUE, BASELINE, failed="ignore")
    with pytest.raises(ValueError, match="not aligned"):
        metrics.paired_ratios(TORQUE, BASELINE[:3])
