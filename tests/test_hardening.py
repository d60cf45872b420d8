"""Hardening: fuzzing, singular configurations, determinism, long runs, bad configuration, pickling.

Every test here can fail: each checks a property that a plausible bug breaks (a
singular solve, a NaN that slips through, a MuJoCo reset mistaken for a good step,
hidden global state, a leak, an unpicklable attribute). Sizes are kept small so the
file runs in well under two minutes on one core.
"""

from __future__ import annotations

import functools
import hashlib
import os
import pickle
import resource
import subprocess
import sys
import time
import tracemalloc

import mujoco
import numpy as np
import pytest
from conftest import random_bent_q, set_state
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st
from reference_dynamics import PlanarReference, controller_pinv, damped_pinv
from scipy.optimize import brentq, minimize

import envs  # noqa: F401  (registers SpaceManipulator-v0)
from envs import kernel
from envs.rules import SINGULAR_SIGMA
from envs.settings import DEFAULT_XML
from envs.space_manipulator import OBS_BOUND, OBS_SIZE, SpaceManipulatorEnv
from policies import DMEExpert, DMEGradient, PseudoInverse, make_policy

ANALYTIC = ("pinv", "dme", "dme-gradient")
REPO_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# Derandomized (fixed examples in CI), no example database; each example is one short episode.
FUZZ = settings(max_examples=60, deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow])


# ------------------------------------------------------------------------------- helpers
def _instability_warnings(data: mujoco.MjData) -> int:
    return int(sum(data.warning[w].number for w in (mujoco.mjtWarning.mjWARN_BADQPOS,
                                                    mujoco.mjtWarning.mjWARN_BADQVEL,
                                                    mujoco.mjtWarning.mjWARN_BADQACC)))


def _check_step(env: SpaceManipulatorEnv, obs, reward, terminated, truncated, info) -> None:
    """A step is either finite and sound, or a flagged divergence; never a silent failure."""
    assert obs.shape == (OBS_SIZE,) and obs.dtype == np.float32
    assert isinstance(info["diverged"], bool)
    assert np.isfinite(reward)
    if info["diverged"]:
        assert terminated and not truncated
        assert np.all(obs == 0.0)
        assert info["reward_failure"] == -env.settings.failure_penalty
        assert not info["success"]
        with pytest.raises(RuntimeError, match="episode has ended"):
            env.step(np.zeros(3))
        return
    assert not terminated
    assert np.all(np.isfinite(obs)) and np.all(np.abs(obs) <= OBS_BOUND)
    assert np.isfinite(info["hand_error"]) and info["hand_error"] <= env.settings.divergence_error
    assert np.isfinite(info["torque_integral"]) and info["torque_integral"] >= 0.0
    assert np.all(np.isfinite(info["tau"])) and np.all(np.isfinite(info["nu"]))
    assert np.all(np.abs(info["nu"]) <= env.settings.nu_max)
    assert np.all(np.isfinite(env.data.qpos)) and np.all(np.isfinite(env.data.qvel))
    # A MuJoCo reset (bad qpos/qvel/qacc) gives a finite state that is not the simulation's.
    assert _instability_warnings(env.data) == 0
    P, L, scale = env.momentum()
    if scale > 1.0:  # the arm really moves: zero momentum must hold (paper §2.1), up to RK4's
        # truncation error at the 5 ms step: below 2e-6 up to ν_max = 3 rad/s (1e-7 at the default
        # 1 rad/s), 1.5e-3 at 20 rad/s and 1.4e-2 at 100 (a 1 ms step: 2.4e-6 and 2.3e-5)
        bound = 1e-4 if env.settings.nu_max <= 3.0 else 5e-2
        assert np.linalg.norm(P) / scale < bound and abs(L) / scale < bound
    if truncated:
        assert np.isfinite(info["episode_torque"]) and np.isfinite(info["final_hand_error"])


def _action_sequence(kind: str, rng: np.random.Generator, n: int, scale: float) -> np.ndarray:
    """[n×3] actions of one of the fuzzed kinds."""
    if kind == "random":
        return rng.uniform(-1.0, 1.0, (n, 3))
    if kind == "extreme":  # every component at ±1
        return rng.choice([-1.0, 1.0], (n, 3))
    if kind == "flip":  # the sign of a saturated action flips at every step
        signs = np.where(np.arange(n) % 2 == 0, 1.0, -1.0)[:, None]
        return signs * rng.choice([-1.0, 1.0], 3)[None, :]
    if kind == "huge":  # out of range, clipped by the env
        return rng.choice([-1.0, 1.0], (n, 3)) * scale
    raise ValueError(kind)


