"""ArmModel: loading, joint data, key-point kinematics and Jacobians against Pinocchio / finite
differences."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from dlmioc_ros.robot import (
    LWR_BARRETT_KEY_POINTS,
    LWR_DEFAULT_POSTURE,
    LWR_KEY_POINTS,
    ArmModel,
    KeyPoint,
    RobotModelError,
    bundled_urdf_path,
    default_lwr_barrett_model,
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
    np.testing.assert_array_equal(
        arm.joint_indices(["lwr_a7_joint", "lwr_a1_joint", "lwr_a4_joint"]), [6, 0, 3]
    )
    with pytest.raises(RobotModelError):
        arm.joint_indices(["lwr_a8_joint"])


def test_joint_limits_are_the_lwr_data_sheet_values(arm):
    expected = np.array([170, 120, 170, 120, 170, 120, 170], dtype=float) * DEG
    np.testing.assert_allclose(arm.upper, expected, atol=1e-4)  # URDF stores 4 decimals
    np.testing.assert_allclose(arm.lower, -expected, atol=1e-4)
    # 112.5 deg/s everywhere except A5 (180 deg/s).
    np.testing.assert_allclose(
        arm.velocity_limit, np.array([112.5] * 4 + [180.0] + [112.5] * 2) * DEG, atol=1e-4
    )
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
            np.testing.assert_allclose(
                pos[t, k], data.oMf[model.getFrameId(kp.frame)].translation, atol=1e-12
            )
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
    np.testing.assert_allclose(
        rot @ np.swapaxes(rot, 1, 2), np.broadcast_to(np.eye(3), (T, 3, 3)), atol=1e-12
    )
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
    [
        "",
        "   \n\t",
        "garbage",
        "<robot/>",
        '<?xml version="1.0"?><foo/>',
        "<robot name='x'><link",
        "<robot name='x'></robot>",
    ],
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
    reduced = ArmModel.from_urdf_string(
        xml, key_points=LWR_KEY_POINTS, end_effector="lwr_palm", locked_joints=locked
    )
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
    np.testing.assert_allclose(
        reduced.key_point_positions(q_red), full.key_point_positions(q_full), atol=1e-12
    )
    with pytest.raises(RobotModelError):
        ArmModel.from_urdf_string(
            xml, key_points=LWR_KEY_POINTS, end_effector="lwr_palm", locked_joints={"nope": 0.0}
        )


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


# ---------------------------------------------------------------------------- Barrett hand
# Pinocchio's depth-first order over the URDF tree: fingers 2 and 3 hang off the hand directly,
# finger 1 (spread, then flex) after them.
BARRETT_JOINTS = LWR_JOINTS + ("bh_f2_flex_joint", "bh_f3_flex_joint", "bh_spread_joint", "bh_f1_flex_joint")
# Finger geometry of kuka_lwr4_barrett.urdf in the lwr_hand frame: base of each finger, proximal
# and distal link lengths, and the fixed bend between them (rad).
FINGER_BASES = {
    "bh_f1_tip": (0.025, 0.0, 0.09),
    "bh_f2_tip": (-0.0125, 0.0217, 0.09),
    "bh_f3_tip": (-0.0125, -0.0217, 0.09),
}
PROXIMAL, DISTAL, BEND = 0.07, 0.058, 0.8


@pytest.fixture(scope="module")
def hand() -> ArmModel:
    return default_lwr_barrett_model()


def finger_tip_in_hand(tip: str, flex: float, spread: float = 0.0) -> np.ndarray:
    """Closed-form tip position in the lwr_hand frame: flexion about the finger's y axis, spread
    (finger 1 only) about the hand's z axis."""
    reach = PROXIMAL * np.sin(flex) + DISTAL * np.sin(flex + BEND)
    height = PROXIMAL * np.cos(flex) + DISTAL * np.cos(flex + BEND)
    return np.array(FINGER_BASES[tip]) + np.array([reach * np.cos(spread), reach * np.sin(spread), height])


