"""vx300s kinematics, the joint-trajectory follower and the arm's mount file, without ROS."""

import numpy as np
import pytest
import yaml

from osf_interfaces.calibration_file import CalibrationFileError, load_robot_mount
from osf_sim_bridge.arm_in_loop import SimulatedArm
from osf_viperx.joint_trajectory import JointPath, TrajectoryError, TrajectoryFollower
from osf_viperx.vx300s import (
    BODY_RADII,
    HOME,
    JOINT_NAMES,
    JOINT_POINTS,
    LOWER,
    SLEEP_POSE,
    UPPER,
    IKError,
    PusherKinematics,
    forward_kinematics,
    load_mount,
    space_jacobian,
    within_limits,
)

from ros_harness import REPO

MOUNT_FILE = REPO / "calib" / "vx300s_mount.yaml"


@pytest.fixture(scope="module")
def kinematics():
    return PusherKinematics(load_mount(MOUNT_FILE))


def test_fk_at_home_is_the_home_pose():
    np.testing.assert_allclose(forward_kinematics(np.zeros(6)), HOME, atol=1e-12)


def test_fk_agrees_with_pybullets_own_model_of_the_arm(kinematics):
    rng = np.random.default_rng(0)
    with SimulatedArm(kinematics.table_from_base) as sim:
        for _ in range(10):
            q = rng.uniform(LOWER, UPPER)
            sim.arm.reset(q)
            np.testing.assert_allclose(sim.tip(), kinematics.tip(q), atol=1e-6)


def test_the_body_capsules_follow_pybullets_links(kinematics):
    """What camera_ingest keeps out of background masks is where the simulated arm's links
    are: each capsule starts at its link's frame in PyBullet's own forward kinematics, runs
    along the link, and the chain ends at the end-effector."""
    import pybullet as pb
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(1)
    with SimulatedArm(kinematics.table_from_base) as sim:
        for _ in range(5):
            q = rng.uniform(LOWER, UPPER)
            sim.arm.reset(q)
            segments, radii = kinematics.body(q)
            assert segments.shape == (8, 2, 3) and np.array_equal(radii[:7], BODY_RADII)
            assert radii[7] == kinematics.tool.radius
            np.testing.assert_allclose(segments[0, 0], kinematics.table_from_base[:3, 3])
            for link in range(6):
                state = pb.getLinkState(sim.arm.body, link, computeForwardKinematics=1,
                                        physicsClientId=sim.arm.client)
                start, turn = np.array(state[4]), Rotation.from_quat(state[5])
                np.testing.assert_allclose(segments[link + 1, 0], start, atol=1e-6)
                # the link's own axis, in its frame, is where the segment points
                along = turn.inv().apply(segments[link + 1, 1] - start)
                home = np.vstack([JOINT_POINTS, HOME[:3, 3]])
                np.testing.assert_allclose(along, home[link + 1] - home[link], atol=1e-6)
            np.testing.assert_allclose(segments[1:-1, 1], segments[2:, 0], atol=1e-9)
            end = kinematics.table_from_base @ forward_kinematics(q)
            np.testing.assert_allclose(segments[-2, 1], end[:3, 3], atol=1e-9)
            # the pusher, last, from the end-effector to PyBullet's own tip
            np.testing.assert_allclose(segments[-1, 1], sim.tip(), atol=1e-6)


def test_space_jacobian_matches_finite_differences():
    rng = np.random.default_rng(1)
    q = rng.uniform(LOWER, UPPER) * 0.7
    J, T = space_jacobian(q)
    eps = 1e-6
    for i in range(6):
        dq = np.zeros(6)
        dq[i] = eps
        dT = (forward_kinematics(q + dq) - forward_kinematics(q - dq)) / (2 * eps)
        twist = dT @ np.linalg.inv(T)  # [w]x and v of the space twist
        w = np.array([twist[2, 1], twist[0, 2], twist[1, 0]])
        np.testing.assert_allclose(J[:3, i], w, atol=1e-6)
        np.testing.assert_allclose(J[3:, i], twist[:3, 3], atol=1e-6)


@pytest.mark.parametrize("height", [0.005, 0.08])
def test_ik_then_fk_returns_the_target_over_the_table(kinematics, height):
    seed = np.array([0.0, 0.0, 0.5, 0.0, 1.0, 0.0])
    worst = 0.0
    for x in np.linspace(-0.2, 0.2, 9):
        for y in np.linspace(-0.2, 0.2, 9):
            target = np.array([x, y, height])
            q = kinematics.solve(target, seed)
            assert within_limits(q)
            worst = max(worst, float(np.linalg.norm(kinematics.tip(q) - target)))
            assert kinematics.tilt(q) < np.radians(0.5)
            seed = q
    assert worst < 1e-3


def test_ik_refuses_what_it_cannot_reach(kinematics):
    seed = np.array([0.0, 0.0, 0.5, 0.0, 1.0, 0.0])
    with pytest.raises(IKError, match="out of reach"):
        kinematics.solve([0.0, -0.5, 0.005], seed)  # 0.8 m from the base
    with pytest.raises(IKError, match="finite"):
        kinematics.solve([np.nan, 0.0, 0.005], seed)