def _strict():
    """numpy floating-point errors raised (warnings are errors by the tests' filterwarnings mark)."""
    return np.errstate(all="raise")


def _analytic_outputs(env: SpaceManipulatorEnv) -> dict[str, np.ndarray]:
    """Everything the env and the analytic policies compute at the current state, checked finite."""
    terms = env.terms()
    J_pinv, N = terms.pinv_and_null()
    sens = env.axis_sensitivity()
    obs = env._get_obs()
    out = {"J_pinv": J_pinv, "N": N, "H": sens.H, "dalpha_dq": sens.dalpha_dq, "dG": sens.dG_dq, "obs": obs,
           "null_vector": env.null_vector()}
    for name in ANALYTIC:
        policy = make_policy(name)
        policy.reset(env)
        out[name] = policy.predict(obs)[0]
        if hasattr(policy, "null_velocity"):
            out[name + "_nu"] = policy.null_velocity()
    for key, value in out.items():
        assert np.all(np.isfinite(value)), key
    return out


# ---------------------------------------------------------------------------- 1. fuzzing
@FUZZ
@given(seed=st.integers(0, 2**16), duration=st.sampled_from([1.0, 1.5, 2.0]),
       kind=st.sampled_from(["random", "extreme", "flip", "huge"]),
       scale=st.sampled_from([1.5, 1e3, 1e12, 1e300]), nu_max=st.sampled_from([0.3, 1.0, 3.0, 20.0, 100.0]))
def test_fuzz_random_tasks_and_extreme_actions(seed, duration, kind, scale, nu_max):
    env = SpaceManipulatorEnv(task="random", duration=duration, nu_max=nu_max)
    obs, _ = env.reset(seed=seed)
    assert np.all(np.isfinite(obs))
    actions = _action_sequence(kind, np.random.default_rng(seed), env.n_steps, scale)
    for action in actions:
        obs, reward, terminated, truncated, info = env.step(action)
        _check_step(env, obs, reward, terminated, truncated, info)
        assert info["action_clipped"] == bool(np.any(np.abs(action) > 1.0))
        if terminated or truncated:
            break
    assert env.done and (truncated or info["diverged"])
    event(f"nu_max={nu_max} {kind}: " + ("diverged" if info["diverged"] else
                                         "success" if info["success"] else "completed, unsuccessful"))


@settings(FUZZ, max_examples=40)
@given(seed=st.integers(0, 2**16), name=st.sampled_from(ANALYTIC), duration=st.sampled_from([1.0, 2.0]))
def test_fuzz_analytic_policies_on_random_tasks(seed, name, duration):
    env = SpaceManipulatorEnv(task="random", duration=duration)
    obs, _ = env.reset(seed=seed)
    policy = make_policy(name)
    policy.reset(env)
    while True:
        action, _ = policy.predict(obs)
        assert np.all(np.isfinite(action)) and np.all(np.abs(action) <= 1.0)
        obs, reward, terminated, truncated, info = env.step(action)
        _check_step(env, obs, reward, terminated, truncated, info)
        if terminated or truncated:
            break
    event(f"{name}: " + ("diverged" if info["diverged"] else "success" if info["success"] else "unsuccessful"))


@pytest.mark.parametrize("nu_max, k_p, k_v", [(1e6, 100.0, 20.0), (1.0, 1e6, 1e4), (1e3, 100.0, 20.0)])
def test_violent_settings_end_as_flagged_divergence(nu_max, k_p, k_v):
    """Settings that blow the simulation up terminate with ``diverged``, never a bad step."""
    env = SpaceManipulatorEnv(task="random", duration=2.0, nu_max=nu_max, k_p=k_p, k_v=k_v)
    outcomes = []
    for seed in range(3):
        env.reset(seed=seed)
        sign = 1.0
        while True:
            sign = -sign
            step = env.step(np.array([sign, -sign, sign]))
            _check_step(env, *step)
            if step[2] or step[3]:
                outcomes.append(step[4]["diverged"])
                break
    assert all(outcomes)  # these settings must fail, and visibly


def test_mujoco_reset_is_a_divergence_even_where_the_hand_error_would_not_see_it():
    """A huge (finite) velocity makes MuJoCo warn and reset the simulation to qpos0. With
    the task starting at qpos0 (the stretched arm) the reset leaves the hand on its
    reference, so only MuJoCo's warning reveals it."""
    env = SpaceManipulatorEnv(reach_margin=0.0, duration=1.0)
    env.reset(options={"q0": [0.0, 0.0, 0.0], "displacement": [-0.5, 0.3]})
    env.data.qvel[3] = 1e12  # beyond MuJoCo's mjMAXVAL: flagged as a bad qvel
    mujoco.mj_forward(env.model, env.data)
    env.invalidate_caches()
    with np.errstate(over="ignore", invalid="ignore"):  # the huge state itself overflows on the way
        _, _, terminated, _, info = env.step(np.zeros(3))
    assert info["diverged"] and terminated


