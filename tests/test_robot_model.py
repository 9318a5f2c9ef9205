"""ArmModel: loading, joint data, key-point kinematics and Jacobians against Pinocchio / finite differences."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from dlmioc_ros.robot import (
    LWR_DEFAULT_POSTURE,
    LWR_KEY_POINTS,
    ArmModel,
    KeyPoint,
    RobotModelError,
    bundled_urdf_path,
    default_lwr_model,
)

LWR_JOINTS = tuple(f"lwr_a{i}_joint" for i in range(1, 8))
DEG = np.pi / 180.0


@pytest.fixture(scope="module")
def arm() -> ArmModel:
    return default_lwr_model()


def random_configs(rng: np.random.Generator, arm: ArmModel, count: int, shrink: float = 0.9) -> np.ndarray:
    """Configurations uniformly inside ``shrink`` × the joint range."""
    mid = 0.5 * (arm.lower + arm.upper)
    half = 0.5 * (arm.upper - arm.lower) * shrink
    return mid + half * rng.uniform(-1.0, 1.0, size=(count, arm.n_joints))


# ---------------------------------------------------------------------------- loading
def test_bundled_urdf_loads_from_path_and_string_identically(rng):
    path = bundled_urdf_path()
    assert path.is_file() and path.suffix == ".urdf"
    from_file = ArmModel.from_urdf_file(path, key_points=LWR_KEY_POINTS, end_effector="lwr_palm")
    from_xml = ArmModel.from_urdf_string(path.read_text(), key_points=LWR_KEY_POINTS, end_effector="lwr_palm")
    assert from_file.n_joints == from_xml.n_joints == 7
    assert from_file.joint_names == from_xml.joint_names
    q = random_configs(rng, from_file, 5)
    np.testing.assert_allclose(from_file.key_point_positions(q), from_xml.key_point_positions(q), atol=1e-12)


def test_joint_names_and_order_come_from_the_model(arm):
    assert arm.joint_names == LWR_JOINTS
    assert arm.joint_names == tuple(arm.model.names[1:])
    # Reordering the lookup follows the model's order, not the request's.
    np.testing.assert_array_equal(arm.joint_indices(["lwr_a7_joint", "lwr_a1_joint", "lwr_a4_joint"]), [6, 0, 3])
    with pytest.raises(RobotModelError):
        arm.joint_indices(["lwr_a8_joint"])


def test_joint_limits_are_the_lwr_data_sheet_values(arm):
    expected = np.array([170, 120, 170, 120, 170, 120, 170], dtype=float) * DEG
    np.testing.assert_allclose(arm.upper, expected, atol=1e-4)  # URDF stores 4 decimals
    np.testing.assert_allclose(arm.lower, -expected, atol=1e-4)
    # 112.5 deg/s everywhere except A5 (180 deg/s).
    np.testing.assert_allclose(arm.velocity_limit, np.array([112.5] * 4 + [180.0] + [112.5] * 2) * DEG, atol=1e-4)
    np.testing.assert_allclose(arm.default_posture, LWR_DEFAULT_POSTURE)
    assert arm.within_limits(arm.default_posture)
    assert not arm.within_limits(arm.upper + 1e-3)
    assert arm.within_limits(arm.upper + 1e-3, tolerance=2e-3)


# ---------------------------------------------------------------------------- kinematics
def test_key_point_positions_match_pinocchio(rng, arm):
    qs = random_configs(rng, arm, 12)
    pos = arm.key_point_positions(qs)
    assert pos.shape == (12, len(LWR_KEY_POINTS), 3)
    model = arm.model
    data = model.createData()  # independent of the ArmModel's cached data
    for t, q in enumerate(qs):
        pin.framesForwardKinematics(model, data, q)
        for k, kp in enumerate(LWR_KEY_POINTS):
            np.testing.assert_allclose(pos[t, k], data.oMf[model.getFrameId(kp.frame)].translation, atol=1e-12)
    # A single (n,) configuration gives (K, 3).
    np.testing.assert_allclose(arm.key_point_positions(qs[3]), pos[3], atol=1e-14)
    # The configurations are not degenerate: key points move by decimetres across them.
    assert np.ptp(pos[:, -1], axis=0).max() > 0.3


def test_key_point_positions_at_zero_are_the_vertical_column(arm):
    # At q = 0 the LWR stands straight up: every key point lies on the z axis.
    pos = arm.key_point_positions(np.zeros(7))
    np.testing.assert_allclose(pos[:, :2], 0.0, atol=1e-12)
    fingertip_height = pos[arm.key_point_names.index("lwr_fingertip"), 2]
    # 0.11 + 0.2005 + 0.40 + 0.39 + wrist-flange + hand: well above 1.1 m.
    assert 1.1 < fingertip_height < 1.6


def test_translational_jacobians_match_finite_differences(rng, arm):
    T, h = 6, 1e-6
    qs = random_configs(rng, arm, T)
    kin = arm.key_point_kinematics(qs)
    assert kin.jacobians.shape == (T, len(LWR_KEY_POINTS), 3, 7)
    fd = np.empty_like(kin.jacobians)
    for i in range(arm.n_joints):
        e = np.zeros(arm.n_joints)
        e[i] = h
        # All T configurations at once.
        fd[..., i] = (arm.key_point_positions(qs + e) - arm.key_point_positions(qs - e)) / (2 * h)
    np.testing.assert_allclose(kin.jacobians, fd, atol=1e-7)
    assert np.abs(kin.jacobians).max() > 0.3  # not trivially zero
    assert arm.key_point_kinematics(qs, jacobians=False).jacobians is None


def test_frame_pose_rotation_and_angular_jacobian_match_finite_differences(rng, arm):
    T, h = 5, 1e-6
    qs = random_configs(rng, arm, T)
    pos, rot, jac = arm.frame_pose(qs, "lwr_palm", jacobian=True)
    assert pos.shape == (T, 3) and rot.shape == (T, 3, 3) and jac.shape == (T, 6, 7)
    np.testing.assert_allclose(rot @ np.swapaxes(rot, 1, 2), np.broadcast_to(np.eye(3), (T, 3, 3)), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(rot), 1.0, atol=1e-12)
    model, data = arm.model, arm.model.createData()
    fid = model.getFrameId("lwr_palm")
    for t, q in enumerate(qs):
        pin.framesForwardKinematics(model, data, q)
        np.testing.assert_allclose(rot[t], data.oMf[fid].rotation, atol=1e-12)
        np.testing.assert_allclose(pos[t], data.oMf[fid].translation, atol=1e-12)
    np.testing.assert_allclose(arm.end_effector_positions(qs), pos, atol=1e-14)
    for i in range(arm.n_joints):
        e = np.zeros(7)
        e[i] = h
        p_plus, r_plus, _ = arm.frame_pose(qs + e, fid)
        p_minus, r_minus, _ = arm.frame_pose(qs - e, fid)
        np.testing.assert_allclose(jac[:, :3, i], (p_plus - p_minus) / (2 * h), atol=1e-7)
        for t in range(T):
            # World-frame angular velocity: R(q+h e_i) R(q-h e_i)^T = exp([2h ω]).
            omega = pin.log3(r_plus[t] @ r_minus[t].T) / (2 * h)
            np.testing.assert_allclose(jac[t, 3:, i], omega, atol=1e-7)
            one_sided = pin.log3(r_plus[t] @ rot[t].T) / h
            np.testing.assert_allclose(jac[t, 3:, i], one_sided, atol=1e-5)
    assert np.abs(jac[:, 3:]).max() > 0.5


def test_frame_pose_accepts_a_frame_id(rng, arm):
    q = random_configs(rng, arm, 3)
    by_name = arm.frame_pose(q, "lwr_elbow")
    by_id = arm.frame_pose(q, arm.frame_id("lwr_elbow"))
    np.testing.assert_array_equal(by_name[0], by_id[0])
    np.testing.assert_array_equal(by_name[1], by_id[1])
    assert by_name[2] is None


# ---------------------------------------------------------------------------- errors
def test_unknown_frame_raises_robot_model_error(arm):
    with pytest.raises(RobotModelError, match="no_such_frame"):
        arm.frame_id("no_such_frame")
    with pytest.raises(RobotModelError):
        arm.frame_pose(np.zeros(7), "no_such_frame")
    with pytest.raises(RobotModelError):
        default_lwr_model(key_points=(KeyPoint("lwr_elbow", 0.05), KeyPoint("lwr_nonexistent", 0.05)))
    with pytest.raises(RobotModelError):
        ArmModel.from_urdf_file(bundled_urdf_path(), key_points=LWR_KEY_POINTS, end_effector="lwr_gripper")


@pytest.mark.parametrize(
    "xml",
    ["", "   \n\t", "garbage", "<robot/>", '<?xml version="1.0"?><foo/>', "<robot name='x'><link", "<robot name='x'></robot>"],
)
def test_empty_or_garbage_robot_description_raises(xml):
    with pytest.raises(RobotModelError):
        ArmModel.from_urdf_string(xml, key_points=[KeyPoint("a")], end_effector="a")


def test_description_without_active_joints_raises():
    xml = "<robot name='x'><link name='a'/></robot>"
    with pytest.raises(RobotModelError):
        ArmModel.from_urdf_string(xml, key_points=[KeyPoint("a")], end_effector="a")


def test_missing_urdf_file_raises(tmp_path):
    with pytest.raises(RobotModelError):
        ArmModel.from_urdf_file(tmp_path / "missing.urdf", key_points=LWR_KEY_POINTS, end_effector="lwr_palm")


def test_key_point_validation():
    with pytest.raises(ValueError):
        KeyPoint("")
    with pytest.raises(ValueError):
        KeyPoint("lwr_palm", -0.01)
    with pytest.raises(ValueError):
        KeyPoint("lwr_palm", float("nan"))


def test_locked_joints_reduce_the_model(rng):
    xml = bundled_urdf_path().read_text()
    locked = {"lwr_a3_joint": 0.3, "lwr_a7_joint": -0.2}
    reduced = ArmModel.from_urdf_string(xml, key_points=LWR_KEY_POINTS, end_effector="lwr_palm", locked_joints=locked)
    full = default_lwr_model()
    assert reduced.n_joints == 5
    assert reduced.joint_names == tuple(j for j in LWR_JOINTS if j not in locked)
    assert reduced.lower.shape == reduced.upper.shape == (5,)
    # Same kinematics as the full model with those joints held at the locked values.
    q_red = random_configs(rng, reduced, 4)
    q_full = np.zeros((4, 7))
    free = full.joint_indices(reduced.joint_names)
    q_full[:, free] = q_red
    q_full[:, 2], q_full[:, 6] = 0.3, -0.2
    np.testing.assert_allclose(reduced.key_point_positions(q_red), full.key_point_positions(q_full), atol=1e-12)
    with pytest.raises(RobotModelError):
        ArmModel.from_urdf_string(xml, key_points=LWR_KEY_POINTS, end_effector="lwr_palm", locked_joints={"nope": 0.0})


def test_wrong_configuration_shape_raises_value_error(arm):
    for bad in (np.zeros(6), np.zeros((3, 8)), np.zeros((2, 3, 7)), np.zeros(0)):
        with pytest.raises(ValueError):
            arm.key_point_positions(bad)
        with pytest.raises(ValueError):
            arm.frame_pose(bad, "lwr_palm")
    with pytest.raises(ValueError):
        default_lwr_model().__class__.from_urdf_file(
            bundled_urdf_path(), key_points=LWR_KEY_POINTS, end_effector="lwr_palm", default_posture=[0.0] * 6
        )