def test_barrett_model_loads_with_11_joints_in_model_order(hand):
    assert hand.n_joints == 11
    assert hand.joint_names == BARRETT_JOINTS
    assert hand.joint_names == tuple(hand.model.names[1:])
    assert hand.key_point_names == tuple(kp.frame for kp in LWR_BARRETT_KEY_POINTS)
    assert {"bh_f1_tip", "bh_f2_tip", "bh_f3_tip"} <= set(hand.key_point_names)
    assert hand.end_effector == "lwr_palm"
    # The rest posture is assigned by name, so it survives the model's joint order.
    by_name = dict(zip(hand.joint_names, hand.default_posture))
    assert by_name == {
        **dict(zip(LWR_JOINTS, LWR_DEFAULT_POSTURE)),
        "bh_spread_joint": 0.5,
        "bh_f1_flex_joint": 0.8,
        "bh_f2_flex_joint": 0.8,
        "bh_f3_flex_joint": 0.8,
    }
    fingers = hand.joint_indices(
        ["bh_spread_joint", "bh_f1_flex_joint", "bh_f2_flex_joint", "bh_f3_flex_joint"]
    )
    np.testing.assert_array_equal(fingers, [9, 10, 7, 8])
    np.testing.assert_allclose(hand.lower[fingers], 0.0)
    np.testing.assert_allclose(hand.upper[fingers], [3.1416, 2.44, 2.44, 2.44])
    assert hand.within_limits(hand.default_posture)
    # The arm part is the plain LWR: same limits.
    arm = default_lwr_model()
    np.testing.assert_array_equal(hand.lower[:7], arm.lower)
    np.testing.assert_array_equal(hand.upper[:7], arm.upper)
    from_file = ArmModel.from_urdf_file(
        bundled_urdf_path("kuka_lwr4_barrett.urdf"),
        key_points=LWR_BARRETT_KEY_POINTS,
        end_effector="lwr_palm",
    )
    assert from_file.joint_names == BARRETT_JOINTS


def test_barrett_finger_tips_follow_the_finger_joints(rng, hand):
    arm_q = random_configs(rng, hand, 1)[0, :7]
    tips = ("bh_f1_tip", "bh_f2_tip", "bh_f3_tip")
    slots = [hand.key_point_names.index(t) for t in tips]
    spread, f1, f2, f3 = hand.joint_indices(
        ["bh_spread_joint", "bh_f1_flex_joint", "bh_f2_flex_joint", "bh_f3_flex_joint"]
    )
    # At q = 0 the hand frame is the world frame shifted up the vertical column (1.1785 m).
    p0 = hand.key_point_positions(np.zeros(11))
    np.testing.assert_allclose(
        p0[slots[0]],
        [0.025 + DISTAL * np.sin(BEND), 0.0, 1.1785 + 0.09 + PROXIMAL + DISTAL * np.cos(BEND)],
        atol=1e-12,
    )
    np.testing.assert_allclose(p0[slots[0]], [0.066607, 0.0, 1.378909], atol=1e-6)
    previous = None
    for values in ((0.5, 0.8, 0.8, 0.8), (0.0, 0.0, 0.0, 0.0), (2.0, 1.9, 0.3, 1.2), (3.0, 0.4, 2.2, 2.4)):
        q = np.zeros(11)
        q[:7] = arm_q
        q[[spread, f1, f2, f3]] = values
        pos = hand.key_point_positions(q)
        p_hand, r_hand, _ = hand.frame_pose(q, "lwr_hand")
        local = (pos[slots] - p_hand[0]) @ r_hand[0]  # rows: R^T (x - p)
        np.testing.assert_allclose(
            local[0], finger_tip_in_hand("bh_f1_tip", values[1], values[0]), atol=1e-12
        )
        np.testing.assert_allclose(local[1], finger_tip_in_hand("bh_f2_tip", values[2]), atol=1e-12)
        np.testing.assert_allclose(local[2], finger_tip_in_hand("bh_f3_tip", values[3]), atol=1e-12)
        if previous is not None:
            # Finger joints move the finger tips by centimetres and leave the arm's key points alone.
            np.testing.assert_array_equal(pos[:5], previous[:5])
            assert np.all(np.linalg.norm(pos[slots] - previous[slots], axis=1) > 0.01)
        previous = pos
    # Only its own joints move a tip: flexing finger 2 leaves fingers 1 and 3 where they were.
    q = hand.default_posture.copy()
    bent = q.copy()
    bent[f2] += 0.6
    before, after = hand.key_point_positions(q), hand.key_point_positions(bent)
    np.testing.assert_array_equal(after[[slots[0], slots[2]]], before[[slots[0], slots[2]]])
    moved = np.linalg.norm(after[slots[1]] - before[slots[1]])
    radius = np.linalg.norm(
        finger_tip_in_hand("bh_f2_tip", 0.0) - FINGER_BASES["bh_f2_tip"]
    )  # tip to flex axis
    assert moved == pytest.approx(2.0 * radius * np.sin(0.3), rel=1e-9)  # chord of a 0.6 rad arc