def test_bad_actions_are_refused_and_leave_the_episode_usable():
    env = SpaceManipulatorEnv(task="random", duration=1.0)
    env.reset(seed=3)
    state = (env.data.qpos.copy(), env.data.qvel.copy(), env.t, env.step_count)
    for bad in ([np.nan, 0, 0], [0, np.inf, 0], [0, 0, -np.inf]):
        with pytest.raises(ValueError, match="NaN or inf"):
            env.step(np.array(bad))
    with pytest.raises(ValueError, match=r"action must have shape \(3,\)"):
        env.step(np.zeros(4))
    np.testing.assert_array_equal(env.data.qpos, state[0])
    np.testing.assert_array_equal(env.data.qvel, state[1])
    assert (env.t, env.step_count) == state[2:]
    _check_step(env, *env.step(np.zeros(3)))


# --------------------------------------------------------------- 2. singular configurations
@pytest.fixture
def free_env() -> SpaceManipulatorEnv:
    """An env whose tasks may start at the reach boundary (reach_margin 0)."""
    env = SpaceManipulatorEnv(reach_margin=0.0)
    env.reset()
    return env


@pytest.mark.filterwarnings("error")
@pytest.mark.parametrize("q", [[0.0, 0.0, 0.0], [1e-9, 0.0, 0.0], [1e-4, 1e-4, -1e-4], [0.0, 0.02, -0.02],
                               [0.3, 0.0, 0.0], [0.0, np.pi, 0.0]],
                         ids=["stretched", "stretched+1e-9", "stretched+1e-4", "nearly-stretched", "q2=q3=0",
                              "folded"])
def test_singular_jacobian_gives_finite_outputs_without_warnings(free_env, q):
    """J* loses rank when the arm is stretched (or folded back); J*⁺ is then damped."""
    set_state(free_env, np.array(q), qdot=np.array([0.1, -0.2, 0.1]))
    sigma = np.linalg.svd(free_env.terms().J_star, compute_uv=False)
    with _strict():
        out = _analytic_outputs(free_env)
    # ‖J*⁺‖ ≤ 1/SINGULAR_SIGMA everywhere (exact pinv above the threshold, damped below)
    assert np.linalg.norm(out["J_pinv"], 2) <= 1.0 / SINGULAR_SIGMA * (1 + 1e-9)
    # the rule's damped inverse, by the SVD
    np.testing.assert_allclose(out["J_pinv"], controller_pinv(free_env.terms().J_star), rtol=1e-9, atol=1e-9)
    if sigma[-1] >= SINGULAR_SIGMA:  # the damping stays out of the way above its threshold
        np.testing.assert_allclose(out["J_pinv"], np.linalg.pinv(free_env.terms().J_star), rtol=1e-10, atol=1e-12)


@pytest.mark.filterwarnings("error")
def test_damped_pseudo_inverse_is_exact_away_from_and_continuous_at_the_threshold(env):
    rng = np.random.default_rng(7)
    for _ in range(20):  # ordinary bent arms: the exact Moore–Penrose inverse
        set_state(env, random_bent_q(rng))
        J = env.terms().J_star
        np.testing.assert_allclose(env.terms().pinv_and_null()[0], np.linalg.pinv(J), rtol=1e-12, atol=1e-14)
    # Walk q1 through the threshold with q2 = q3 = 0: σ_min(J*) grows from 0 past SINGULAR_SIGMA.
    previous = None
    for q1 in np.linspace(0.0, 0.3, 301):
        set_state(env, np.array([q1, 0.0, 0.0]))
        with _strict():
            J_pinv = env.terms().pinv_and_null()[0].copy()
        np.testing.assert_allclose(J_pinv, controller_pinv(env.terms().J_star), rtol=1e-9, atol=1e-9)
        if previous is not None:
            assert np.abs(J_pinv - previous).max() < 0.5  # no jump across the threshold (values up to 20)
        previous = J_pinv


def _anisotropy(env: SpaceManipulatorEnv, q: np.ndarray) -> float:
    set_state(env, q)
    axis = env.axis_sensitivity().axis
    return (axis.lam_max - axis.lam_min) / (axis.lam_max + axis.lam_min)


