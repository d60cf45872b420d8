"""The one-off studies: the DME sweep, its selection rule and heatmap, the alignment study, the gain tuner."""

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


def _grid_rows(ratios: dict[tuple[float, float], float], task_set: str) -> list[dict]:
    """pinv and one row per (gain, μ) → ratio of ``task_set``, every CSV column filled."""
    pinv = {"task_set": task_set, "policy": "pinv", "gain": math.nan, "h_damping": math.nan, "tasks": 20,
            "successes": 20, "median_ratio": 1.0, "p10_ratio": 1.0, "best_ratio": 1.0, "final_deviation_deg": 52.0,
            "mean_deviation_deg": 42.0, "mean_abs_nu": 0.0, "median_s": 0.13, "kept_fraction": math.nan,
            "chosen": False}
    rows = [pinv]
    for (gain, mu), ratio in ratios.items():
        rows.append({**pinv, "policy": "dme-hold" if gain == 0 else "dme", "gain": gain, "h_damping": mu,
                     "successes": 20 if math.isfinite(ratio) else 19, "median_ratio": ratio, "p10_ratio": ratio,
                     "best_ratio": ratio, "final_deviation_deg": 30.0 + 100 * gain, "mean_abs_nu": 0.1 * gain,
                     "kept_fraction": 0.13**2 / (0.13**2 + mu**2)})
    return rows


RATIOS = {(0.0, 0.1): 0.888, (0.0, 1.0): 1.004, (0.1, 0.1): 3.521, (0.1, 1.0): 1.02,
          (0.3, 0.1): 111.82, (0.3, 1.0): math.inf}


def test_ratio_colour_scale_is_logarithmic_about_1_and_spans_the_data():
    norm = dme_sweep.ratio_norm(np.array([0.5, 1.3, 111.8, math.inf, math.nan]))
    assert (norm.vmin, norm.vmax) == (0.5, 111.8)
    assert norm(1.0) == pytest.approx(0.5)
    assert norm(math.sqrt(111.8)) == pytest.approx(0.75) and norm(math.sqrt(0.5)) == pytest.approx(0.25)
    narrow = dme_sweep.ratio_norm(np.array([1.01, 1.1]))  # widened to ±25 % of pinv
    assert (narrow.vmin, narrow.vmax) == dme_sweep.RATIO_SPAN
    ticks = dme_sweep.ratio_ticks(norm)
    assert {1.0, 10.0, 100.0} <= set(ticks) and min(np.diff([norm(t) for t in ticks])) >= dme_sweep.TICK_GAP


def test_heatmap_spans_every_ratio_and_boxes_its_three_digit_texts():
    rows = [r for task_set in ("reference", "validation") for r in _grid_rows(RATIOS, task_set)]
    fig = dme_sweep.heatmap_figure(rows)
    ratio_panel = fig.axes[0]
    norm = ratio_panel.images[0].norm
    assert norm.vmin == 0.8 and norm.vmax == 111.82  # 0.888 inside the ±25 % floor; ∞ drawn at the top
    assert norm(math.sqrt(111.82)) == pytest.approx(0.75)
    texts = {t.get_text() for t in ratio_panel.texts}
    assert {"0.888", "1.00", "3.52", "112", "∞\n19/20 ok"} <= texts
    assert all(t.get_bbox_patch() is not None for ax in fig.axes[:4] for t in ax.texts)
    assert "log" in fig.axes[4].get_ylabel()  # the colour bars follow the four panels


def test_plot_only_redraws_the_heatmap_from_the_csv_without_sweeping(tmp_path, capsys, monkeypatch):
    rows = [r for task_set in ("reference", "validation") for r in _grid_rows(RATIOS, task_set)]
    dme_sweep.mark_chosen(rows)
    dme_sweep.write_csv(str(tmp_path / dme_sweep.CSV_FILE), rows)
    written = (tmp_path / dme_sweep.CSV_FILE).read_bytes()
    back = dme_sweep.read_csv(str(tmp_path / "dme_sweep.csv"))
    assert [type(back[1][k]) for k in ("tasks", "chosen", "gain", "policy")] == [int, bool, float, str]
    dme_sweep.write_csv(str(tmp_path / "again.csv"), back)  # the CSV's 6 digits survive the round trip
    assert (tmp_path / "again.csv").read_bytes() == written
    monkeypatch.setattr(dme_sweep, "sweep", lambda *a, **k: pytest.fail("--plot-only ran the sweep"))
    assert dme_sweep.main(["--plot-only", "--out", str(tmp_path)]) == 0
    assert (tmp_path / dme_sweep.FIGURE_FILE).read_bytes().startswith(b"\x89PNG")
    assert (tmp_path / dme_sweep.CSV_FILE).read_bytes() == written
    assert "chosen dme: gain 0.1, μ 0.1" in capsys.readouterr().out  # the only dme keeping half the law


@pytest.mark.parametrize("module, args", [
    (dme_sweep, ["--seeds", "1000-1003"]),
    (dme_sweep, ["--seeds", "10000"]),
    (dme_sweep, ["--seeds", "3-1"]),
    (dme_sweep, ["--dampings", "0,0.1"]),
    (dme_sweep, ["--gains", "x"]),
    (dme_sweep, ["--plot-only", "--out", "/nonexistent/dme"]),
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