def test_barrett_jacobians_match_finite_differences(rng, hand):
    h = 1e-6
    q = random_configs(rng, hand, 1)
    kin = hand.key_point_kinematics(q)
    assert kin.jacobians.shape == (1, len(LWR_BARRETT_KEY_POINTS), 3, 11)
    fd = np.empty_like(kin.jacobians)
    for i in range(hand.n_joints):
        e = np.zeros(hand.n_joints)
        e[i] = h
        fd[..., i] = (hand.key_point_positions(q + e) - hand.key_point_positions(q - e)) / (2 * h)
    np.testing.assert_allclose(kin.jacobians, fd, atol=1e-7)
    J = kin.jacobians[0]

    def column(kp, joint):
        return np.linalg.norm(J[hand.key_point_names.index(kp), :, hand.joint_names.index(joint)])

    # A flex column is ω × (tip − axis) with ω ⟂ the finger plane: its norm is the tip's distance
    # from the flex axis, the same in every configuration.
    radius = np.linalg.norm(finger_tip_in_hand("bh_f1_tip", 0.0) - FINGER_BASES["bh_f1_tip"])
    for tip, joint in (
        ("bh_f1_tip", "bh_f1_flex_joint"),
        ("bh_f2_tip", "bh_f2_flex_joint"),
        ("bh_f3_tip", "bh_f3_flex_joint"),
    ):
        assert column(tip, joint) == pytest.approx(radius, rel=1e-9)
    assert column("bh_f1_tip", "bh_spread_joint") > 0.01
    assert column("bh_f2_tip", "bh_spread_joint") == 0.0 and column("bh_f2_tip", "bh_f1_flex_joint") == 0.0
    for kp in hand.key_point_names[:5]:  # arm key points: finger columns exactly zero
        assert all(column(kp, joint) == 0.0 for joint in BARRETT_JOINTS[7:])
    # The palm's 6-D Jacobian too (fingers do not move it).
    pos, rot, jac = hand.frame_pose(q, "lwr_palm", jacobian=True)
    for i in range(hand.n_joints):
        e = np.zeros(hand.n_joints)
        e[i] = h
        p_plus, r_plus, _ = hand.frame_pose(q + e, "lwr_palm")
        p_minus, r_minus, _ = hand.frame_pose(q - e, "lwr_palm")
        np.testing.assert_allclose(jac[0, :3, i], (p_plus[0] - p_minus[0]) / (2 * h), atol=1e-7)
        np.testing.assert_allclose(jac[0, 3:, i], pin.log3(r_plus[0] @ r_minus[0].T) / (2 * h), atol=1e-7)
    np.testing.assert_array_equal(jac[0, :, 7:], 0.0)
    assert np.abs(J).max() > 0.3


# ---------------------------------------------------------------------------- batch kinematics
# A test arm with what the bundled ones lack: a prismatic joint, tilted revolute axes, a branch.
_MIXED_URDF = """<robot name="mixed">
  <link name="base"/><link name="l1"/><link name="l2"/><link name="l3"/><link name="tip"/><link name="side"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>
    <origin xyz="0.1 0 0.3" rpy="0.2 -0.1 0.4"/><axis xyz="0.3 0.5 0.8"/>
    <limit lower="-2" upper="2" effort="1" velocity="1"/></joint>
  <joint name="j2" type="prismatic"><parent link="l1"/><child link="l2"/>
    <origin xyz="0 0.2 0.1" rpy="0 0.5 0"/><axis xyz="1 1 0"/>
    <limit lower="-0.3" upper="0.3" effort="1" velocity="1"/></joint>
  <joint name="j3" type="revolute"><parent link="l2"/><child link="l3"/>
    <origin xyz="0.3 0 0" rpy="-0.3 0 0.2"/><axis xyz="0 1 0"/>
    <limit lower="-2" upper="2" effort="1" velocity="1"/></joint>
  <joint name="j4" type="prismatic"><parent link="l3"/><child link="tip"/>
    <origin xyz="0 0 0.2"/><axis xyz="0 0 1"/><limit lower="0" upper="0.1" effort="1" velocity="1"/></joint>
  <joint name="j5" type="revolute"><parent link="l2"/><child link="side"/>
    <origin xyz="0 0.1 0"/><axis xyz="1 0 0"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
</robot>"""