@pytest.mark.filterwarnings("error")
def test_isotropic_dme_gives_finite_damped_outputs(env):
    """Where λ_min = λ_max of G the major axis is undefined and eq. 9 divides by zero."""
    res = minimize(lambda q: _anisotropy(env, q), np.array([0.93, 2.41, -0.87]), method="Nelder-Mead",
                   options={"xatol": 1e-11, "fatol": 1e-15, "maxiter": 4000})
    assert res.fun < 1e-6, res  # found a (numerically) isotropic DME
    set_state(env, res.x, qdot=np.array([0.2, -0.1, 0.3]))
    with _strict():
        out = _analytic_outputs(env)
    # The gap damping turns the axis sensitivity off instead of blowing it up.
    assert np.abs(out["dalpha_dq"]).max() < 1e3
    assert np.linalg.norm(out["dme_nu"]) < 1.0 and np.linalg.norm(out["dme-gradient_nu"]) < 1e3


def _orthogonal_null_state(env: SpaceManipulatorEnv) -> np.ndarray:
    """q where the null-space motion cannot turn the DME axis: ∂α/∂q · n = 0."""
    q2, q3 = -1.969912064106151, 1.9315362873775417

    def turn(q1: float) -> float:
        set_state(env, np.array([q1, q2, q3]))
        return float(env.axis_sensitivity().dalpha_dq @ env.null_vector())

    grid = np.linspace(-1.6, -1.2, 21)
    values = [turn(x) for x in grid]
    for a, b, fa, fb in zip(grid[:-1], grid[1:], values[:-1], values[1:]):
        if fa * fb < 0:
            return np.array([brentq(turn, a, b, xtol=1e-15), q2, q3])
    raise AssertionError(f"no sign change of dα/ds on the grid: {values}")


@pytest.mark.filterwarnings("error")
def test_null_space_orthogonal_to_H_gives_bounded_expert_action(env):
    q = _orthogonal_null_state(env)
    set_state(env, q, qdot=np.array([0.1, 0.1, -0.1]))
    assert abs(env.axis_sensitivity().dalpha_dq @ env.null_vector()) < 1e-9  # H̃ = H N ≈ 0
    with _strict():
        out = _analytic_outputs(env)
    expert = DMEExpert()
    # The damped inverse bounds the gain by 1/(2μ): ‖ν‖ ≤ ‖rhs‖/(2μ), and here H̃ ≈ 0 so ν ≈ 0.
    assert np.linalg.norm(out["dme_nu"]) < 1e-6 / expert.h_damping
    obs = out["obs"]
    assert abs(obs[27]) < 1e-9  # the observation's ∂α/∂s


@pytest.mark.filterwarnings("error")
@pytest.mark.parametrize("name", ANALYTIC)
def test_episode_through_the_stretched_arm(name):
    """Start stretched (J* singular) and move inward: finite, and either success or divergence."""
    env = SpaceManipulatorEnv(reach_margin=0.0, duration=2.0)
    outcomes = {}
    for displacement in ([-1.0, 0.0], [-0.5, 0.3]):
        with _strict():
            obs, _ = env.reset(options={"q0": [0.0, 0.0, 0.0], "displacement": displacement})
            policy = make_policy(name)
            policy.reset(env)
            while True:
                step = env.step(policy.predict(obs)[0])
                _check_step(env, *step)
                obs = step[0]
                if step[2] or step[3]:
                    break
        outcomes[tuple(displacement)] = step[4]["success"]
    # Straight along the arm's axis is the singular direction itself: not trackable at first.
    assert outcomes[(-0.5, 0.3)]


