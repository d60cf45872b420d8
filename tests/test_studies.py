"""The one-off studies: the DME sweep, its selection rule, the alignment study, the gain tuner."""

from __future__ import annotations

import csv
import math

import gymnasium as gym
import numpy as np
import pytest

from envs.tasks import planar_forward_kinematics
from policies import unwrap
from studies import dme_alignment, dme_sweep, tune_gains


def _row(policy="dme", gain=0.01, mu=0.1, ratio=1.0, kept=0.6, ok=20, tasks=20, task_set="validation"):
    return {"task_set": task_set, "policy": policy, "gain": gain, "h_damping": mu, "median_ratio": ratio,
            "kept_fraction": kept, "successes": ok, "tasks": tasks}


def test_rule_picks_the_lowest_ratio_that_keeps_half_the_law_and_solves_every_task():
    rows = [_row(mu=1.0, ratio=0.99, kept=0.02),  # best ratio, but the law is switched off
            _row(mu=0.01, ratio=0.95, ok=19),  # fails a task pinv solves
            _row(gain=0.1, mu=0.1, ratio=1.30), _row(gain=0.01, mu=0.1, ratio=1.20),
            _row(gain=0.01, mu=0.1, ratio=0.5, task_set="reference"),  # never chosen on the reference task
            _row(policy="dme-hold", gain=0.0, mu=0.1, ratio=1.25)]
    assert dme_sweep.choose(rows, "dme") == (0.01, 0.1)
    assert dme_sweep.choose(rows, "dme-hold") == (0.0, 0.1)
    assert dme_sweep.choose(rows, "dme", min_kept=0.9) is None


def test_sweep_writes_its_table_and_heatmap(tmp_path, capsys):
    out = tmp_path / "dme"
    assert dme_sweep.main(["--seeds", "0-1", "--gains", "0,0.01", "--dampings", "0.1,1", "--out", str(out),
                           "--quiet"]) == 0
    with open(out / dme_sweep.CSV_FILE) as f:
        rows = list(csv.DictReader(f))
    assert tuple(rows[0]) == dme_sweep.COLUMNS
    # pinv plus 2 gains × 2 dampings, on the reference task and the validation set
    assert len(rows) == 2 * (1 + 2 * 2)
    for row in rows:
        assert int(row["tasks"]) == (1 if row["task_set"] == "reference" else 2)
        if row["policy"] != "pinv":
            s, mu = float(row["median_s"]), float(row["h_damping"])
            assert float(row["kept_fraction"]) == pytest.approx(s**2 / (s**2 + mu**2), rel=1e-4)
            assert float(row["mean_abs_nu"]) > 0.0
    pinv = [r for r in rows if r["policy"] == "pinv"]
    assert all(float(r["median_ratio"]) == 1.0 and float(r["mean_abs_nu"]) == 0.0 for r in pinv)
    # μ = 1 keeps a few percent of the law at most, μ = 0.1 far more
    kept = {float(r["h_damping"]): float(r["kept_fraction"]) for r in rows
            if r["task_set"] == "validation" and r["policy"] == "dme"}
    assert kept[1.0] < 0.05 < 0.3 < kept[0.1]
    assert (out / dme_sweep.FIGURE_FILE).read_bytes().startswith(b"\x89PNG")
    printed = capsys.readouterr().out
    assert "chosen dme:" in printed and "chosen dme-hold:" in printed


@pytest.mark.parametrize("module, args", [
    (dme_sweep, ["--seeds", "1000-1003"]),
    (dme_sweep, ["--seeds", "10000"]),
    (dme_sweep, ["--seeds", "3-1"]),
    (dme_sweep, ["--dampings", "0,0.1"]),
    (dme_sweep, ["--gains", "x"]),
    (tune_gains, ["--seeds", "999-1000"]),
    (dme_alignment, ["--seeds", "0-1"]),
    (dme_alignment, ["--starts", "1"]),
])
def test_studies_refuse_bad_input_with_exit_status_2(module, args, capsys):
    with pytest.raises(SystemExit) as exc:
        module.main(args)
    assert exc.value.code == 2
    assert "error:" in capsys.readouterr().err


def test_self_motion_family_keeps_the_hand_start():
    env = gym.make("SpaceManipulator-v0")
    env.reset()
    base = unwrap(env)
    task, lengths = base.task, base.params.link_lengths
    mount = task.start - planar_forward_kinematics(task.q0, np.zeros(2), lengths)
    family = dme_alignment.self_motion_family(task.q0, mount, lengths, 36)
    assert len(family) > 10 and {elbow for _, elbow, _ in family} == {-1, 1}
    for _, _, q in family:
        assert planar_forward_kinematics(q, mount, lengths) == pytest.approx(task.start, abs=1e-9)
    # the paper's start is a member (ψ = its own link-3 angle, elbow down)
    assert any(np.allclose(q, task.q0, atol=1e-9) for _, _, q in family)
    psi = {round(math.degrees(p), 6) for p, _, _ in family}
    assert len(psi) == len(family) // 2


def test_alignment_study_writes_both_figures(tmp_path, capsys):
    assert dme_alignment.main(["--seeds", "0-2", "--starts", "6", "--out", str(tmp_path), "--quiet"]) == 0
    for name in (dme_alignment.EVAL_FIGURE, dme_alignment.START_FIGURE):
        assert (tmp_path / name).read_bytes().startswith(b"\x89PNG")
    with open(tmp_path / dme_alignment.EVAL_CSV) as f:
        tasks = list(csv.DictReader(f))
    assert [int(r["seed"]) for r in tasks] == [0, 1, 2]
    assert all(0.0 <= float(r["initial_deviation_deg"]) <= 90.0 for r in tasks)
    with open(tmp_path / dme_alignment.START_CSV) as f:
        starts = list(csv.DictReader(f))
    reference = [r for r in starts if float(r["ratio_to_reference_start"]) == pytest.approx(1.0, abs=1e-9)]
    assert reference, "the paper's own start is among the starts, at ratio 1"
    assert "paper's start" in capsys.readouterr().out
