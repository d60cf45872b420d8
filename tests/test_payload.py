"""A payload at the hand and an imperfect model: the plant MuJoCo carries, the controller's model of it, the
on-line estimator, seeded mass and inertia ratios, the twin with a payload, the optimum's keys, ``mpc``
following the estimate and the robustness board's command line."""

from __future__ import annotations

import json

import mujoco
import numpy as np
import pytest
from conftest import random_bent_q, set_state, terms_match_reduction_at_a_random_state
from reference_dynamics import PlanarReference

from envs import kernel
from envs.dynamics import chain_constants
from envs.estimator import PayloadEstimator
from envs.settings import DEFAULT_XML, EnvSettings
from envs.space_manipulator import SpaceManipulatorEnv
from envs.twin import Twin
from evaluate.rollout import run_episode

SHORT = dict(task="random", duration=2.0)  # 20 agent steps
VALIDATION_SEED = 31


def _episode(env: SpaceManipulatorEnv, seed: int, actions: np.ndarray) -> tuple[list[dict], np.ndarray]:
    """Step ``actions`` [n × 3] from ``reset(seed)``: every step's info and the final qpos, qvel."""
    env.reset(seed=seed)
    infos = [env.step(a)[4] for a in actions]
    return infos, np.r_[env.data.qpos, env.data.qvel]


def _actions(n: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-0.6, 0.6, (n, 3))


def _unloaded_mjcf(tmp_path) -> str:
    """The bundled MJCF without its payload body (an MJCF may leave it out)."""
    text = open(DEFAULT_XML).read()
    start, end = text.index("            <!-- A captured object"), text.index("            </body>\n", text.index(
        '<body name="payload"')) + len("            </body>\n")
    path = tmp_path / "unloaded.xml"
    path.write_text(text[:start] + text[end:])
    assert "payload" not in mujoco.MjModel.from_xml_path(str(path)).names.decode()
    return str(path)


# ------------------------------------------------------------------------------ a payload of 0
def test_a_payload_of_zero_is_todays_env_bit_for_bit(tmp_path):
    """The MJCF's empty payload body, ``payload_mass=0`` and the nominal model change nothing: every step's
    torque and the final state equal the robot without a payload body, exactly; and an episode after a
    loaded one is the fresh env's again (the plant is restored)."""
    actions = _actions(20)
    reference_infos, reference_state = _episode(SpaceManipulatorEnv(xml_file=_unloaded_mjcf(tmp_path), **SHORT), 3,
                                                actions)
    loaded = SpaceManipulatorEnv(**SHORT)
    loaded.reset(seed=3, options={"payload_mass": 50.0, "mass_ratios": [1.1, 0.9, 1.0, 1.2]})
    nominal = SpaceManipulatorEnv(payload_mass=0.0, controller_model="nominal", **SHORT)
    for env in (SpaceManipulatorEnv(**SHORT), nominal, loaded):
        infos, state = _episode(env, 3, actions)
        assert [i["torque_integral"] for i in infos] == [i["torque_integral"] for i in reference_infos]
        assert [i["hand_error"] for i in infos] == [i["hand_error"] for i in reference_infos]
        np.testing.assert_array_equal(state, reference_state)
        assert infos[-1]["payload_mass"] == 0.0 and infos[-1]["payload_estimate"] == 0.0
    np.testing.assert_array_equal(loaded.model.body_mass, SpaceManipulatorEnv().model.body_mass)