@pytest.mark.filterwarnings("error")
def test_fast_paths_equal_the_reference_formulas(env):
    """The kernel's closed forms and hand-derived derivatives equal the textbook formulas on the NumPy
    reference's full model (mass matrix, bias, hand Jacobian and their derivatives), at random bent states with
    the arm moving."""
    rng = np.random.default_rng(11)
    reference = PlanarReference(env.model)
    for _ in range(10):
        set_state(env, random_bent_q(rng), qdot=rng.uniform(-0.5, 0.5, 3), base_pose=rng.uniform(-1, 1, 3))
        terms = env.terms()
        qpos, qvel = env.data.qpos.copy(), env.data.qvel.copy()
        M, dM_all = reference.mass_matrix(qpos, derivative=True)
        _, J_hand, dJ_all = reference.hand(qpos)
        H_b, H_bm, H_m = M[:3, :3], M[:3, 3:], M[3:, 3:]
        X = np.linalg.solve(H_b, H_bm)
        bias = reference.bias(qpos, qvel)
        np.testing.assert_allclose(terms.J_star, J_hand[:, 3:] - J_hand[:, :3] @ X, rtol=1e-11, atol=1e-11)
        np.testing.assert_allclose(terms.H_star, H_m - H_bm.T @ X, rtol=1e-11, atol=1e-9)
        np.testing.assert_allclose(terms.c_star, bias[3:] - X.T @ bias[:3], rtol=1e-10, atol=1e-10)
        # ∂H*, ∂J* by the chain rule on the full ∂M and ∂J_hand (derivatives along the arm joints q1..q3)
        dM, dJh = dM_all[3:], dJ_all[3:]
        dX = np.linalg.solve(H_b[None], dM[:, :3, 3:] - dM[:, :3, :3] @ X)
        dH_ref = (dM[:, 3:, 3:] - dM[:, :3, 3:].transpose(0, 2, 1) @ X - X.T @ dM[:, :3, 3:]
                  + X.T @ dM[:, :3, :3] @ X)
        dJ_ref = dJh[:, :, 3:] - dJh[:, :, :3] @ X - J_hand[:, :3] @ dX
        T = env.kernel_terms()  # base frame: J*_b turns with the base, H* does not
        q0 = env.data.qpos[2]
        R = np.array([[np.cos(q0), -np.sin(q0)], [np.sin(q0), np.cos(q0)]])
        dH = np.zeros((3, 3, 3))
        dJ = np.zeros((3, 2, 3))
        for j in range(3):
            block = T[kernel.T_VALUES * (j + 1):kernel.T_VALUES * (j + 2)]
            h = block[kernel.T_H:kernel.T_H + 6]
            dH[j] = [[h[0], h[1], h[2]], [h[1], h[3], h[4]], [h[2], h[4], h[5]]]
            dJ[j] = R @ block[kernel.T_J:kernel.T_J + 6].reshape(2, 3)
        np.testing.assert_allclose(dH, dH_ref, rtol=1e-10, atol=1e-8)
        np.testing.assert_allclose(dJ, dJ_ref, rtol=1e-10, atol=1e-11)
        # ∂G with the SVD pseudo-inverse and numpy.linalg
        Jp = np.linalg.pinv(terms.J_star)
        N = np.eye(3) - Jp @ terms.J_star
        dJp = -Jp @ dJ @ Jp + N @ dJ.transpose(0, 2, 1) @ np.linalg.inv(terms.J_star @ terms.J_star.T)
        B = terms.H_star @ Jp
        dB = dH @ Jp + terms.H_star @ dJp
        dG_ref = dB.transpose(0, 2, 1) @ B + B.T @ dB
        sens = env.axis_sensitivity()
        np.testing.assert_allclose(sens.dG_dq[1:], dG_ref, rtol=1e-9, atol=1e-9 * np.abs(dG_ref).max())
        S = np.array([[0.0, -1.0], [1.0, 0.0]])
        np.testing.assert_allclose(sens.dG_dq[0], S @ sens.G - sens.G @ S, rtol=1e-12, atol=1e-9)
        # eigenvector sensitivity against the einsum form of eqs. 9–19
        Phi = np.column_stack([sens.axis.phi, sens.axis.phi_perp])
        w, V = np.linalg.eigh(sens.G)
        assert abs(abs(V[:, 0] @ sens.axis.phi) - 1.0) < 1e-10
        gap = w[0] - w
        eps = 1e-3 * (abs(w[0]) + abs(w[1]))
        inv_gap = gap / (gap**2 + eps**2)
        a = np.einsum("jm,kmn,n->kj", Phi.T, sens.dG_dq, Phi[:, 0]) * inv_gap[None, :]
        H_ref = Phi @ (a[1:].T + np.outer(a[0], terms.F))
        np.testing.assert_allclose(sens.H, H_ref, rtol=1e-8, atol=1e-10 * np.abs(H_ref).max())
        # the DME law's rank-one closed form against the damped SVD inverse of H̃ = H (I − J*⁺J*) (eqs. 22–23)
        for mu in (1e-3, 0.05, 1.0):
            policy = DMEExpert(gain=0.05, h_damping=mu)
            policy.reset(env)
            delta = dme_deviation(env, sens)
            rhs = -0.05 * delta * sens.axis.phi_perp - sens.H @ Jp @ env.desired_hand_velocity()
            np.testing.assert_allclose(policy.null_velocity(), damped_pinv(sens.H @ N, mu) @ rhs, rtol=1e-8,
                                       atol=1e-12)


def dme_deviation(env: SpaceManipulatorEnv, sens) -> float:
    from envs import dme

    return dme.signed_axis_deviation(sens.axis.alpha, env.motion_direction())


