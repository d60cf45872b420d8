"""A trained SB3 actor in the twin (policies.twin_rollout) and the planner built on it (policies.planner):
the twin rollout is the MuJoCo episode of the same saved model, its gradients reach the actor, and the
planner's refinement never raises its twin objective."""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np
import pytest
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

from envs.twin import Twin, TwinSettings
from policies import make_policy
from policies.learned import LearnedPolicy
from policies.optimal import NullProfilePolicy, ProfileSolver, SolverConfig, agent_step_basis
from policies.planner import Planner
from policies.twin_rollout import ObservationNormalizer, actor_mean, policy_rollout
from train.config import RunConfig
from train.run_folder import save_agent
from train.twin_gradient import normalizer_of
from train.wrappers import ActionModeWrapper

torch.set_num_threads(1)

#: The shipped config's view: the null speed, without hand error, joint rates, nᵀq̇ and previous action, with the task.
DROPPED = [8, 9, 10, 12, 13, 26, 28, 29, 30]
SEEDS = [3, 4]  # validation tasks


def _model(duration: float, constant: float | None = None, seed: int = 0) -> tuple[PPO, RunConfig]:
    """A PPO never trained: random weights and VecNormalize statistics (or, with ``constant``, an
    actor whose mean is that constant: zero action_net weights, bias = constant)."""
    cfg = RunConfig(action_mode="null_speed", drop_observations=DROPPED, task_features=True,
                    env_kwargs={"duration": duration}, seed=seed)
    spec = cfg.action_spec()
    venv = VecNormalize(DummyVecEnv([lambda: ActionModeWrapper(
        gym.make("SpaceManipulator-v0", task="random", duration=duration), spec)]), norm_obs=True, norm_reward=False)
    rng = np.random.default_rng(seed)
    venv.obs_rms.mean = rng.normal(0.0, 0.3, spec.observation_size)
    venv.obs_rms.var = rng.uniform(0.5, 2.0, spec.observation_size)
    model = PPO("MlpPolicy", venv, policy_kwargs={"net_arch": [16, 16]}, n_steps=16, batch_size=16, seed=seed,
                verbose=0)
    with torch.no_grad():
        if constant is None:
            model.policy.action_net.weight.mul_(3.0)  # null speeds of ~0.01 rad/s that vary with the state
        else:
            model.policy.action_net.weight.zero_()
            model.policy.action_net.bias.fill_(constant)
    return model, cfg


def _mujoco_episodes(policy, duration: float, seeds: list[int]) -> tuple[list[dict], np.ndarray]:
    """Final infos and the null speeds [len(seeds)×T] the loaded model's decoder commanded."""
    env = gym.make("SpaceManipulator-v0", task="random", duration=duration)
    infos, speeds = [], []
    for seed in seeds:
        obs, _ = env.reset(seed=seed)
        policy.reset(env)
        row = []
        while True:
            action, _ = policy.predict(obs)
            row.append(policy.decoder.speed)
            obs, _, terminated, truncated, info = env.step(action)
            if terminated or truncated:
                break
        infos.append(info)
        speeds.append(row)
    return infos, np.array(speeds)


@pytest.mark.parametrize("constant", [None, 0.3], ids=["random-actor", "constant-actor"])
def test_twin_rollout_is_the_mujoco_episode_of_the_saved_model(constant, tmp_path):
    """5 s episodes (the twin's torque error grows as the motion gets faster: 0.3 % seen at 1 s, 0.05 % at 5 s)."""
    duration = 5.0
    model, cfg = _model(duration, constant)
    save_agent(model, str(tmp_path), cfg)
    loaded = LearnedPolicy(str(tmp_path))
    assert loaded.spec == cfg.action_spec() and loaded.spec.observation_size == 39
    infos, mujoco_speeds = _mujoco_episodes(loaded, duration, SEEDS)
    twin = Twin(settings=TwinSettings(duration=duration))
    out = policy_rollout(model.policy, cfg.action_spec(), normalizer_of(model), twin, twin.tasks_from_seeds(SEEDS))
    assert out.speeds.shape == (len(SEEDS), 50) and out.success.all()
    # the same null speeds (the actor's mean, through the same observations and normalization) …
    np.testing.assert_allclose(out.speeds.numpy(), mujoco_speeds, rtol=0, atol=1e-5)
    if constant is not None:
        np.testing.assert_allclose(out.speeds.numpy(), np.float32(constant), rtol=0, atol=1e-7)
    else:
        assert np.ptp(mujoco_speeds) > 5e-3  # a state-dependent actor
    # … and the same episode torque, to the twin's accuracy
    np.testing.assert_allclose(out.torque.numpy(), [i["episode_torque"] for i in infos], rtol=1e-3)
    assert all(i["success"] for i in infos)


