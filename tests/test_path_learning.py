"""Learning from the ``path`` mode's optima: the path-mode profile sets, their twin replay, the stages
(cloning and DAgger) in the ``path`` mode, and the path-mode network as ``ppo-path``, ``ppo-path-checked``
and ``mpc-path``'s first-plan candidate.

References are independent of the code under test: the MuJoCo env replaying a plan (its own action
formula written out here), the stored MuJoCo torques of the set, and the solver's objective."""

from __future__ import annotations

import json
import os

import gymnasium as gym
import numpy as np
import pytest

from envs.seeds import VALIDATION_SEEDS
from envs.twin import Twin
from evaluate.rollout import make_env, run_episode
from policies import make_policy, profile_set
from policies.optimal import NullProfilePolicy, agent_step_basis
from policies.registry import PATH_MODEL_DIR
from tests.test_twin_vector import OBS_TOLERANCES
from train.__main__ import main as train_main
from train.dataset import replay, set_twin

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PATH_SET = os.path.join(ROOT, "train", "data", "path_profiles")
PATH_VALIDATION_SET = os.path.join(ROOT, "train", "data", "path_validation_profiles")
TASKS = 3
CHANNELS = 3  # the null speed, the path action along and across the line


def _plans(data: profile_set.ProfileSet, settings) -> np.ndarray:
    """[N × T × C] plans of a path set's interleaved coefficients (coefficient p of channel c at p·C + c)."""
    n_coef = data.coefficients.shape[1] // CHANNELS
    basis = agent_step_basis(n_coef, settings)
    return np.einsum("kp,npc->nkc", basis, data.coefficients.reshape(len(data), n_coef, CHANNELS))


@pytest.fixture(scope="module")
def path_set() -> profile_set.ProfileSet:
    return profile_set.load(PATH_SET).select(slice(0, TASKS))


def test_the_path_sets_are_solved_in_the_path_mode_on_their_seed_ranges():
    for folder, training in ((PATH_SET, True), (PATH_VALIDATION_SET, False)):
        meta = profile_set.read_meta(folder)
        assert meta["env_kwargs"] == {"action_mode": "path"}
        data = profile_set.load(folder)
        assert data.coefficients.shape[1] == CHANNELS * meta["solver"]["n_coef"]
        assert (data.seed >= 10_000).all() if training else all(int(s) in VALIDATION_SEEDS for s in data.seed)
        assert data.success.mean() >= 0.999, folder  # the training set's one failure of 2048 stays in it


def test_a_path_plan_replays_in_mujoco_as_its_action_formula(path_set):
    """``NullProfilePolicy`` of a [T × C] plan acts [s n(q)/ν_max, clip(path action)], and its MuJoCo replay is
    the stored ``episode_torque``."""
    env = gym.make("SpaceManipulator-v0", task="random", action_mode="path")
    plans = _plans(path_set, env.unwrapped.settings)
    for i, seed in enumerate(path_set.seed[:2]):
        policy = NullProfilePolicy(plans[i])
        obs, _ = env.reset(seed=int(seed))
        policy.reset(env)
        for k in range(plans.shape[1]):
            action, _ = policy.predict(obs)
            n = env.unwrapped.null_vector()
            # the env's float32 action
            np.testing.assert_array_equal(action[:3], (plans[i, k, 0] * n / env.unwrapped.settings.nu_max
                                                       ).astype(np.float32))
            np.testing.assert_array_equal(action[3:], np.clip(plans[i, k, 1:], -1.0, 1.0).astype(np.float32))
            obs, _, terminated, truncated, info = env.step(action)
        assert truncated and info["success"]
        assert info["episode_torque"] == pytest.approx(path_set.episode_torque[i], rel=1e-12)