# ---------------------------------------------------------------------------- 3. determinism
_TRAJECTORY_SCRIPT = r"""
import hashlib, numpy as np, envs
from envs.space_manipulator import SpaceManipulatorEnv
from policies import make_policy
digest = hashlib.sha256()
def feed(obs, info):
    digest.update(obs.tobytes())
    digest.update(repr(sorted((k, np.asarray(v).tolist()) for k, v in info.items())).encode())
for name, seed in (("random", 5), ("dme", 6), ("dme-gradient", 7)):
    env = SpaceManipulatorEnv(task="random", duration=1.5)
    obs, info = env.reset(seed=seed)
    feed(obs, info)
    rng = np.random.default_rng(seed)
    policy = None if name == "random" else make_policy(name)
    if policy is not None:
        policy.reset(env)
    while True:
        action = rng.uniform(-1.5, 1.5, 3) if policy is None else policy.predict(obs)[0]
        obs, reward, terminated, truncated, info = env.step(action)
        feed(obs, info)
        digest.update(np.float64(reward).tobytes())
        digest.update(env.data.qpos.tobytes())
        digest.update(env.data.qvel.tobytes())
        if terminated or truncated:
            break
print(digest.hexdigest())
"""


def _trajectory_hash_in_subprocess(hash_seed: str) -> str:
    path = REPO_ROOT + os.pathsep + os.environ.get("PYTHONPATH", "")
    env = {**os.environ, "PYTHONHASHSEED": hash_seed, "PYTHONPATH": path}
    out = subprocess.run([sys.executable, "-c", _TRAJECTORY_SCRIPT], cwd=REPO_ROOT, env=env, capture_output=True,
                         text=True, timeout=120, check=True)
    return out.stdout.strip().splitlines()[-1]


def test_same_seed_same_trajectory_across_processes():
    """Bit-identical observations, infos and states in two processes (different hash seeds)
    and in this one: no hidden global state, no set/dict-order dependence."""
    first = _trajectory_hash_in_subprocess("0")
    second = _trajectory_hash_in_subprocess("12345")
    assert len(first) == 64 and first == second
    namespace: dict = {}
    from contextlib import redirect_stdout
    from io import StringIO

    buffer = StringIO()
    with redirect_stdout(buffer):
        exec(compile(_TRAJECTORY_SCRIPT, "<trajectory>", "exec"), namespace)
    assert buffer.getvalue().strip() == first


def test_different_seeds_give_different_tasks():
    """The hash above is not trivially constant: another seed changes the trajectory."""
    env = SpaceManipulatorEnv(task="random", duration=1.0)
    a, _ = env.reset(seed=1)
    b, _ = env.reset(seed=2)
    assert hashlib.sha256(a.tobytes()).digest() != hashlib.sha256(b.tobytes()).digest()


# ----------------------------------------------------------------------------- 4. long runs
def _random_episode(env: SpaceManipulatorEnv, seed: int, rng: np.random.Generator) -> tuple[float, float]:
    """One random-action episode: (worst relative momentum drift, median step time [s])."""
    env.reset(seed=seed)
    worst, times = 0.0, []
    while True:
        t0 = time.perf_counter()
        _, _, terminated, truncated, info = env.step(rng.uniform(-1.0, 1.0, 3))
        times.append(time.perf_counter() - t0)
        P, L, scale = env.momentum()
        if scale > 1.0:
            worst = max(worst, np.linalg.norm(P) / scale, abs(L) / scale)
        if terminated or truncated:
            break
    assert not info["diverged"], seed
    return worst, float(np.median(times))


def test_two_hundred_episodes_stay_flat():
    """Momentum drift, memory and step time do not grow over 200 random-task episodes."""
    env = SpaceManipulatorEnv(task="random", duration=1.0)
    rng = np.random.default_rng(0)
    n_episodes = 200
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    drift, step_time = np.array([_random_episode(env, seed, rng) for seed in range(n_episodes)]).T
    rss_growth_kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - rss0
    quarter = n_episodes // 4
    # Zero momentum holds in every episode up to RK4's truncation error: below 2e-7 in 199 of
    # them; the worst (7.7e-4 at the 5 ms step, 9e-7 at 1 ms) is seed 134, a random null motion
    # that swings the arm fast through the stretched singularity.
    assert drift.max() < 2e-3, drift.max()
    assert np.sort(drift)[-2] < 1e-6, np.sort(drift)[-3:]
    assert np.median(drift[-quarter:]) <= 10 * np.median(drift[:quarter]) + 1e-12  # no accumulation
    # Step time: generous, so a busy CI machine does not flake; a per-episode growth would not pass.
    assert np.median(step_time[-quarter:]) < 3.0 * np.median(step_time[:quarter])
    assert rss_growth_kb < 50_000  # coarse, covers MuJoCo's C side
    # Python-level memory (numpy buffers included) over 40 more episodes under tracemalloc (slow,
    # hence not the whole run): a leak of one small array per step would add ~100 kB.
    tracemalloc.start()
    try:
        traced = []
        for seed in range(n_episodes, n_episodes + 40):
            _random_episode(env, seed, rng)
            traced.append(tracemalloc.get_traced_memory()[0])
    finally:
        tracemalloc.stop()
    assert traced[-1] - traced[9] < 50_000, traced[9:][::10]


