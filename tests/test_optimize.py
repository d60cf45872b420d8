"""The torque-ratio evaluation of a run, the Optuna study (python -m train --optimize) and the learning curves."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

from train.__main__ import main as train_main
from train.evaluation import median_ratio

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCRATCH_CONFIG = os.path.join(ROOT, "train", "configs", "ppo_scratch.yml")
#: A tiny twin run: 2 envs, 0.5 s episodes (5 agent steps), 2 validation tasks.
TINY = ["--config", SCRATCH_CONFIG, "--n-envs", "2", "--env-kwargs", "duration:0.5", "--no-progress-bar", "-v", "0"]


def test_median_ratio_counts_a_failed_task_as_infinite_and_leaves_out_what_pinv_fails():
    pinv = np.array([10.0, 20.0, np.nan, 40.0])
    torques = np.array([5.0, 10.0, 1.0, 1.0])
    assert median_ratio(torques, np.array([True, True, True, True]), pinv) == 0.5  # 0.5, 0.5, 0.025
    assert median_ratio(torques, np.array([True, False, True, False]), pinv) == np.inf  # 0.5, ∞, ∞
    assert np.isnan(median_ratio(torques, np.ones(4, bool), np.full(4, np.nan)))


def test_a_run_logs_the_median_ratio_per_evaluation_and_keeps_the_lowest_as_best(tmp_path):
    argv = [*TINY, "-n", "40", "--eval-freq", "20", "--save-freq", "0", "-f", str(tmp_path), "--name", "r",
            "--hyperparams", "n_steps:10", "batch_size:20", "n_epochs:1", "run.eval_seeds:3,1"]
    assert train_main(argv) == 0
    folder = tmp_path / "ppo" / "r"
    with np.load(folder / "evaluations.npz") as log:
        assert log["task_seeds"].tolist() == [1, 3]  # sorted
        assert log["timesteps"].tolist() == [0, 20, 40]
        assert log["torques"].shape == (3, 2) and log["task_success"].shape == (3, 2)
        assert np.all(log["pinv_torques"] > 0) and np.all(np.diff(log["wall_seconds"]) > 0)
        assert log["env_steps"].tolist() == [0, 20, 40]
        ratio = log["median_ratio"]
        # the ratio is the one the torques give, and pinv's start (action ≈ 0) is within 10 % of pinv
        assert ratio[0] == median_ratio(log["torques"][0], log["task_success"][0], log["pinv_torques"])
        assert 0.9 < ratio[0] < 1.1
    from stable_baselines3 import PPO

    assert PPO.load(folder / "best" / "model.zip").num_timesteps == [0, 20, 40][int(np.argmin(ratio))]
    assert train_main(["--resume", str(folder), "-n", "20", "--no-progress-bar"]) == 0  # the log goes on
    with np.load(folder / "evaluations.npz") as log:
        assert log["timesteps"].tolist() == [0, 20, 40, 60] and log["median_ratio"].shape == (4,)
        assert log["median_ratio"][:3].tolist() == ratio.tolist()


def test_a_two_trial_study_runs_end_to_end_and_a_second_process_attaches_to_it(tmp_path):
    import optuna

    from train.config import RunConfig

    storage = f"sqlite:///{tmp_path / 'study.db'}"
    argv = [*TINY, "--optimize", "--n-trials", "2", "--storage", storage, "--study-name", "tiny", "-f", str(tmp_path),
            "-n", "20", "--n-evaluations", "2", "--tuning-seeds", "0-1", "--n-startup-trials", "2"]
    assert train_main(argv) == 0
    study = optuna.load_study(study_name="tiny", storage=storage)  # a second worker finds it by name
    assert [t.state for t in study.trials] == [optuna.trial.TrialState.COMPLETE] * 2
    assert all(0.5 < t.value < 1.5 and t.user_attrs["settings"] for t in study.trials)
    root = tmp_path / "optuna" / "tiny"
    assert sorted(os.listdir(root)) == ["best.yml", "trial_0", "trial_1", "trials.csv"]
    best = RunConfig.from_file(str(root / "best.yml"))  # loadable by python -m train --config
    settings = min(study.trials, key=lambda t: t.value).user_attrs["settings"]
    assert best.algo.kwargs["learning_rate"] == settings["algo.learning_rate"]
    assert best.run.eval_seeds == list(range(900, 950))  # the config's, not the tuning seeds
    trial = RunConfig.from_run_folder(str(root / "trial_0"))
    assert trial.run.eval_seeds == [0, 1] and trial.run.best_metric == "median_ratio"
    assert train_main([*argv[:argv.index("--n-trials") + 1], "1", *argv[argv.index("--n-trials") + 2:]]) == 0
    assert len(optuna.load_study(study_name="tiny", storage=storage).trials) == 3
    assert len(open(root / "trials.csv").read().splitlines()) == 4


@pytest.mark.parametrize("argv, message", [
    (["--n-trials", "3"], "--n-trials only apply with --optimize"),
    (["--optimize", "--n-trials", "0"], "--n-trials must be at least 1"),
    (["--optimize", "--tuning-seeds", "1000-1009"], "--tuning-seeds must be validation seeds"),
    (["--optimize", "--storage", "study.db"], "--storage must be a database URL"),
    (["--optimize", "--resume", "runs/x"], "cannot --resume"),
])
def test_bad_optimize_flags_exit_2_with_one_line_and_write_nothing(argv, message, tmp_path, capsys):
    assert train_main([*TINY, *argv, "-f", str(tmp_path / "logs")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0], err
    assert not (tmp_path / "logs").exists()


def _fake_run(folder, steps, ratios, seeds=(900, 901)):
    os.makedirs(folder)
    np.savez(os.path.join(folder, "evaluations.npz"), env_steps=np.array(steps), median_ratio=np.array(ratios),
             wall_seconds=60.0 * np.arange(1, len(steps) + 1), task_seeds=np.array(seeds))
    with open(os.path.join(folder, "metadata.json"), "w") as f:
        json.dump({"num_timesteps": steps[-1]}, f)


def test_learning_curves_from_run_folders_draw_the_figure_and_table(tmp_path, monkeypatch):
    from evaluate import learning_curves as lc

    curves = (lc.Curve("A", "a", "a.yml", 20, seeds=(0, 1), longer=30), lc.Curve("B", "b", "b.yml", 20, seeds=(0, 1)))
    monkeypatch.setattr(lc, "CURVES", curves)
    runs, out = str(tmp_path / "runs"), str(tmp_path / "out")
    _fake_run(lc.run_folder(runs, curves[0], 0), [0, 10, 20], [1.0, 0.9, 0.8])
    assert lc.main(["--runs", runs, "--out", out]) == 2 and not os.path.exists(out)  # runs missing: nothing written
    commands = [c for curve in curves for s in curve.seeds for c in lc.train_commands(runs, curve, s)]
    assert commands[0][3:7] == ["--resume", lc.run_folder(runs, curves[0], 0), "-n", "10"]  # 20 → 30 steps
    assert commands[1][commands[1].index("--seed") + 1] == "1" and len(commands) == 4
    _fake_run(lc.run_folder(runs, curves[0], 1), [0, 10, 20], [1.0, 0.7, np.inf])
    for seed in (0, 1):
        _fake_run(lc.run_folder(runs, curves[1], seed), [0, 10, 20], [1.0, 1.1, 1.2])
    rows = lc.curve_rows(runs)
    steps, median, low, high, count = lc.band(lc.by_curve(rows)["A"])
    assert steps.tolist() == [0, 10, 20] and median.tolist()[:2] == [1.0, 0.8] and low[1] == 0.7 and high[1] == 0.9
    baselines = {"seeds": [900, 901], "lines": {"pinv": {"median_ratio": 1.0, "successes": 2},
                                                "optimal": {"median_ratio": 0.5, "successes": 2}}}
    lc.write_outputs(out, rows, baselines)
    assert {"learning_curves.png", "table.md", "table.csv", "curves.csv"} <= set(os.listdir(out))
    table = open(os.path.join(out, "table.md")).read()
    assert "| A | 0, 1 | 2e-05M / 2e-05M | 0.800 / ∞ |" in table and "| optimal | 0.500 | 2/2 |" in table
    with open(os.path.join(out, "baselines.json"), "w") as f:
        json.dump(baselines, f)
    os.remove(os.path.join(out, "learning_curves.png"))
    assert lc.main(["--plot-only", "--out", out]) == 0  # redrawn from the committed CSV alone
    assert os.path.isfile(os.path.join(out, "learning_curves.png"))


@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_a_path_mode_study_keeps_the_configs_mode_and_hides_the_path_actions_past(algo):
    """In a ``path`` config the study samples no action mode (the env's mode is the agent's), and an agent that
    does not observe its own past does not see the previous path action (33, 34) either."""
    import optuna

    from train.config import RunConfig
    from train.optimize import SEARCH_SPACES, TWIN_DIFFERS, trial_config

    config = "ppo_path_scratch.yml" if algo == "ppo" else "sac_path_scratch.yml"
    base = RunConfig.from_file(os.path.join(ROOT, "train", "configs", config))
    study = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=0))
    seen = set()
    for _ in range(6):
        trial = study.ask()
        settings = SEARCH_SPACES[algo](trial, base)
        assert "action.mode" not in settings and "action_mode" not in trial.params
        own = trial.params["observe_own_past"]
        seen.add(own)
        drop = settings["action.drop_observations"]
        assert drop == TWIN_DIFFERS + ([] if own else [28, 29, 30, 33, 34])
        cfg = trial_config(base, settings, [0, 1], 2)
        assert cfg.action.mode == "path" and cfg.env.kwargs["action_mode"] == "path"
        study.tell(trial, 1.0)
    assert seen == {False, True}