def test_a_path_set_replays_in_the_twin_as_in_mujoco(path_set):
    """The twin replay of the set's plans: MuJoCo's torque within 1e-3, the agent's path-mode labels
    [s/ν_max, path action], and observations [35] that the MuJoCo env makes along the same replay."""
    twin = set_twin(PATH_SET)
    assert twin.channels == CHANNELS
    traj = replay(path_set, twin)
    assert traj.observations.shape == (TASKS, 100, 35) and traj.actions.shape == (TASKS, 100, CHANNELS)
    assert traj.success.all()
    np.testing.assert_allclose(traj.twin_torque, path_set.episode_torque, rtol=1e-3)
    np.testing.assert_allclose(traj.twin_torque, path_set.twin_torque, rtol=1e-9)
    plans = _plans(path_set, twin.settings)
    np.testing.assert_allclose(traj.actions[..., 0], plans[..., 0] / twin.settings.nu_max, rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(traj.actions[..., 1:], np.clip(plans[..., 1:], -1, 1), rtol=1e-6, atol=1e-7)
    env = gym.make("SpaceManipulator-v0", task="random", action_mode="path")
    worst = np.zeros(35)
    policy = NullProfilePolicy(plans[0])
    obs, _ = env.reset(seed=int(path_set.seed[0]))
    policy.reset(env)
    for k in range(plans.shape[1]):
        worst = np.maximum(worst, np.abs(traj.observations[0, k] - obs))
        obs, *_ = env.step(policy.predict(obs)[0])
    for group, tolerance, why in OBS_TOLERANCES:
        if group == slice(28, 31):  # the previous action s·n(q) is a function of q here, as n is
            tolerance, why = 1e-4, "previous action s·n(q): n's tolerance"
        assert worst[group].max() <= tolerance, (why, worst[group])
    assert worst[31:].max() <= 1e-5, worst[31:]  # δ/R and the previous path action


def _subset(source: str, count: int, folder) -> str:
    part = profile_set.load(source).select(slice(0, count))
    profile_set.write_part(str(folder), part)
    profile_set.write_meta(str(folder), profile_set.read_meta(source))
    return str(folder)


def test_a_tiny_staged_run_in_the_path_mode(tmp_path):
    """Cloning and DAgger on path-mode optima: each stage's snapshot acts in MuJoCo in the path mode."""
    train_set = _subset(PATH_SET, 3, tmp_path / "train")
    validation_set = _subset(PATH_VALIDATION_SET, 2, tmp_path / "validation")
    argv = ["--config", os.path.join(ROOT, "train", "configs", "ppo_path_clone.yml"), "--n-envs", "2",
            "--eval-freq", "0", "--save-freq", "0", "--no-progress-bar", "-v", "0", "--seed", "3",
            "-f", str(tmp_path / "logs"), "--name", "staged",
            "--hyperparams", f"clone.dataset:{train_set}", f"clone.validation_dataset:{validation_set}",
            "clone.epochs:2", "clone.batch:64", "dagger.rounds:1", "dagger.tasks:2", "dagger.epochs:1",
            "dagger.checkpoints:[50]", "dagger.span:5",
            "dagger.solver:{'restarts': 2, 'coarse_evals': 2, 'keep': 1, 'fine_evals': 1}", "batch_size:200"]
    assert train_main(argv) == 0
    run = tmp_path / "logs" / "ppo" / "staged"
    meta = json.load(open(run / "metadata.json"))
    assert meta["dataset_tasks"] == 3
    for stage in ("clone", "dagger"):
        scores = [meta[f"{stage}_validation_{k}"] for k in ("to_optimum", "to_pinv", "success")]
        assert all(np.isfinite(scores)) and scores[0] > 0.5, (stage, scores)
    policy = make_policy(f"ppo:{run / 'stages' / 'dagger'}")
    assert policy.env_kwargs == {"action_mode": "path"} and policy.spec.action_mode == "path"
    info = run_episode(policy, make_env("random", policy), seed=VALIDATION_SEEDS[5]).info
    assert np.isfinite(info["episode_torque"])


@pytest.mark.parametrize("mode, dataset, message", [
    ("null_speed", PATH_SET, "solved in the env's 'path' action mode"),
    ("path", os.path.join(ROOT, "train", "data", "optimal_profiles"), "solved in the env's 'null_speed' action mode"),
])
def test_the_stages_refuse_a_set_of_another_action_mode(tmp_path, capsys, mode, dataset, message):
    config = "ppo_clone.yml" if mode == "null_speed" else "ppo_path_clone.yml"
    validation = os.path.join(ROOT, "train", "data", "validation_profiles" if mode == "null_speed" else
                              "path_validation_profiles")
    argv = ["--config", os.path.join(ROOT, "train", "configs", config), "--no-progress-bar", "-v", "0",
            "-f", str(tmp_path / "logs"), "--name", "wrong", "--hyperparams", f"clone.dataset:{dataset}",
            f"clone.validation_dataset:{validation}"]
    assert train_main(argv) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "logs" / "ppo" / "wrong").exists()


