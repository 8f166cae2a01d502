"""Calibration on images rendered here in PyBullet with known cameras: a textured table with a
ChArUco board and objects, the three rig cameras plus extra views."""

import shutil

import cv2
import numpy as np
import pytest
import rclpy
from rclpy.qos import QoSDurabilityPolicy, QoSProfile
from scipy.spatial.transform import Rotation

from osf_interfaces.calibration_file import load_calibration, save_calibration
from osf_interfaces.msg import CameraCalibration
from osf_interfaces.srv import Calibrate
from osf_perception.calibration.board import CharucoTarget
from osf_perception.calibration.calibrate import (
    CalibrationError,
    CalibrationSettings,
    calibrate,
    main,
    write_calibration,
)
from osf_perception.calibration.intrinsics import calibrate_intrinsics
from osf_sim_bridge.calibration_scene import board_views, build_scene, extra_views, shoot
from osf_sim_bridge.camera import Light, SimCamera
from osf_sim_bridge.world import World

from ros_harness import REPO, NodeProcess, call_service, executable, spin_until

RIG = load_calibration(REPO / "calib" / "sim_default.yaml")
TARGET = CharucoTarget()


def pose_errors(estimate, truth):
    """(mm, degrees) between two table-from-camera poses."""
    mm = 1000 * np.linalg.norm(estimate[:3] - truth[:3])
    turn = Rotation.from_quat(estimate[3:]).inv() * Rotation.from_quat(truth[3:])
    return mm, np.degrees(turn.magnitude())


@pytest.fixture(scope="module")
def shoot_folder(tmp_path_factory):
    """(folder, true poses): the rig cameras and six extra views of the calibration scene."""
    folder = tmp_path_factory.mktemp("calibration-shoot")
    with World() as world:
        build_scene(world, TARGET.image(), TARGET.size, np.array(TARGET.table_from_board))
        truth = shoot(world, [SimCamera.from_calibration(c) for c in RIG]
                      + extra_views(6, RIG[0].intrinsics), folder)
    return folder, truth


def rig():
    return [(c.name, c.intrinsics) for c in RIG]


def test_pnp_alone_recovers_every_camera(shoot_folder):
    folder, truth = shoot_folder
    result = calibrate(folder, rig(), CalibrationSettings(route="pnp"))
    for cam in result.cameras:
        mm, deg = pose_errors(cam.table_from_camera, truth[cam.name])
        assert mm < 5.0 and deg < 0.5, (cam.name, mm, deg)
        assert 0 <= cam.reprojection_error_px < 1.0


def test_colmap_and_pnp_recover_every_camera(shoot_folder):
    folder, truth = shoot_folder
    result = calibrate(folder, rig(), CalibrationSettings(route="sfm"))
    assert result.report["sfm"]["registered"] == 9
    for cam in result.cameras:
        mm, deg = pose_errors(cam.table_from_camera, truth[cam.name])
        assert mm < 10.0 and deg < 1.0, (cam.name, mm, deg)
        assert result.report["cameras"][cam.name]["pose_from"] == "sfm+pnp"


def test_intrinsics_from_views_of_the_board():
    intr = RIG[0].intrinsics
    with World() as world:
        world.add_decal(TARGET.image(), TARGET.size, np.array(TARGET.table_from_board))
        world.reset([], np.zeros((0, 7)), settle_steps=0)
        views = [world.render(cam, Light()).rgb for cam in board_views(10, intr, seed=3)]
    found, rms = calibrate_intrinsics(views, TARGET, distortion=False)
    assert found.k[0, 0] == pytest.approx(intr.k[0, 0], rel=0.01)
    assert found.k[1, 1] == pytest.approx(intr.k[1, 1], rel=0.01)
    assert np.abs(found.k[:2, 2] - intr.k[:2, 2]).max() < 3.0
    assert rms < 1.0


@pytest.fixture
def existing_file(tmp_path):
    path = tmp_path / "rig.yaml"
    save_calibration(path, RIG, "the calibration that must survive")
    return path, path.read_bytes()


def test_failures_name_the_cause_and_leave_the_file_untouched(shoot_folder, tmp_path,
                                                               existing_file):
    folder, _ = shoot_folder
    path, before = existing_file
    # Nothing to register: blank images.
    blank = tmp_path / "blank"
    blank.mkdir()
    for name in ["cam0", "cam1", "cam2", "extra_0", "extra_1"]:
        cv2.imwrite(str(blank / f"{name}.png"), np.full((480, 640, 3), 128, np.uint8))
    with pytest.raises(CalibrationError, match="registered none of the 5 images"):
        calibrate(blank, rig(), CalibrationSettings(route="sfm"))
    # The board hidden: the table without it.
    hidden = tmp_path / "hidden"
    with World() as world:
        world.reset([], np.zeros((0, 7)), settle_steps=0)
        shoot(world, [SimCamera.from_calibration(c) for c in RIG], hidden)
    with pytest.raises(CalibrationError, match="cam0.*board is not visible enough"):
        calibrate(hidden, rig(), CalibrationSettings(route="pnp"))
    # A corrupt image.
    corrupt = tmp_path / "corrupt"
    shutil.copytree(folder, corrupt)
    (corrupt / "cam1.png").write_bytes(b"\x89PNG not really")
    with pytest.raises(CalibrationError, match="cam1.png is corrupt"):
        calibrate(corrupt, rig(), CalibrationSettings(route="pnp"))
    # The console script says so and exits 2.
    assert main(["--images", str(hidden), "--output", str(path), "--route", "pnp",
                 "--intrinsics", str(REPO / "calib" / "sim_default.yaml")]) == 2
    assert path.read_bytes() == before
    # A good run replaces the file whole.
    write_calibration(path, calibrate(folder, rig(), CalibrationSettings(route="pnp")),
                      str(folder))
    assert [c.name for c in load_calibration(path)] == ["cam0", "cam1", "cam2"]


def test_calibrator_node_calibrates_on_request(ros_context, shoot_folder, tmp_path,
                                               existing_file):
    context, domain_id = ros_context
    folder, truth = shoot_folder
    path, before = existing_file
    node = rclpy.create_node("calibration_test", context=context)
    received = []
    latched = QoSProfile(depth=1, durability=QoSDurabilityPolicy.TRANSIENT_LOCAL)
    node.create_subscription(CameraCalibration, "/osf/calibration", received.append, latched)
    client = node.create_client(Calibrate, "/osf/calibrate")
    command = [executable("osf_perception", "calibrator"), "--ros-args",
               "-p", f"output_file:={path}", "-p", "route:=pnp",
               "-p", f"intrinsics_file:={REPO / 'calib' / 'sim_default.yaml'}"]
    with NodeProcess(command, domain_id) as proc:
        try:
            # At start it publishes the existing file.
            spin_until(node, lambda: received, 30.0, "the existing calibration")
            bad = call_service(node, client, Calibrate.Request(image_folder=str(tmp_path / "no")))
            assert not bad.success and "does not exist" in bad.message
            assert path.read_bytes() == before
            good = call_service(node, client, Calibrate.Request(image_folder=str(folder)),
                                timeout=60.0, attempt=30.0)
            assert good.success, good.message
            spin_until(node, lambda: len(received) >= 2, 10.0, "the new calibration")
        finally:
            code = proc.stop()
            node.destroy_node()
        assert code in (0, -2), proc.output()
    assert [c.name for c in received[-1].cameras] == ["cam0", "cam1", "cam2"]
    for cam in load_calibration(path):
        mm, deg = pose_errors(cam.table_from_camera, truth[cam.name])
        assert mm < 5.0 and deg < 0.5, (cam.name, mm, deg)