# ---------------------------------------------------------------------------------- the plant
def test_mujoco_carries_the_payload_and_conserves_momentum():
    """A loaded plant: MuJoCo's subtree mass has the payload, the momentum stays zero through an episode of
    random actions with the payload unknown to the controller, and the torque grows with the mass."""
    env = SpaceManipulatorEnv(payload_mass=120.0, controller_model="nominal", **SHORT)
    env.reset(seed=5)
    assert env.model.body_subtreemass[env.base_body] == pytest.approx(2150.0 + 120.0)
    drifts = []
    for action in _actions(20, 1):
        info = env.step(action)[4]
        P, L, scale = env.momentum()
        drifts.append(max(np.abs(P).max(), abs(L)) / scale)
    assert max(drifts) < 1e-7  # RK4's truncation error, as the unloaded robot's (test_dynamics)
    assert info["payload_mass"] == 120.0 and info["payload_estimate"] == 0.0
    unloaded = SpaceManipulatorEnv(**SHORT)
    torque = [sum(i["torque_integral"] for i in _episode(e, 5, _actions(20, 1))[0]) for e in (unloaded, env)]
    assert torque[1] > 1.2 * torque[0]


@pytest.mark.parametrize("payload", [25.0, 200.0])
def test_kernel_terms_with_a_payload_equal_the_reference_reduction_of_the_loaded_plant(payload):
    """J*, H*, c*, F of ``chain_model(..., payload_mass)`` (the exact model's chain) against the NumPy
    reference's reduction of the plant that carries the payload (its masses read from MuJoCo's model), at
    random states."""
    env = SpaceManipulatorEnv(payload_mass=payload)
    env.reset()
    reference = PlanarReference(env.model)
    rng = np.random.default_rng(int(payload))
    assert not np.array_equal(env.plant_chain, env.nominal_chain)
    for _ in range(10):
        ours, theirs = terms_match_reduction_at_a_random_state(env, reference, rng)
        com = kernel.com_from_base(env.plant_chain, *env.data.qpos.tolist())
        np.testing.assert_allclose(com, env.data.subtree_com[env.base_body, :2], atol=1e-12)


def test_the_controllers_model_is_the_plants_the_mjcfs_or_the_estimate():
    """exact: the loaded plant's chain; nominal: the MJCF's; estimated: the MJCF's with the estimate, which
    moves to the payload once the hand moves. The plant and the controller's model are separate arrays."""
    chains = {}
    for model in ("exact", "nominal", "estimated"):
        env = SpaceManipulatorEnv(payload_mass=80.0, controller_model=model, **SHORT)
        env.reset(seed=2)
        assert not np.shares_memory(env.controller_model, env.plant_chain)
        chains[model] = env.controller_model.copy()
        if model == "estimated":
            env.step(np.zeros(3))
            chains["after one step"] = env.controller_model.copy()
            assert env.controller.chain is env.controller_model  # the controller reads the updated model
    nominal = chain_constants(mujoco.MjModel.from_xml_path(DEFAULT_XML))
    np.testing.assert_array_equal(chains["exact"], chain_constants(env.model, 80.0))
    np.testing.assert_array_equal(chains["nominal"], nominal)
    np.testing.assert_array_equal(chains["estimated"], nominal)  # nothing measured yet
    np.testing.assert_allclose(chains["after one step"], chains["exact"], rtol=1e-6)


def test_mass_and_inertia_ratios_are_drawn_per_seed_and_reported():
    """Ratios drawn at reset from the settings' ranges, by the seed, apart from the task; reported in
    ``info``; the exact model follows them; reset options override them."""
    env = SpaceManipulatorEnv(mass_ratio_range=(0.8, 1.2), inertia_ratio_range=[0.9, 1.1], **SHORT)
    nominal = SpaceManipulatorEnv(**SHORT)
    _, info = env.reset(seed=11)
    _, again = env.reset(seed=11)
    _, other = env.reset(seed=12)
    np.testing.assert_array_equal(info["mass_ratios"], again["mass_ratios"])
    assert not np.array_equal(info["mass_ratios"], other["mass_ratios"])
    assert np.all((0.8 <= info["mass_ratios"]) & (info["mass_ratios"] <= 1.2))
    assert np.all((0.9 <= info["inertia_ratios"]) & (info["inertia_ratios"] <= 1.1))
    env.reset(seed=11)
    _, nominal_info = nominal.reset(seed=11)
    np.testing.assert_array_equal(env.task.q0, nominal.task.q0)  # the same task as the nominal env's
    np.testing.assert_allclose(env.model.body_mass[env.plant.bodies], nominal.params.masses * info["mass_ratios"])
    np.testing.assert_array_equal(env.params.masses, nominal.params.masses)  # params: the MJCF's robot
    np.testing.assert_array_equal(env.controller_model, chain_constants(env.model))  # exact: the perturbed plant
    _, forced = env.reset(seed=11, options={"mass_ratios": [1, 1, 1, 1], "inertia_ratios": [1, 1, 1, 1]})
    np.testing.assert_array_equal(env.controller_model, nominal.controller_model)
    assert forced["payload_mass"] == 0.0 and nominal_info["mass_ratios"].tolist() == [1.0] * 4