def test_daggers_mpc_expert_is_refused_in_the_path_mode():
    from train.config import RunConfig

    with pytest.raises(ValueError, match="labels the null_speed action mode"):
        RunConfig.from_block({"env": {"kwargs": {"action_mode": "path"}}, "action": {"mode": "path"},
                              "clone": {"dataset": PATH_SET, "validation_dataset": PATH_VALIDATION_SET},
                              "dagger": {"rounds": 1, "expert": "mpc"}, "algo": {"n_timesteps": 0}})


# ---------------------------------------------------------------------- the shipped path-mode network
needs_network = pytest.mark.skipif(not os.path.isfile(os.path.join(PATH_MODEL_DIR, "model.zip")),
                                   reason="the path-mode network is not shipped")


@needs_network
@pytest.mark.parametrize("seed", [VALIDATION_SEEDS[3], VALIDATION_SEEDS[27]])
def test_ppo_path_checked_picks_the_candidate_the_twin_scores_lowest(seed):
    """The path network rolled out on the twin again (torch per step, observations kept) and pinv's zero profile
    give the check's figures; the choice is the minimum, and the MuJoCo episode is the chosen policy's own."""
    from policies.twin_rollout import policy_rollout

    checked = make_policy("ppo-path-checked")
    assert checked.env_kwargs == {"action_mode": "path"}
    env = make_env("random", checked)
    env.reset(seed=seed)
    checked.reset(env)
    twin = Twin.from_env(env.unwrapped)
    state, task = twin.state_from_env(env.unwrapped)
    network = checked.network
    out = policy_rollout(network.model.policy, network.spec, network.twin_normalizer(), twin, task, state.copy(),
                         keep_observations=True)
    expected = out.torque[0] if out.success[0] else np.inf
    assert checked.twin_torque["network"] == pytest.approx(expected, rel=1e-6)
    if "pinv" in checked.twin_torque:  # with plan heads, pinv's profile is kept only among the best ranked
        pinv = twin.rollout(task, np.zeros(twin.n_steps), state.copy())
        assert checked.twin_torque["pinv"] == pytest.approx(float(pinv.torque[0]), rel=1e-9)
    assert checked.twin_torque[checked.choice] == min(checked.twin_torque.values())
    info = run_episode(checked, env, seed=seed).info
    assert info["success"]
    alone = {"network": "ppo-path"}.get(checked.choice, checked.choice)
    if alone in ("ppo-path", "pinv", "rns"):  # the episode is the chosen policy's own
        policy = make_policy(alone)
        assert info["episode_torque"] == run_episode(policy, make_env("random", checked), seed=seed).info[
            "episode_torque"]


@needs_network
def test_mpc_path_starts_from_the_path_networks_plan(monkeypatch):
    """The first plan's 'initial' start is the least-squares fit of the network's twin rollout, all three
    channels (the null speed and the path action), in the solver's interleaved layout."""
    from policies.optimal.solver import ProfileSolver
    from policies.twin_rollout import policy_rollout

    seen = {}
    original = ProfileSolver.solve

    def spy(self, tasks, initial=None, **kwargs):
        seen["initial"] = initial
        return original(self, tasks, initial=initial, **kwargs)

    monkeypatch.setattr(ProfileSolver, "solve", spy)
    mpc = make_policy("mpc-path:every=0")
    env = make_env("random", mpc)
    env.reset(seed=VALIDATION_SEEDS[8])
    mpc.reset(env)
    twin = Twin.from_env(env.unwrapped)
    state, task = twin.state_from_env(env.unwrapped)
    agent = mpc.agent
    assert agent.spec.action_mode == "path"
    out = policy_rollout(agent.model.policy, agent.spec, agent.twin_normalizer(), twin, task, state.copy(),
                         keep_observations=True)
    plan = np.concatenate([out.speeds[0][:, None], out.path_actions[0]], 1)  # [T × 3]
    basis = agent_step_basis(12, twin.settings)
    fit = np.linalg.lstsq(basis, plan, rcond=None)[0]  # [P × C]
    assert seen["initial"].shape == (1, 12 * CHANNELS)
    np.testing.assert_allclose(seen["initial"][0].reshape(12, CHANNELS), fit, rtol=1e-5, atol=1e-6)
