"""The DME law's two terms (eq. 22): what the damping keeps, what dme-hold holds, the shipped setting."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from conftest import random_bent_q, set_state
from reference_dynamics import damped_pinv

from envs import dme
from policies import POLICY_NAMES, DMEExpert, DMEHold, PseudoInverse, make_policy
from policies.base import rollout
from studies.dme_sweep import run_task


def _state(env, seed: int) -> None:
    rng = np.random.default_rng(seed)
    set_state(env, random_bent_q(rng), qdot=rng.normal(0.0, 0.1, 3))


def _rhs(policy: DMEExpert, env) -> tuple[np.ndarray, np.ndarray]:
    """(H̃, φ̇_id − H J*⁺v_d) of eq. 22 at the env's state."""
    sens = env.axis_sensitivity(gap_damping=policy.gap_damping)
    J_pinv, _ = env.terms().pinv_and_null()
    delta = dme.signed_axis_deviation(sens.axis.alpha, env.motion_direction())
    rhs = policy.desired_axis_rate(delta) * sens.axis.phi_perp - sens.H @ J_pinv @ env.desired_hand_velocity()
    return policy.h_tilde(), rhs


@pytest.mark.parametrize("seed", range(4))
def test_damping_keeps_the_fraction_s2_over_s2_plus_mu2_of_the_law(env, seed):
    """H̃ has rank one, so the damped ν is the undamped ν times s²/(s² + μ²)."""
    _state(env, seed)
    policy = DMEExpert(gain=0.05, h_damping=0.1)
    policy.reset(env)
    H_tilde, rhs = _rhs(policy, env)
    sigma = np.linalg.svd(H_tilde, compute_uv=False)
    assert sigma[1] < 1e-9 * sigma[0]  # rank one
    s = sigma[0]
    undamped = np.linalg.pinv(H_tilde, rcond=1e-9) @ rhs
    assert policy.null_velocity() == pytest.approx(s**2 / (s**2 + 0.1**2) * undamped, rel=1e-9, abs=1e-15)


@pytest.mark.parametrize("seed", range(4))
def test_nearly_undamped_law_sets_the_axis_rate(env, seed):
    """Eq. 21 with q̇_d = J*⁺v_d + (I − J*⁺J*)ν: α̇ = −gain·δ for dme, 0 for dme-hold.

    μ = 1e-4 leaves μ²/s² < 1e-5 of the law out here (s > 0.05), and keeps the closed-form
    damped inverse accurate (its rounding grows as s²/μ²)."""
    _state(env, seed)
    J_pinv, N = env.terms().pinv_and_null()
    sens = env.axis_sensitivity()
    delta = dme.signed_axis_deviation(sens.axis.alpha, env.motion_direction())
    task_rate = sens.dalpha_dq @ J_pinv @ env.desired_hand_velocity()
    assert np.linalg.svd(sens.H @ N, compute_uv=False)[0] > 0.05  # s: the null motion does turn the axis
    for policy, wanted in ((DMEExpert(gain=0.2, h_damping=1e-4), -0.2 * delta), (DMEHold(h_damping=1e-4), 0.0)):
        policy.reset(env)
        qdot_d = J_pinv @ env.desired_hand_velocity() + N @ policy.null_velocity()
        assert sens.dalpha_dq @ qdot_d == pytest.approx(wanted, abs=1e-5 * (abs(task_rate) + abs(delta)))
        # without the null motion the axis turns at the task's own rate
        assert abs(task_rate - wanted) > 1e-3


def test_dme_hold_is_the_law_without_its_alignment_term(env):
    _state(env, 7)
    expert, hold = DMEExpert(gain=0.3, h_damping=0.1), DMEHold(h_damping=0.1)
    expert.reset(env)
    hold.reset(env)
    sens = env.axis_sensitivity()
    delta = dme.signed_axis_deviation(sens.axis.alpha, env.motion_direction())
    alignment = damped_pinv(expert.h_tilde(), 0.1) @ (-0.3 * delta * sens.axis.phi_perp)
    assert np.linalg.norm(alignment) > 1e-6  # the state does have an alignment term to remove
    assert hold.null_velocity() == pytest.approx(expert.null_velocity() - alignment, rel=1e-9, abs=1e-15)
    assert hold.gain == 0.0 and hold.desired_axis_rate(1.0) == 0.0


def test_dme_hold_is_registered_and_checks_its_arguments():
    assert "dme-hold" in POLICY_NAMES
    policy = make_policy("dme-hold", h_damping=0.2)
    assert isinstance(policy, DMEHold) and policy.name == "dme-hold" and policy.h_damping == 0.2
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(ValueError, match="h_damping"):
            DMEHold(h_damping=bad)
    with pytest.raises(TypeError):
        DMEHold(gain=0.1)  # the hold has no alignment gain
    with pytest.raises(ValueError, match="gain"):
        DMEExpert(gain=0.0)  # a zero gain is dme-hold, by its own name


def test_shipped_damping_keeps_part_of_the_law_on_the_reference_task():
    """The median s along the reference motion (under pinv) is 0.085, so the shipped μ (``DME_H_DAMPING``) keeps
    s²/(s² + μ²) = 0.42 of the law there; a μ far above s, 1 rad/rad, would keep under 1 %."""
    env = gym.make("SpaceManipulator-v0")
    run = run_task(env, PseudoInverse())
    s = float(np.median(run.s_values))
    assert 0.07 < s < 0.10
    mu = DMEExpert().h_damping
    assert 0.3 < s**2 / (s**2 + mu**2) < 0.55
    assert s**2 / (s**2 + 1.0) < 0.01


def test_shipped_dme_keeps_half_of_the_law_on_validation_tasks():
    """The README's rule: s²/(s² + μ²) ≥ ½ at the median visited state (here 8 validation tasks)."""
    env = gym.make("SpaceManipulator-v0", task="random")
    policy = DMEExpert()
    s = float(np.median(np.concatenate([run_task(env, policy, seed).s_values for seed in range(8)])))
    assert s**2 / (s**2 + policy.h_damping**2) >= 0.5


def test_shipped_dme_and_dme_hold_save_torque_on_the_reference_task():
    """Measured 0.897 (dme) and 0.888 (dme-hold) of pinv's 184.6 N·m·s; the hold carries the saving."""
    env = gym.make("SpaceManipulator-v0")
    pinv = rollout(env, PseudoInverse(), {})["episode_torque"]
    for policy in (DMEExpert(), DMEHold()):
        info = rollout(env, policy, {})
        assert info["success"]
        assert 0.8 * pinv < info["episode_torque"] < 0.94 * pinv, policy.name