# ------------------------------------------------------------------------------ the estimator
def test_the_estimator_recovers_a_known_mass_at_the_first_tick_of_a_scripted_motion():
    """A loaded plant at a zero-momentum state (joint rates set, base rates from MuJoCo's reduction): one
    tick's measurement gives the mass without noise (to 1e-7: the prior's shrinkage at the estimator's velocity
    resolution), for any instrument along the hand's motion."""
    env = SpaceManipulatorEnv(payload_mass=73.0)
    env.reset()
    rng = np.random.default_rng(4)
    jac = np.zeros((3, 6))
    for _ in range(5):
        set_state(env, random_bent_q(rng), rng.uniform(-0.5, 0.5, 3))
        mujoco.mj_jacSite(env.model, env.data, jac, None, env.hand_site)
        hand_velocity = (jac @ env.data.qvel)[:2]  # MuJoCo's
        turned = np.array([[np.cos(0.5), -np.sin(0.5)], [np.sin(0.5), np.cos(0.5)]]) @ hand_velocity
        estimator = PayloadEstimator(env.nominal_chain)
        estimator.observe(env.data.qpos, env.data.qvel, np.zeros(6), tuple(rng.uniform(0.5, 2.0) * turned))
        assert estimator.estimate == pytest.approx(73.0, rel=1e-7)
    assert PayloadEstimator(env.nominal_chain).estimate == 0.0 and PayloadEstimator(env.nominal_chain).std == np.inf


@pytest.mark.parametrize("noise, after, tolerance", [(0.0, 5, 1e-6), (0.01, 20, 0.05)])
def test_the_estimated_model_learns_the_payload_on_an_episode(noise, after, tolerance):
    """``controller_model="estimated"`` on scripted null-space actions: the estimate after 0.5 s (no noise)
    and after 2 s (1 % noise on the measured velocities, seeded) is the carried mass; the tracking is then
    the exact model's."""
    env = SpaceManipulatorEnv(payload_mass=150.0, controller_model="estimated", velocity_noise=noise, **SHORT)
    estimates = [i["payload_estimate"] for i in _episode(env, 8, _actions(20, 2))[0]]
    assert estimates[after - 1] == pytest.approx(150.0, rel=tolerance)
    assert env.payload_estimate_std < 0.05 * 150.0
    again = [i["payload_estimate"] for i in _episode(env, 8, _actions(20, 2))[0]]
    assert again == estimates  # the noise is seeded by reset


def test_the_estimator_runs_the_same_in_the_compiled_and_the_python_loop():
    from envs.controller import ComputedTorqueController

    results = []
    for compiled in (True, False):
        env = SpaceManipulatorEnv(payload_mass=60.0, controller_model="estimated", velocity_noise=0.01, **SHORT)
        env.controller = ComputedTorqueController(env.model, env.data, env.controller_model, env.loop,
                                                  env.n_substeps, compiled=compiled, estimator=env.estimator)
        infos, state = _episode(env, 1, _actions(20, 3))
        results.append(([i["payload_estimate"] for i in infos], state))
    assert results[0][0] == results[1][0]
    np.testing.assert_array_equal(results[0][1], results[1][1])