def _komo_panda() -> ArmModel:
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[2] / "benchmarks" / "vs_komo.py"
    spec = importlib.util.spec_from_file_location("benchmark_vs_komo_model", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.panda_model()


_EVERY_ROBOT = pytest.mark.parametrize(
    "build",
    [
        default_lwr_model,
        default_lwr_barrett_model,
        _komo_panda,
        lambda: ArmModel.from_urdf_string(
            _MIXED_URDF, key_points=[KeyPoint("tip", 0.02), KeyPoint("side", 0.02)], end_effector="tip"
        ),
    ],
    ids=["lwr", "lwr_barrett", "panda_vs_komo", "mixed_prismatic_branch"],
)


@_EVERY_ROBOT
def test_batch_kinematics_matches_pinocchio_to_1e12(build, rng):
    model = build()
    assert model._batch is not None  # every bundled and test robot takes the batch path
    frames = list(range(model.model.nframes))  # every frame, fixed ones included
    rotations = tuple(range(0, len(frames), 3))
    for count in (4, 37):  # the batch path (>= _BATCH_MIN_CONFIGURATIONS)
        Q = random_configs(rng, model, count, shrink=1.0)
        batch = model.kinematics(Q, frames, jacobians=True, rotations=rotations)
        reference = model.kinematics_reference(Q, frames, jacobians=True, rotations=rotations)
        for ours, theirs in zip(batch, reference):
            np.testing.assert_allclose(ours, theirs, rtol=0, atol=1e-12)
        positions = model.kinematics(Q, frames, jacobians=False)
        np.testing.assert_allclose(positions[0], reference[0], rtol=0, atol=1e-12)
        assert positions[2] is None
    # Against Pinocchio's own frame Jacobian (LOCAL_WORLD_ALIGNED), not only our reference path.
    q = Q[0]
    pin.computeJointJacobians(model.model, model.data, q)
    pin.updateFramePlacements(model.model, model.data)
    for f, fid in enumerate(frames):
        J = pin.getFrameJacobian(model.model, model.data, fid, pin.LOCAL_WORLD_ALIGNED)
        np.testing.assert_allclose(batch[2][0, f], J, rtol=0, atol=1e-12)


@_EVERY_ROBOT
def test_factored_frame_jacobians_expand_and_project_like_the_dense_ones(build, rng):
    # The planner's path: FrameJacobians (twists at the world origin + support mask), on the batch
    # path (37 configurations) and the Pinocchio one (2 < _BATCH_MIN_CONFIGURATIONS).
    model = build()
    frames = list(range(model.model.nframes))
    for count in (2, 37):
        Q = random_configs(rng, model, count, shrink=1.0)
        pos, rot, factored = model.frame_kinematics(Q, frames, jacobians=True, rotations=(0, 2))
        ref_pos, ref_rot, dense = model.kinematics_reference(Q, frames, jacobians=True, rotations=(0, 2))
        np.testing.assert_allclose(pos, ref_pos, rtol=0, atol=1e-12)
        np.testing.assert_allclose(rot, ref_rot, rtol=0, atol=1e-12)
        assert factored is not None and factored.shape == dense.shape
        np.testing.assert_allclose(factored.dense(), dense, rtol=0, atol=1e-12)
        # Indexing expands exactly what the same index of the dense array holds.
        some = np.array([len(frames) - 1, 0, len(frames) // 2])
        for key in (
            (-1, 3, slice(None, 3)),
            (slice(1, None), some, slice(None, 3)),
            (slice(None), 2, slice(3, None)),
            (0, some),
            (slice(None), slice(1, 4), 1, 0),
        ):
            np.testing.assert_allclose(factored[key], dense[key], rtol=0, atol=1e-12)
        with pytest.raises(IndexError):
            factored[np.array([0, 1]), some]
        # project: uᵀ J_lin without the dense Jacobians.
        u = rng.normal(size=(count, len(some), 3))
        expected = np.einsum("tkr,tkrn->tkn", u, dense[:, some, :3])
        np.testing.assert_allclose(factored.project(u, some), expected, rtol=0, atol=1e-12)
        later = factored.configurations(slice(1, None))
        np.testing.assert_allclose(later.dense(), dense[1:], rtol=0, atol=1e-12)
    assert model.frame_kinematics(Q, frames, jacobians=False)[2] is None