# ---------------------------------------------------------------------- 5. bad configuration
@pytest.mark.parametrize("kwargs, match", [
    (dict(k_v=0.0), "k_v must be a positive"),
    (dict(k_p=0.0), "k_p must be a positive"),
    (dict(k_e=-1.0), "k_e must be a positive"),
    (dict(k_e=np.nan), "k_e must be a positive finite"),
    (dict(nu_max=-0.5), "nu_max must be a positive"),
    (dict(nu_max=np.inf), "nu_max must be a positive finite"),
    (dict(duration=0.0), "duration must be a positive"),
    (dict(duration=0.05), "duration .* multiple of agent_dt"),
    (dict(duration=0.25), "duration .* multiple of agent_dt"),
    (dict(agent_dt=0.0123), "agent_dt .* multiple of control_dt"),
    (dict(control_dt=0.0025), "control_dt .* multiple of the MJCF time step"),
    (dict(divergence_error=0.0), "divergence_error must be a positive"),
    (dict(reach_margin=-0.1), "reach_margin must be a non-negative"),
    (dict(torque_weight=-1.0), "torque_weight must be a non-negative"),
    (dict(failure_penalty=np.nan), "failure_penalty must be a non-negative finite"),
    (dict(task="orbit"), "unknown task"),
])
def test_bad_configuration_is_refused_with_a_message(kwargs, match):
    with pytest.raises(ValueError, match=match):
        SpaceManipulatorEnv(**kwargs)


def _mjcf_variant(tmp_path, name: str, old: str, new: str) -> str:
    text = open(DEFAULT_XML).read()
    assert old in text, old
    path = tmp_path / name
    path.write_text(text.replace(old, new, 1))
    return str(path)


_HAND_SITE = '<site name="hand" pos="2.5 0 0" size="0.15" rgba="1 0.2 0.2 1"/>'
BAD_MODELS = {  # name: (text to replace, replacement, expected message)
    "seven_dof": (_HAND_SITE, _HAND_SITE + '<body name="link4" pos="2.5 0 0"><joint name="q4" type="hinge" axis="0 0 1"/>'
                  '<inertial pos="0.5 0 0" mass="5" diaginertia="0.1 1 1"/></body>',
                  "expected 6 degrees of freedom, got nq=7"),
    "five_dof": ('<joint name="base_y" type="slide" axis="0 1 0"/>', "", "expected 6 degrees of freedom, got nq=5"),
    "gravity": ('gravity="0 0 0"', 'gravity="0 -9.81 0"', "gravity"),
    "damped": ('<joint name="q2" type="hinge" axis="0 0 1"/>', '<joint name="q2" type="hinge" axis="0 0 1" damping="1"/>',
               "damping"),
    "two_motors": ('<motor name="tau3" joint="q3"/>', "", "expected 3 actuators"),
    "no_hand": ('name="hand"', 'name="tip"', "site 'hand' missing"),
}


@pytest.mark.parametrize("variant", list(BAD_MODELS))
def test_bad_models_are_refused_with_a_message(tmp_path, variant):
    old, new, match = BAD_MODELS[variant]
    with pytest.raises(ValueError, match=match):
        SpaceManipulatorEnv(xml_file=_mjcf_variant(tmp_path, f"{variant}.xml", old, new))


def test_bad_model_paths_are_refused_with_a_message(tmp_path):
    with pytest.raises(FileNotFoundError, match="MJCF file not found"):
        SpaceManipulatorEnv(xml_file=str(tmp_path / "missing.xml"))
    with pytest.raises(FileNotFoundError, match="MJCF file not found"):
        SpaceManipulatorEnv(xml_file=str(tmp_path))  # a directory
    not_xml = tmp_path / "garbage.xml"
    not_xml.write_text("this is not XML")
    with pytest.raises(ValueError, match="could not compile MJCF"):
        SpaceManipulatorEnv(xml_file=str(not_xml))