def test_follower_replaces_paths_from_where_the_old_one_had_got_to():
    follower = TrajectoryFollower(JOINT_NAMES, np.zeros(6))
    follower.accept(JOINT_NAMES, [1.0], [np.ones(6)], now=0.0)
    np.testing.assert_allclose(follower.desired(0.5)[0], 0.5)
    np.testing.assert_allclose(follower.desired(0.5)[1], 1.0)  # rad/s
    # A new path at t = 0.5, in another joint order: starts at 0.5, reaches 0 at t = 1.5.
    names = list(reversed(JOINT_NAMES))
    follower.accept(names, [1.0], [np.zeros(6)], now=0.5)
    np.testing.assert_allclose(follower.desired(1.0)[0], 0.25)
    np.testing.assert_allclose(follower.desired(9.0)[0], 0.0)  # the last point is held
    for bad, why in [((JOINT_NAMES[:5], [1.0], [np.ones(5)]), "do not match"),
                     ((JOINT_NAMES, [1.0, 0.5], [np.ones(6)] * 2), "strictly increase"),
                     ((JOINT_NAMES, [1.0], [np.full(6, np.nan)]), "NaN"),
                     ((JOINT_NAMES, [-1.0], [np.ones(6)]), "negative")]:
        with pytest.raises(TrajectoryError, match=why):
            follower.accept(*bad, now=2.0)
    np.testing.assert_allclose(follower.desired(9.0)[0], 0.0)  # refused whole; old one kept


def test_a_stamped_trajectory_is_followed_where_it_says_to_be_however_late():
    follower = TrajectoryFollower(JOINT_NAMES, np.zeros(6))
    # Stamped at t = 1, points at 1 and 2 s from the stamp; arrives at t = 2.5, half-way.
    follower.accept(JOINT_NAMES, [1.0, 2.0], [np.ones(6), np.full(6, 3.0)], now=2.5, start=1.0)
    np.testing.assert_allclose(follower.desired(2.5)[0], 2.0)  # not from 0, where it was
    np.testing.assert_allclose(follower.desired(3.0)[0], 3.0)
    # Early (stamped ahead): from the current position to the first point at its time.
    follower.accept(JOINT_NAMES, [1.0], [np.zeros(6)], now=4.0, start=5.0)
    np.testing.assert_allclose(follower.desired(5.0)[0], 1.5)
    with pytest.raises(TrajectoryError, match="ended 0.500 s before it arrived"):
        follower.accept(JOINT_NAMES, [1.0], [np.full(6, 9.0)], now=6.5, start=5.0)
    np.testing.assert_allclose(follower.desired(9.0)[0], 0.0)  # refused whole; old one kept


def test_path_points_after_now_as_a_trajectory_carries_them():
    path = JointPath([1.0, 2.0, 3.0], np.arange(18.0).reshape(3, 6))
    times, q = path.points_after(1.5, lead=0.02)
    np.testing.assert_allclose(times, [0.5, 1.5])
    np.testing.assert_allclose(q, path.positions[1:])
    times, q = path.points_after(5.0, lead=0.02)  # over: hold its end
    np.testing.assert_allclose(times, [0.02])
    np.testing.assert_allclose(q[0], path.positions[-1])


def test_mount_file_loads_and_bad_ones_are_named(tmp_path):
    mount = load_robot_mount(MOUNT_FILE)
    assert mount.robot_model == "vx300s"
    np.testing.assert_allclose(mount.table_from_base[:3], [0.0, 0.24, 0.0])
    with pytest.raises(CalibrationFileError, match="nope.yaml does not exist"):
        load_robot_mount(tmp_path / "nope.yaml")
    doc = yaml.safe_load(MOUNT_FILE.read_text())
    for edit, why in [(lambda d: d.pop("robot_model"), "robot_model"),
                      (lambda d: d["table_from_base"].pop("position"), "'position'"),
                      (lambda d: d["table_from_base"].update(orientation=[0, 0, 0, 0]),
                       "zero quaternion"),
                      (lambda d: d["table_from_base"].update(position=[0, float("nan"), 0]),
                       "NaN")]:
        broken = yaml.safe_load(yaml.safe_dump(doc))
        edit(broken)
        path = tmp_path / "mount.yaml"
        path.write_text(yaml.safe_dump(broken))
        with pytest.raises(CalibrationFileError, match=why):
            load_robot_mount(path)


def test_a_mount_file_for_another_robot_is_refused(tmp_path):
    doc = yaml.safe_load(MOUNT_FILE.read_text())
    doc["robot_model"] = "wx250s"
    path = tmp_path / "mount.yaml"
    path.write_text(yaml.safe_dump(doc))
    with pytest.raises(CalibrationFileError, match="wx250s"):
        load_mount(path)
    np.testing.assert_allclose(load_mount(MOUNT_FILE)[:3, 3], [0.0, 0.24, 0.0])


def test_sleep_pose_is_within_the_limits():
    assert within_limits(SLEEP_POSE)