# ------------------------------------------------------------------------------- bad values
@pytest.mark.parametrize("kwargs, match", [
    ({"payload_mass": -1.0}, "payload_mass must be a non-negative finite number"),
    ({"payload_mass": float("nan")}, "payload_mass must be a non-negative finite number"),
    ({"payload_mass": float("inf")}, "payload_mass must be a non-negative finite number"),
    ({"controller_model": "oracle"}, "unknown controller_model 'oracle'"),
    ({"mass_ratio_range": (1.2, 0.8)}, "mass_ratio_range must be two positive finite numbers"),
    ({"inertia_ratio_range": (0.0, 1.0)}, "inertia_ratio_range must be two positive finite numbers"),
    ({"mass_ratio_range": (0.9, float("nan"))}, "mass_ratio_range must be two positive finite numbers"),
    ({"velocity_noise": -0.01}, "velocity_noise must be a non-negative finite number"),
])
def test_bad_model_error_settings_raise_a_clear_value_error(kwargs, match):
    with pytest.raises(ValueError, match=match):
        EnvSettings(**kwargs)
    with pytest.raises(ValueError, match=match):
        SpaceManipulatorEnv(**kwargs)


@pytest.mark.parametrize("options, match", [
    ({"payload_mass": -5.0}, "payload_mass must be a non-negative finite number"),
    ({"payload_mass": float("nan")}, "payload_mass must be a non-negative finite number"),
    ({"payload_mass": "heavy"}, "payload_mass must be a non-negative finite number"),
    ({"mass_ratios": [1.0, 1.0]}, "mass_ratios must have 4 elements"),
    ({"inertia_ratios": [1.0, -1.0, 1.0, 1.0]}, "inertia_ratios must be positive"),
    ({"payload": 3.0}, "unknown reset option"),
])
def test_bad_reset_options_raise_a_clear_value_error(options, match):
    env = SpaceManipulatorEnv()
    with pytest.raises(ValueError, match=match):
        env.reset(options=options)


def test_a_payload_needs_a_payload_body(tmp_path):
    with pytest.raises(ValueError, match="no 'payload' body"):
        SpaceManipulatorEnv(xml_file=_unloaded_mjcf(tmp_path), payload_mass=10.0)


# ------------------------------------------------------------------------ twin, keys, policies
def test_the_twin_with_the_payload_follows_the_loaded_plant():
    """The twin whose chain carries the payload (``Twin(settings)`` with ``payload_mass``, and
    ``Twin.from_env`` of the exact model) replays a profile to the MuJoCo episode's torque within 1e-3."""
    env = SpaceManipulatorEnv(payload_mass=100.0, **SHORT)
    twin = Twin(env.settings)
    np.testing.assert_array_equal(twin.chain, Twin.from_env(env).chain)
    tasks = twin.tasks_from_seeds([7])
    speeds = 0.2 * np.sin(np.linspace(0, 3, env.n_steps))
    from policies.optimal import NullProfilePolicy

    info = run_episode(NullProfilePolicy(speeds), env, seed=7).info
    assert info["success"]
    assert twin.rollout(tasks, speeds[None]).torque[0] == pytest.approx(info["episode_torque"], rel=1e-3)


def test_optimum_keys_name_the_plan():
    """The nominal robot's keys are the shipped ones; a payload changes the env's and the plant's key, not the
    nominal plan's."""
    from policies.optimal import DEFAULT_CACHE, load_cache, task_key

    shipped = load_cache(DEFAULT_CACHE)
    plain, loaded = SpaceManipulatorEnv(task="random"), SpaceManipulatorEnv(task="random", payload_mass=50.0,
                                                                              controller_model="nominal")
    plain.reset(seed=1000)
    loaded.reset(seed=1000)
    assert task_key(plain) in shipped
    assert task_key(loaded, "nominal") == task_key(plain)
    keys = {task_key(loaded), task_key(loaded, "plant"), task_key(plain)}
    assert len(keys) == 3
    with pytest.raises(ValueError, match="unknown plan"):
        task_key(loaded, "oracle")