def test_the_loaders_tensor_normalizer_is_vec_normalizes(tmp_path):
    model, cfg = _model(1.0)
    save_agent(model, str(tmp_path), cfg)
    loaded = LearnedPolicy(str(tmp_path))
    obs = np.random.default_rng(1).normal(0.0, 3.0, (5, 39)).astype(np.float32)
    expected = np.array([loaded.normalize(o) for o in obs])
    for normalizer in (loaded.twin_normalizer(), normalizer_of(model)):
        np.testing.assert_allclose(normalizer(torch.as_tensor(obs)).numpy(), expected, rtol=0, atol=1e-6)
    clipped = ObservationNormalizer.from_stats(np.zeros(2), np.ones(2), 0.0, 2.0)(torch.tensor([[5.0, -0.5]]))
    assert clipped.tolist() == [[2.0, -0.5]]
    identity = ObservationNormalizer.from_vec_normalize(None, 3)
    assert torch.equal(identity(torch.tensor([[1.0, -200.0, 3.0]])), torch.tensor([[1.0, -200.0, 3.0]]))


def test_gradients_reach_the_actor_and_the_closed_loop_one_is_the_rollouts_derivative():
    """grad=True: finite gradients on every actor weight, none on the critic or log σ. With
    observation_grad the gradient is the whole closed loop's: the bias's equals a central difference
    of the rollout (seen 4e-5 apart); without it, the feedback through the observations is left out
    (seen 1 % apart)."""
    model, cfg = _model(1.0)
    spec, normalizer = cfg.action_spec(), normalizer_of(model)
    twin = Twin(settings=TwinSettings(duration=1.0))
    tasks = twin.tasks_from_seeds(SEEDS)
    policy = model.policy

    def gradients(observation_grad: bool) -> dict[str, torch.Tensor | None]:
        policy.zero_grad(set_to_none=True)
        out = policy_rollout(policy, spec, normalizer, twin, tasks, grad=True, observation_grad=observation_grad)
        out.smooth_torque.sum().backward()
        return {name: None if p.grad is None else p.grad.clone() for name, p in policy.named_parameters()}

    closed, open_ = gradients(True), gradients(False)
    actor = [name for name in closed if name.startswith(("mlp_extractor.policy_net", "action_net"))]
    assert len(actor) == 6
    for name, grad in closed.items():
        if name in actor:
            assert torch.isfinite(grad).all() and grad.abs().max() > 0, name
            assert torch.isfinite(open_[name]).all(), name
        else:  # value net, log σ
            assert grad is None and open_[name] is None, name
    bias = policy.action_net.bias

    def torque(shift: float) -> float:
        with torch.no_grad():
            bias.add_(shift)
            value = float(policy_rollout(policy, spec, normalizer, twin, tasks).smooth_torque.sum())
            bias.sub_(shift)
        return value

    h = 1e-3
    central = (torque(h) - torque(-h)) / (2 * h)
    assert closed["action_net.bias"][0].item() == pytest.approx(central, rel=1e-3)
    assert abs(open_["action_net.bias"][0].item() - central) > 3e-3 * abs(central)
    assert (closed["action_net.weight"] - open_["action_net.weight"]).norm() > 1e-3 * closed["action_net.weight"].norm()
    with torch.no_grad():  # the no-grad rollout builds no graph
        assert not policy_rollout(policy, spec, normalizer, twin, tasks).torque.requires_grad


def test_twin_rollouts_refuse_what_the_twin_cannot_run(tmp_path):
    model, cfg = _model(1.0)
    twin = Twin(settings=TwinSettings(duration=1.0))
    tasks = twin.tasks_from_seeds(SEEDS)
    for spec, match in ((dataclasses.replace(cfg.action_spec(), residual=True), "non-residual"),
                        (dataclasses.replace(cfg.action_spec(), action_mode="null_knots"), "one env step")):
        with pytest.raises(ValueError, match=match):
            policy_rollout(model.policy, spec, normalizer_of(model), twin, tasks)
    assert actor_mean(model.policy, torch.zeros(3, 39)).shape == (3, 1)


