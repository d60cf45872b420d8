"""Pins: the headline numbers, the torque metric re-integrated from MuJoCo, each reward term.

A change that moves a number a user reads (README, scoreboard) fails here: the reference
task's torques to ±0.01 N·m·s, and ``episode_torque`` against an independent integral of
``data.actuator_force`` over every MuJoCo step.
"""

from __future__ import annotations

import math
import os
import statistics

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import envs  # noqa: F401  (registers SpaceManipulator-v0)
from envs.settings import DEFAULT_XML
from envs.space_manipulator import SpaceManipulatorEnv
from evaluate.rollout import run_episode
from policies import PseudoInverse, make_policy
from policies.learned import DEFAULT_MODEL_DIR, MODEL_FILE
from policies.registry import PATH_MODEL

# The README's results table (the reference task's torques), and medians over evaluation seeds 1000–1019, N·m·s.
REFERENCE_TORQUE = {"pinv": 184.62, "dme": 165.54, "dme-hold": 163.90, "dme-gradient": 184.87, "rns": 126.58}
RANDOM_MEDIAN = {"pinv": 143.03, "rns": 105.24}
PPO_REFERENCE_TORQUE = 211.24  # the shipped agent's weak task: 1.14 × pinv (ppo-checked falls back there)
PPO_PATH_REFERENCE_TORQUE = 197.07  # the shipped path-mode agent's, in its path env
PIN = 0.01  # N·m·s


def _fine_xml(tmp_path, timestep: float = 0.001) -> str:
    """The bundled MJCF at another MuJoCo time step."""
    text = open(DEFAULT_XML).read()
    assert 'timestep="0.005"' in text
    path = tmp_path / f"step_{timestep!r}.xml"
    path.write_text(text.replace('timestep="0.005"', f'timestep="{timestep!r}"'))
    return str(path)


@pytest.mark.parametrize("name", sorted(REFERENCE_TORQUE))
def test_reference_task_torque(name):
    env = gym.make("SpaceManipulator-v0")
    info = run_episode(make_policy(name), env).info
    assert info["success"]
    assert info["episode_torque"] == pytest.approx(REFERENCE_TORQUE[name], abs=PIN)


def test_pinv_reference_episode_in_detail():
    """The paper's norm-minimization row, and what else the README and ``python -m envs`` say of it."""
    info = run_episode(PseudoInverse(), gym.make("SpaceManipulator-v0")).info
    assert info["episode_torque"] == pytest.approx(184.62, abs=PIN)
    assert info["episode_torque_l2"] == pytest.approx(148.98, abs=PIN)
    assert math.degrees(info["base_attitude_change"]) == pytest.approx(-14.90, abs=0.01)
    assert info["final_hand_error"] < 1e-4 and info["max_hand_error"] < 1e-3


@pytest.mark.parametrize("name", sorted(RANDOM_MEDIAN))
def test_random_task_median_torque(name):
    env = gym.make("SpaceManipulator-v0", task="random")
    results = [run_episode(make_policy(name), env, seed=seed).info for seed in range(1000, 1020)]
    assert all(info["success"] for info in results)
    assert statistics.median(info["episode_torque"] for info in results) == pytest.approx(RANDOM_MEDIAN[name], abs=PIN)


@pytest.mark.skipif(not os.path.isfile(os.path.join(DEFAULT_MODEL_DIR, MODEL_FILE)), reason="no shipped PPO model")
def test_shipped_ppo_reference_torque():
    info = run_episode(make_policy("ppo"), gym.make("SpaceManipulator-v0")).info
    assert info["success"]
    assert info["episode_torque"] == pytest.approx(PPO_REFERENCE_TORQUE, abs=PIN)