def test_mpc_plans_on_the_estimate_and_resolves_once_it_has_moved():
    """``mpc`` with the estimated model: its re-planning twin's chain is the controller's current model, and
    the plan is solved afresh once the estimate has left the mass of the first plan (nothing)."""
    from policies.mpc import MPC

    env = SpaceManipulatorEnv(payload_mass=100.0, controller_model="estimated", **SHORT)
    mpc = MPC(iterations=2, network="", first_restarts=2)
    resolved = []
    original = MPC.resolve

    def counted(self) -> None:
        resolved.append(self._bound_env().step_count)
        original(self)

    MPC.resolve = counted
    try:
        info = run_episode(mpc, env, seed=VALIDATION_SEED).info
    finally:
        MPC.resolve = original
    assert info["success"]
    assert resolved == [1]  # exact from the first step's ticks, so once
    np.testing.assert_allclose(mpc._planner.chain, env.controller_model, rtol=1e-12)
    assert mpc._planner.chain[-1] == pytest.approx(2150.0 + 100.0)



def test_scoreboard_runs_env_variants_and_marks_their_rows():
    from evaluate.scoreboard import PolicyEntry, evaluate

    rows = evaluate([PolicyEntry("pinv", "pinv")], {"random": [VALIDATION_SEED]}, progress=False,
                    variants={"light": {"duration": 2.0}, "heavy": {"duration": 2.0, "payload_mass": 100.0}})
    assert [r["variant"] for r in rows] == ["light", "heavy"]
    assert rows[1]["episode_torque"] > rows[0]["episode_torque"]
    assert "variant" not in evaluate([PolicyEntry("pinv", "pinv")], {"random": [VALIDATION_SEED]}, progress=False,
                                     variants=None)[0]


# -------------------------------------------------------------------------- the board's command
def test_robustness_command_writes_its_board_and_refuses_bad_input(tmp_path, capsys):
    from evaluate.robustness import main

    out = tmp_path / "board"
    assert main(["--seeds", "1000", "--payloads", "0,50", "--policies", "pinv,rns", "--workers", "1", "--quiet",
                 "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "rns" in text and "50kg" in text and "payload estimate" in text
    for name in ("board.json", "board.csv", "board.txt", "robustness.png", "estimator.png"):
        assert (out / name).is_file()
    board = json.loads((out / "board.json").read_text())
    cells = {(r["policy"], r["payload_mass"], r["controller_model"]): r for r in board["table"]}
    assert cells["pinv", 0.0, "nominal"]["torque_median"] == cells["pinv", 0.0, "exact"]["torque_median"]
    assert cells["pinv", 50.0, "exact"]["successes"] == 1
    assert board["comparisons"]["50"]["infeasible"] == []
    assert board["estimator"][0]["payload_mass"] == 50.0
    before = (out / "board.txt").read_text()
    assert main(["--aggregate-only", "--out", str(out)]) == 0
    assert (out / "board.txt").read_text() == before
    capsys.readouterr()
    for argv, message in ((["--aggregate-only"], "--aggregate-only needs a board.json"),
                          (["--payloads", "-1"], "--payloads must be non-negative"),
                          (["--models", "oracle"], "--models: unknown 'oracle'"),
                          (["--policies", "sac"], "--policies: unknown 'sac'"),
                          (["--seeds", "5"], "--seeds must be evaluation seeds"),
                          (["--velocity-noise", "nan"], "--velocity-noise must be"),
                          (["--workers", "0"], "--workers must be at least 1")):
        assert main([*argv, "--out", str(tmp_path / "no")]) == 2
        err = capsys.readouterr().err
        assert message in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "no").exists()
