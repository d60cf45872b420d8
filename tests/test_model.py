"""The compiled MJCF against the paper's §4 numbers, and the model's structure."""

from __future__ import annotations

import os

import mujoco
import numpy as np
import pytest

from envs.dynamics import ARM_JOINTS, BASE_JOINTS, robot_parameters, validate_model
from envs.settings import DEFAULT_XML


@pytest.fixture(scope="module")
def model() -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_path(DEFAULT_XML)


def test_parameters_match_paper(model):
    p = robot_parameters(model)
    np.testing.assert_allclose(p.masses, [2000, 50, 50, 50])
    np.testing.assert_allclose(p.inertias_zz, [2040, 26, 26, 26])
    np.testing.assert_allclose(p.link_lengths, [2.5, 2.5, 2.5])
    np.testing.assert_allclose(p.com_offsets, [1.25, 1.25, 1.25])  # uniform rods
    assert p.mount_offset == pytest.approx(3.5 / 2)
    # The inertias are those of uniform rods, m·l²/12 (to the paper's rounding).
    np.testing.assert_allclose(p.inertias_zz[1:], 50 * 2.5**2 / 12, rtol=2e-3)
    assert p.inertias_zz[0] == pytest.approx(2000 * 3.5**2 / 12, rel=2e-3)


def test_structure(model):
    validate_model(model)
    names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, i) for i in range(model.njnt)]
    assert names == list(BASE_JOINTS + ARM_JOINTS)
    assert np.all(model.opt.gravity == 0)
    assert model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONTACT
    assert not np.any(model.dof_damping) and not np.any(model.dof_armature)
    assert not np.any(model.actuator_ctrllimited)


def test_joint_zero_stretches_arm_along_base_axis(model):
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    hand = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "hand")
    np.testing.assert_allclose(data.site_xpos[hand], [1.75 + 7.5, 0, 0], atol=1e-12)
    data.qpos[3] = np.pi / 2  # positive is counter-clockwise
    mujoco.mj_forward(model, data)
    np.testing.assert_allclose(data.site_xpos[hand][:2], [1.75, 7.5], atol=1e-12)


def test_validate_rejects_other_models(tmp_path):
    xml = open(DEFAULT_XML).read().replace('<joint name="q3" type="hinge" axis="0 0 1"/>',
                                           '<joint name="q3" type="hinge" axis="0 0 1"/><joint name="q4" type="hinge" axis="0 0 1"/>')
    bad = mujoco.MjModel.from_xml_string(xml)
    with pytest.raises(ValueError, match="6 degrees of freedom"):
        validate_model(bad)
    damped = mujoco.MjModel.from_xml_string(open(DEFAULT_XML).read().replace('damping="0"', 'damping="1"'))
    with pytest.raises(ValueError, match="momentum"):
        validate_model(damped)


def test_mjcf_is_a_plain_file():
    assert os.path.isfile(DEFAULT_XML)
    spec = mujoco.MjSpec.from_file(DEFAULT_XML)  # what `python -m mujoco.viewer --mjcf=PATH` loads
    assert spec.compile().nv == 6