@pytest.mark.skipif(not os.path.isfile(PATH_MODEL), reason="no shipped path-mode model")
def test_shipped_ppo_path_reference_torque():
    """``ppo-path`` in its path env on the reference task (README: 197.07 N·m·s, 1.067 × pinv), and its checked
    variant, which falls back to rns's 126.58 there."""
    policy = make_policy("ppo-path")
    info = run_episode(policy, gym.make("SpaceManipulator-v0", **policy.env_kwargs)).info
    assert info["success"]
    assert info["episode_torque"] == pytest.approx(PPO_PATH_REFERENCE_TORQUE, abs=PIN)
    checked = make_policy("ppo-path-checked")
    info = run_episode(checked, gym.make("SpaceManipulator-v0", **checked.env_kwargs)).info
    assert checked.choice == "rns" and info["episode_torque"] == pytest.approx(REFERENCE_TORQUE["rns"], abs=PIN)


# ------------------------------------------------------------------------ the torque metric
def _integrate_actuator_force(monkeypatch, env: SpaceManipulatorEnv, actions) -> tuple[list[dict], float, float]:
    """Run ``actions`` with ``mujoco.mj_step`` wrapped so that every single MuJoCo step adds
    Σ|τᵢ|·h and ‖τ‖·h of ``data.actuator_force`` to an integral of its own."""
    real_step = mujoco.mj_step
    total = {"l1": 0.0, "l2": 0.0}

    def one_at_a_time(model, data, nstep=1):
        for _ in range(nstep):
            real_step(model, data)
            force = np.array(data.actuator_force)
            total["l1"] += np.abs(force).sum() * model.opt.timestep
            total["l2"] += np.linalg.norm(force) * model.opt.timestep

    monkeypatch.setattr(mujoco, "mj_step", one_at_a_time)
    infos = []
    for action in actions:
        infos.append(env.step(action)[4])
        if env.done:
            break
    monkeypatch.setattr(mujoco, "mj_step", real_step)
    return infos, total["l1"], total["l2"]


@pytest.mark.parametrize("timestep", [None, 0.001], ids=["bundled-5ms", "1ms-substeps"])
@pytest.mark.parametrize("kind", ["zero", "random"])
def test_episode_torque_is_the_integral_of_actuator_force(monkeypatch, tmp_path, timestep, kind):
    """The episode through the controller's Python loop of ``mujoco.mj_step`` (wrapped to integrate each
    MuJoCo step), and the same episode through its compiled call (MuJoCo's C mj_step): the same torque."""
    from envs.controller import ComputedTorqueController

    kwargs = {} if timestep is None else {"xml_file": _fine_xml(tmp_path, timestep)}
    env = SpaceManipulatorEnv(**kwargs)
    env.controller = ComputedTorqueController(env.model, env.data, env.controller_model, env.loop, env.n_substeps,
                                              compiled=False)
    env.reset()
    assert env.n_substeps == (1 if timestep is None else 5)
    rng = np.random.default_rng(3)
    actions = np.zeros((env.n_steps, 3)) if kind == "zero" else rng.uniform(-1, 1, (env.n_steps, 3))
    infos, l1, l2 = _integrate_actuator_force(monkeypatch, env, actions)
    final = infos[-1]
    compiled = SpaceManipulatorEnv(**kwargs)
    compiled.reset()
    for action in actions:
        compiled_info = compiled.step(action)[4]
    assert compiled_info["episode_torque"] == final["episode_torque"]
    assert final["episode_torque"] == pytest.approx(l1, rel=1e-12)
    assert final["episode_torque_l2"] == pytest.approx(l2, rel=1e-12)
    assert sum(i["torque_integral"] for i in infos) == pytest.approx(l1, rel=1e-12)
    assert l1 > 100.0  # the arm really works


def test_five_ms_step_keeps_the_torques_of_one_ms(tmp_path):
    """The 5 ms MuJoCo step (one RK4 step per control tick) against 1 ms (five): same torque."""
    fine = _fine_xml(tmp_path)
    for task, seed in (("reference", None), ("random", 7)):
        for name in ("pinv", "rns", "dme", "random"):
            torques = []
            for xml in (DEFAULT_XML, fine):
                env = SpaceManipulatorEnv(task=task, xml_file=xml)
                obs, _ = env.reset(seed=seed)
                policy = None if name == "random" else make_policy(name)
                if policy is not None:
                    policy.reset(env)
                rng = np.random.default_rng(0)
                while not env.done:
                    action = rng.uniform(-1, 1, 3) if policy is None else policy.predict(obs)[0]
                    obs, _, _, _, info = env.step(action)
                torques.append(info["episode_torque"])
            assert torques[0] == pytest.approx(torques[1], rel=1e-8), (task, name, torques)