def test_bad_reset_options_are_refused_with_a_message():
    env = SpaceManipulatorEnv()
    with pytest.raises(ValueError, match="either 'target' or 'displacement'"):
        env.reset(options={"target": [1.0, 0.0], "displacement": [0.1, 0.0]})
    with pytest.raises(ValueError, match="q0 must have 3 elements"):
        env.reset(options={"q0": [0.1, 0.2]})
    with pytest.raises(ValueError, match="q0 must be finite"):
        env.reset(options={"q0": [0.1, np.nan, 0.2]})
    with pytest.raises(ValueError, match="displacement must have 2 elements"):
        env.reset(options={"displacement": [0.1, 0.2, 0.3]})
    with pytest.raises(ValueError, match="coincides with the initial hand position"):
        env.reset(options={"displacement": [0.0, 0.0]})
    with pytest.raises(ValueError, match="unreachable target"):
        env.reset(options={"displacement": [5.0, 0.0]})
    with pytest.raises(ValueError, match="unknown reset option"):
        env.reset(options={"goal": [1.0, 0.0]})
    with pytest.raises(RuntimeError, match="call reset"):
        SpaceManipulatorEnv().step(np.zeros(3))
    with pytest.raises(ValueError, match="gain must be positive"):
        DMEExpert(gain=-1.0)
    with pytest.raises(ValueError, match="h_damping must be positive"):
        DMEExpert(h_damping=0.0)
    with pytest.raises(RuntimeError, match="call reset"):
        DMEExpert().predict(np.zeros(OBS_SIZE, dtype=np.float32))


# ----------------------------------------------------------------------------- 6. pickling
def test_env_runs_in_subprocess_vec_env():
    from stable_baselines3.common.vec_env import SubprocVecEnv

    make = functools.partial(SpaceManipulatorEnv, task="random", duration=1.0)
    venv = SubprocVecEnv([make, make])
    try:
        venv.seed(11)
        obs = venv.reset()
        assert obs.shape == (2, OBS_SIZE) and np.all(np.isfinite(obs))
        assert not np.array_equal(obs[0], obs[1])  # different seeds, different tasks
        rng = np.random.default_rng(0)
        finished = 0
        for _ in range(12):  # past the 10-step episodes: auto-reset inside the workers
            obs, rewards, dones, infos = venv.step(rng.uniform(-1, 1, (2, 3)).astype(np.float32))
            assert np.all(np.isfinite(obs)) and np.all(np.isfinite(rewards))
            assert all("torque_integral" in info for info in infos)
            for done, info in zip(dones, infos):
                if done:
                    finished += 1
                    assert np.isfinite(info["episode_torque"]) and info["terminal_observation"].shape == (OBS_SIZE,)
        assert finished == 2
        assert all(np.isfinite(P).all() for P, _, _ in venv.env_method("momentum"))
    finally:
        venv.close()


def test_env_pickles_by_its_constructor_arguments():
    env = SpaceManipulatorEnv(task="random", duration=1.5, nu_max=0.7)
    clone = pickle.loads(pickle.dumps(env))
    assert (clone.settings.duration, clone.settings.nu_max, clone.settings.task) == (1.5, 0.7, "random")
    np.testing.assert_array_equal(env.reset(seed=4)[0], clone.reset(seed=4)[0])


@pytest.mark.parametrize("policy", [PseudoInverse(), DMEExpert(), DMEExpert(gain=0.2, h_damping=0.05),
                                    DMEGradient()], ids=["pinv", "dme", "dme-paper", "dme-gradient"])
def test_bound_policies_pickle_and_predict_after_rebinding(policy):
    env = SpaceManipulatorEnv(task="random", duration=1.0)
    obs, _ = env.reset(seed=9)
    for _ in range(3):
        obs, *_ = env.step(np.zeros(3))
    policy.reset(env)
    expected, _ = policy.predict(obs)
    clone = pickle.loads(pickle.dumps(policy))
    assert clone.env is None  # the MuJoCo handles stay behind
    if not isinstance(policy, PseudoInverse):  # pinv reads nothing from the env
        with pytest.raises(RuntimeError, match="call reset"):
            clone.predict(obs)
    clone.reset(env)
    got, _ = clone.predict(obs)
    np.testing.assert_array_equal(got, expected)
    # and in a fresh env at the same state (what a parallel evaluation worker does)
    other = pickle.loads(pickle.dumps(env))
    other_obs, _ = other.reset(seed=9)
    for _ in range(3):
        other_obs, *_ = other.step(np.zeros(3))
    clone.reset(other)
    np.testing.assert_array_equal(clone.predict(other_obs)[0], expected)
