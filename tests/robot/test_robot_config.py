"""Any arm: planned joints from the end effector, held joints, robot files, defaults that fit."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from dlmioc_ros.learning import PlannerSpec
from dlmioc_ros.planning import MotionOptimizer, ParameterSpace, PlannerOptions, PlanningContext, PositionGoal
from dlmioc_ros.resources import resolve_uri, sample_bags_path, share_path
from dlmioc_ros.robot import LWR_DEFAULT_POSTURE, RobotModelError, bundled_urdf_path
from dlmioc_ros.robot.config import RobotConfig, load_robot_file
from dlmioc_ros.robot.joints import chain_joints, mimic_joints, plan_joints

ROBOTS = Path(__file__).resolve().parents[2] / "dlmioc_ros" / "robots"
GRIPPER = ROBOTS / "arm6_gripper.yaml"
ARM6 = tuple(f"arm6_j{i}" for i in range(1, 7))
XML = (ROBOTS / "arm6_gripper.urdf").read_text()


def test_the_chain_to_the_end_effector_is_planned_and_the_fingers_are_held():
    full = pin.buildModelFromXML(XML)
    assert full.nq == 8
    assert chain_joints(full, "gripper_palm") == ARM6
    mimics = mimic_joints(XML)
    assert mimics["finger_right_joint"].leader == "finger_left_joint"
    plan = plan_joints(full, "gripper_palm", mimics=mimics)
    assert plan.planned == ARM6
    assert plan.held == (("finger_left_joint", 0.02), ("finger_right_joint", 0.02))  # mid-range, mimic
    plan = plan_joints(full, "gripper_palm", configured={"finger_left_joint": 0.03}, mimics=mimics)
    assert dict(plan.held) == {"finger_left_joint": 0.03, "finger_right_joint": 0.03}  # the mimic follows
    latest = {"finger_left_joint": 0.01, "finger_right_joint": 0.011, "arm6_j1": 0.3, "other": 5.0}
    plan = plan_joints(
        full, "gripper_palm", configured={"finger_left_joint": 0.03}, latest=latest, mimics=mimics
    )
    assert dict(plan.held) == {"finger_left_joint": 0.01, "finger_right_joint": 0.011}  # joint state first


def test_planned_joints_override_and_their_errors():
    full = pin.buildModelFromXML(XML)
    mimics = mimic_joints(XML)
    plan = plan_joints(full, "gripper_palm", planned=["arm6_j3", "arm6_j1", "arm6_j2"], mimics=mimics)
    assert plan.planned == ("arm6_j1", "arm6_j2", "arm6_j3")  # model order
    assert [n for n, _ in plan.held] == [
        "arm6_j4",
        "arm6_j5",
        "arm6_j6",
        "finger_left_joint",
        "finger_right_joint",
    ]
    with pytest.raises(RobotModelError, match=r"planned_joints \['nope'\] are not movable joints"):
        plan_joints(full, "gripper_palm", planned=["nope"])
    with pytest.raises(RobotModelError, match="'finger_right_joint' mimics 'finger_left_joint'"):
        plan_joints(full, "gripper_palm", planned=[*ARM6, "finger_right_joint"], mimics=mimics)
    with pytest.raises(RobotModelError, match="follows planned joint 'finger_left_joint'"):
        plan_joints(full, "gripper_palm", planned=[*ARM6, "finger_left_joint"], mimics=mimics)
    with pytest.raises(
        RobotModelError, match=r"held joint 'finger_left_joint' at 0.5 is outside its limits \[0, 0.04\]"
    ):
        plan_joints(full, "gripper_palm", configured={"finger_left_joint": 0.5})


def test_the_gripper_robot_file_builds_a_six_joint_planner_that_reaches_its_goal():
    spec = PlannerSpec.from_robot(RobotConfig.from_file(GRIPPER), PlannerOptions(horizon=15))
    model = spec.build_model()
    assert model.joint_names == ARM6
    assert spec.held_joints == (("finger_left_joint", 0.02), ("finger_right_joint", 0.02))
    assert ParameterSpace(model.joint_names).names[:6] == tuple(f"joint_velocity/{n}" for n in ARM6)
    q0 = np.asarray(model.default_posture)
    np.testing.assert_allclose(q0, [0.0, 0.4, 1.2, 0.0, 0.9, 0.0])
    # the base is off the origin: with all joints at 0 the palm stands straight above (0.25, -0.15)
    np.testing.assert_allclose(
        model.end_effector_positions(np.zeros((1, 6)))[0],
        [0.25 + 0.03 * np.cos(0.4), -0.15 + 0.03 * np.sin(0.4), 1.29],
    )
    # the held finger tip sits 0.01 + 0.02 m beside the palm axis
    tips = model.key_point_positions(np.zeros(6))
    assert tips[-1][2] == pytest.approx(0.05 + 0.12 + 0.14 + 0.42 + 0.18 + 0.20 + 0.08 + 0.02 + 0.06 + 0.05)
    goal = model.end_effector_positions(q0[None])[0] + np.array([-0.1, 0.15, 0.05])
    result = MotionOptimizer(model, spec.options).solve(
        PlanningContext(q_start=q0, goal=PositionGoal(position=goal)),
        (space := ParameterSpace(model.joint_names)).decode(space.default_theta()),
    )
    assert result.success
    assert np.linalg.norm(model.end_effector_positions(result.trajectory[-1:])[0] - goal) < 1e-3
    assert (
        spec.fingerprint()
        != PlannerSpec.from_robot(
            RobotConfig.from_values({**load_robot_file(GRIPPER), "held_positions": [0.03]}), spec.options
        ).fingerprint()
    )


def test_the_lwr_robot_file_is_the_bundled_default_bit_for_bit():
    options = PlannerOptions()
    from_file = PlannerSpec.from_robot(RobotConfig.from_file(ROBOTS / "kuka_lwr4.yaml"), options)
    bundled = PlannerSpec.bundled_lwr(options)
    assert from_file.fingerprint() == bundled.fingerprint()
    assert PlannerSpec.from_robot(RobotConfig.from_values({}), options).fingerprint() == bundled.fingerprint()


def test_defaults_that_fit_the_robot():
    values = load_robot_file(GRIPPER)
    # empty posture: mid-range; the LWR's default posture does not apply to another robot's joints
    for posture in ([], None, list(LWR_DEFAULT_POSTURE)):
        robot = RobotConfig.from_values({**values, "default_posture": posture}).resolve()
        np.testing.assert_allclose(robot.default_posture, [0.0] * 6)
    # empty posture on the LWR: mid-range too; the LWR default: its rest posture
    assert RobotConfig.from_values({"default_posture": []}).resolve().default_posture == (0.0,) * 7
    assert RobotConfig.from_values({}).resolve().default_posture == LWR_DEFAULT_POSTURE
    # key points without radii: one default radius each (the declared six LWR radii count as none)
    for radii in ([], None, [0.07, 0.07, 0.065, 0.065, 0.05, 0.04]):
        robot = RobotConfig.from_values(
            {
                **values,
                "key_points": ["arm6_elbow", "gripper_palm", "finger_left_tip"],
                "key_point_radii": radii,
            }
        )
        assert [kp.radius for kp in robot.key_points] == [0.05, 0.05, 0.05]
    lwr = RobotConfig.from_values({"key_points": ["lwr_elbow", "lwr_palm"], "key_point_radii": []})
    assert [kp.radius for kp in lwr.key_points] == [0.07, 0.05]


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (
            {"default_posture": [0.0, 0.4, 2.8, 0.0, 0.9, 0.0]},
            r"default_posture: joint 'arm6_j3' = 2.8 is outside its limits \[-2.6, 2.6\]",
        ),
        ({"default_posture": [0.0] * 8}, r"default_posture has 8 values for the 6 planned joints"),
        ({"key_point_radii": [0.1, 0.2]}, "key_point_radii has 2 entries for 6 key_points"),
        ({"end_effector": "hand"}, "unknown frame 'hand'"),
        (
            {"key_points": ["arm6_elbow", "nowhere"], "key_point_radii": []},
            r"key_points: unknown frame 'nowhere'",
        ),
        (
            {"held_joints": ["finger_left_joint", "arm6_j1"], "held_positions": [0.0, 0.0]},
            r"held_joints \['arm6_j1'\] are planned",
        ),
        ({"held_positions": []}, "held_positions has 0 entries for 1 held_joints"),
        ({"urdf_path": "/nonexistent/arm.urdf"}, "urdf_path: cannot read"),
        ({"planned_joints": ["arm6_j1", "arm6_j1"]}, "repeat a joint"),
    ],
)
def test_a_wrong_robot_file_names_the_parameter(change, message):
    with pytest.raises(RobotModelError, match=message):
        RobotConfig.from_values({**load_robot_file(GRIPPER), **change}).resolve()


def test_robot_files_are_read_from_the_ros_params_layout(tmp_path):
    assert load_robot_file(GRIPPER)["end_effector"] == "gripper_palm"
    node_block = tmp_path / "node.yaml"
    node_block.write_text("planner:\n  ros__parameters:\n    end_effector: lwr_palm\n")
    assert load_robot_file(node_block) == {"end_effector": "lwr_palm"}
    typo = tmp_path / "typo.yaml"
    typo.write_text("/**:\n  ros__parameters:\n    keypoints: [lwr_palm]\n")
    with pytest.raises(RobotModelError, match=r"unknown parameters \['keypoints'\]"):
        load_robot_file(typo)
    flat = tmp_path / "flat.yaml"
    flat.write_text("end_effector: lwr_palm\n")
    with pytest.raises(RobotModelError, match="ros__parameters"):
        load_robot_file(flat)


def test_package_data_is_found_by_uri():
    assert (
        resolve_uri("package://dlmioc_ros/robots/kuka_lwr4.urdf").read_text()
        == bundled_urdf_path().read_text()
    )
    assert (sample_bags_path() / "demo_0001").is_dir()
    assert share_path("robots/arm6_gripper.yaml").is_file()