# ---------------------------------------------------------------------------- reward terms
def _reference_position(env: SpaceManipulatorEnv, t: float) -> np.ndarray:
    """The minimum-jerk reference written out again: start + Δ·(10τ³ − 15τ⁴ + 6τ⁵)."""
    tau = min(t / env.settings.duration, 1.0)
    return env.task.start + env.task.displacement * (10 * tau**3 - 15 * tau**4 + 6 * tau**5)


def test_each_reward_term_has_its_documented_value(monkeypatch):
    weights = dict(torque_weight=0.5, tracking_weight=2.0, failure_penalty=7.0)
    env = SpaceManipulatorEnv(**weights, success_final_error=1e-9)  # the hand never gets this close: a failure
    from envs.controller import ComputedTorqueController

    env.controller = ComputedTorqueController(env.model, env.data, env.controller_model, env.loop, env.n_substeps,
                                              compiled=False)  # its Python loop calls the wrapped mujoco.mj_step
    env.reset()
    real_step = mujoco.mj_step
    per_step = {"l1": 0.0}

    def one_at_a_time(model, data, nstep=1):
        for _ in range(nstep):
            real_step(model, data)
            per_step["l1"] += np.abs(data.actuator_force).sum() * model.opt.timestep

    monkeypatch.setattr(mujoco, "mj_step", one_at_a_time)
    torque_terms, tracking = [], []
    while not env.done:
        per_step["l1"] = 0.0
        _, reward, _, _, info = env.step(np.zeros(3))
        error = np.linalg.norm(_reference_position(env, env.t) - env.data.site_xpos[env.hand_site, :2])
        assert info["reward_torque"] == pytest.approx(-0.5 * per_step["l1"], rel=1e-12)
        assert info["reward_tracking"] == pytest.approx(-2.0 * (error / 0.05) ** 2, rel=1e-9, abs=1e-15)
        assert info["reward_failure"] == (-7.0 if env.done else 0.0)
        assert reward == info["reward_torque"] + info["reward_tracking"] + info["reward_failure"]
        torque_terms.append(info["reward_torque"])
        tracking.append(info["reward_tracking"])
    assert not info["success"]
    # The pinv episode's values: the torque term sums to −0.5 × 184.62; the error stays under 0.1 mm.
    assert sum(torque_terms) == pytest.approx(-0.5 * 184.62, abs=PIN)
    assert -2.0 * (1e-4 / 0.05) ** 2 < min(tracking) < 0.0


def test_default_reward_weights_on_a_successful_episode():
    env = SpaceManipulatorEnv()
    env.reset()
    rewards = []
    while not env.done:
        _, reward, _, _, info = env.step(np.zeros(3))
        rewards.append((reward, info))
    assert info["success"] and all(i["reward_failure"] == 0.0 for _, i in rewards)
    assert sum(i["reward_torque"] for _, i in rewards) == pytest.approx(-184.62, abs=PIN)  # weight 1 per N·m·s
    assert sum(r for r, _ in rewards) == pytest.approx(-184.62, abs=PIN)  # tracking: ~1e-6 in all


def test_a_diverged_step_pays_the_failure_penalty_and_the_full_tracking_term():
    env = SpaceManipulatorEnv(task="random", duration=2.0, nu_max=1e6)
    env.reset(seed=0)
    sign = 1.0
    while not env.done:
        sign = -sign
        _, reward, terminated, _, info = env.step(np.array([sign, -sign, sign]))
    assert terminated and info["diverged"]
    assert info["reward_failure"] == -env.settings.failure_penalty
    assert info["reward_tracking"] == pytest.approx(-env.settings.tracking_weight * (env.settings.divergence_error / 0.05) ** 2)