# ----------------------------------------------------------------------------- the planner
DURATION = 1.0


@pytest.fixture(scope="module")
def constant_model(tmp_path_factory) -> str:
    """A PPO trained for 0 steps whose mean null speed is 0.3 rad/s everywhere, saved as ``train`` does."""
    folder = tmp_path_factory.mktemp("planner_model")
    model, cfg = _model(DURATION, constant=0.3)
    save_agent(model, str(folder), cfg)
    return str(folder)


def _planning_objective(env: gym.Env, speeds: np.ndarray) -> float:
    """The planner's twin objective (50 ms tick) of null speeds [T] on the env's task."""
    settings = TwinSettings.from_env(env)
    coarse = dataclasses.replace(settings, control_dt=0.05)
    solver = ProfileSolver(coarse, SolverConfig(n_coef=12), model=env.unwrapped.model)
    basis = agent_step_basis(12, env)
    coefficients = np.linalg.lstsq(basis, speeds, rcond=None)[0]  # a preimage: 12 coefficients, 10 steps
    np.testing.assert_allclose(basis @ coefficients, speeds, atol=1e-12)
    tasks = solver.fine.tasks(env.unwrapped.task.q0[None], env.unwrapped.task.target[None])
    f, _, _ = solver.objective(solver.fine, tasks, torch.as_tensor(coefficients[None]), grad=False)
    return float(f[0])


def test_planner_with_k_0_replays_the_fitted_plan(constant_model):
    env = gym.make("SpaceManipulator-v0", task="random", duration=DURATION)
    planner = make_policy("planner:0", model_path=constant_model, compile=False)
    assert isinstance(planner, Planner) and planner.iterations == 0
    infos = []
    for seed in SEEDS:
        obs, _ = env.reset(seed=seed)
        infos.append(_episode(env, planner, obs))
        basis = agent_step_basis(12, env)
        np.testing.assert_array_equal(planner.speeds, basis @ planner.plan_coefficients)
        # the actor's plan is 0.3 rad/s throughout, which the spline fits exactly (its basis sums to 1)
        np.testing.assert_allclose(planner.speeds, np.float32(0.3), rtol=0, atol=1e-9)
        replay = NullProfilePolicy(planner.speeds.copy())
        obs, _ = env.reset(seed=seed)
        assert _episode(env, replay, obs)["episode_torque"] == infos[-1]["episode_torque"]  # the same episode
    assert len(planner.decision_seconds) == len(SEEDS) and all(s > 0 for s in planner.decision_seconds)
    assert all(np.isfinite(i["episode_torque"]) for i in infos)


def test_planner_iterations_never_raise_the_twin_objective(constant_model):
    """L-BFGS with Armijo steps from the plan: K = 3 and 6 evaluations, each at most the last (the same
    deterministic iterates, one a prefix of the other), and below the plan's."""
    env = gym.make("SpaceManipulator-v0", task="random", duration=DURATION)
    objectives = []
    for k in (0, 3, 6):
        planner = Planner(iterations=k, model_path=constant_model, compile=False)
        env.reset(seed=SEEDS[0])
        planner.reset(env)
        objectives.append(_planning_objective(env, planner.speeds))
    assert objectives[2] <= objectives[1] <= objectives[0]
    assert objectives[2] < 0.999 * objectives[0], objectives


def test_bad_planner_settings_are_refused(constant_model, tmp_path):
    for spec, match in (("planner:x", "planner takes its iteration count K as planner:K"),
                        ("planner:1.5", "planner takes its iteration count K as planner:K"),
                        ("planner:-1", "iterations must be a non-negative integer")):
        with pytest.raises(ValueError, match=match):
            make_policy(spec, model_path=str(tmp_path / "none"))  # refused before the model is looked for
    with pytest.raises(FileNotFoundError, match="model path not found"):
        make_policy("planner:2", model_path=str(tmp_path / "none"))
    model, cfg = _model(DURATION)
    save_agent(model, str(tmp_path / "residual"), cfg.replace(residual=True, residual_expert="rns"))
    with pytest.raises(ValueError, match="cannot plan with .*non-residual"):  # at once, not at the first reset
        Planner(model_path=str(tmp_path / "residual"), compile=False)


def _episode(env: gym.Env, policy, obs: np.ndarray) -> dict:
    policy.reset(env)
    while True:
        action, _ = policy.predict(obs)
        obs, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            return info
