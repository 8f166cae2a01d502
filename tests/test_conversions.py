"""osf_interfaces.conversions: the one way messages become arrays, edge cases included."""

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from sensor_msgs.msg import CameraInfo, Image

from osf_interfaces import conversions as conv
from osf_interfaces.msg import SceneState


def test_rgb_round_trip_keeps_every_pixel():
    pixels = np.random.default_rng(0).integers(0, 256, (5, 7, 3), dtype=np.uint8)
    msg = conv.numpy_to_image(pixels, "rgb8")
    assert (msg.width, msg.height, msg.step, msg.encoding) == (7, 5, 21, "rgb8")
    np.testing.assert_array_equal(conv.image_to_numpy(msg, "rgb8"), pixels)


def test_one_by_one_image():
    msg = conv.numpy_to_image(np.array([[[1, 2, 3]]], dtype=np.uint8), "rgb8")
    np.testing.assert_array_equal(conv.image_to_numpy(msg, "rgb8"), [[[1, 2, 3]]])
    mono = conv.numpy_to_image(np.array([[9]], dtype=np.uint8), "mono8")
    assert conv.image_to_numpy(mono, "mono8").shape == (1, 1)


def test_bgr8_frames_are_read_as_rgb():
    pixels = np.array([[[10, 20, 30], [40, 50, 60]]], dtype=np.uint8)
    msg = conv.numpy_to_image(pixels, "bgr8")
    np.testing.assert_array_equal(conv.image_to_numpy(msg, "rgb8"), pixels[:, :, ::-1])


def test_padded_rows_are_cropped():
    msg = Image(height=2, width=2, encoding="mono8", step=4, data=bytes([1, 2, 0, 0, 3, 4, 0, 0]))
    np.testing.assert_array_equal(conv.image_to_numpy(msg, "mono8"), [[1, 2], [3, 4]])


@pytest.mark.parametrize("encoding", ["rgba8", "16UC1", "bayer_rggb8"])
def test_wrong_encoding_is_named(encoding):
    msg = Image(height=1, width=1, encoding=encoding, step=4, data=bytes(4))
    with pytest.raises(conv.ConversionError, match=f"encoding '{encoding}', expected rgb8"):
        conv.image_to_numpy(msg, "rgb8")


def test_mono_expected_but_rgb_given():
    msg = conv.numpy_to_image(np.zeros((2, 2, 3), np.uint8), "rgb8")
    with pytest.raises(conv.ConversionError, match="expected mono8"):
        conv.image_to_numpy(msg, "mono8")


def test_truncated_data_and_short_step_are_refused():
    short = Image(height=2, width=2, encoding="rgb8", step=6, data=bytes(11))
    with pytest.raises(conv.ConversionError, match="holds 11 bytes, expected .* 12"):
        conv.image_to_numpy(short, "rgb8")
    narrow = Image(height=2, width=2, encoding="rgb8", step=5, data=bytes(10))
    with pytest.raises(conv.ConversionError, match="step 5 is shorter"):
        conv.image_to_numpy(narrow, "rgb8")
    with pytest.raises(conv.ConversionError, match="empty"):
        conv.image_to_numpy(Image(encoding="rgb8"), "rgb8")


def test_encoding_refuses_wrong_dtype_and_shape():
    with pytest.raises(conv.ConversionError, match="uint8"):
        conv.numpy_to_image(np.zeros((2, 2, 3), np.float32), "rgb8")
    with pytest.raises(conv.ConversionError, match=r"shape \(H, W, 3\)"):
        conv.numpy_to_image(np.zeros((2, 2, 4), np.uint8), "rgb8")
    with pytest.raises(conv.ConversionError, match=r"shape \(H, W\)"):
        conv.numpy_to_image(np.zeros((2, 2, 1), np.uint8), "mono8")


def test_label_mask_values_must_have_labels():
    mask = np.array([[0, 1], [2, 0]], dtype=np.uint8)
    msg = conv.numpy_to_mask(mask, ["a", "b"])
    np.testing.assert_array_equal(conv.mask_to_numpy(msg, ["a", "b"]), mask)
    with pytest.raises(conv.ConversionError, match="mask value 2 has no label"):
        conv.mask_to_numpy(msg, ["a"])
    with pytest.raises(conv.ConversionError, match=r"in \[0, 1\]"):
        conv.numpy_to_mask(mask, ["a"])


def test_non_unit_quaternion_is_normalised():
    pose = conv.array_to_pose([0.1, 0.2, 0.3, 0.0, 0.0, 2.0, 2.0])
    q = [pose.orientation.x, pose.orientation.y, pose.orientation.z, pose.orientation.w]
    np.testing.assert_allclose(q, [0, 0, np.sqrt(0.5), np.sqrt(0.5)])
    np.testing.assert_allclose(conv.pose_to_array(pose)[:3], [0.1, 0.2, 0.3])


@pytest.mark.parametrize("bad,reason", [
    ([0, 0, 0, 0, 0, 0, 0], "zero quaternion"),
    ([np.nan, 0, 0, 0, 0, 0, 1], "NaN or infinite"),
    ([0, 0, 0, 0, 0, np.inf, 1], "NaN or infinite"),
    ([0, 0, 0, 1], "shape"),
])
def test_bad_poses_are_refused(bad, reason):
    with pytest.raises(conv.ConversionError, match=reason):
        conv.array_to_pose(bad)


def test_pose_matrix_round_trip():
    pose = np.array([0.3, -0.1, 0.05, 0.2, -0.4, 0.1, 0.87])
    pose[3:] /= np.linalg.norm(pose[3:])
    back = conv.matrix_to_pose(conv.pose_to_matrix(pose))
    assert np.allclose(back, pose) or np.allclose(back[3:], -pose[3:])


def test_empty_scene_round_trips():
    empty = conv.SceneArrays([], np.zeros((0, 7)), np.zeros((0, 3)), np.zeros((0, 3)), [])
    msg = conv.arrays_to_scene(empty)
    assert msg.objects == [] and msg.header.frame_id == "table"
    back = conv.scene_to_arrays(msg)
    assert back.names == [] and back.poses.shape == (0, 7) and back.bbox_min.shape == (0, 3)
    assert conv.scene_to_arrays(SceneState()).poses.shape == (0, 7)


def test_scene_round_trip_and_checks():
    scene = conv.SceneArrays(
        ["a", "b"], [[0, 0, 0.1, 0, 0, 0, 1], [0.1, 0.2, 0.1, 0, 0, 0, 3]],
        [[-0.1, -0.1, -0.1]] * 2, [[0.1, 0.1, 0.1]] * 2, [1.0, 0.5], [0.2, 0.1, 0.02], step=7)
    back = conv.scene_to_arrays(conv.arrays_to_scene(scene))
    assert back.names == ["a", "b"] and back.step == 7
    np.testing.assert_allclose(back.poses[1], [0.1, 0.2, 0.1, 0, 0, 0, 1])
    np.testing.assert_allclose(back.pusher_position, [0.2, 0.1, 0.02])
    with pytest.raises(conv.ConversionError, match="unique"):
        conv.SceneArrays(["a", "a"], np.tile([0, 0, 0, 0, 0, 0, 1.0], (2, 1)),
                         np.zeros((2, 3)), np.zeros((2, 3)), [1, 1])
    with pytest.raises(conv.ConversionError, match="bbox_min exceeds bbox_max for 'a'"):
        conv.SceneArrays(["a"], [[0, 0, 0, 0, 0, 0, 1]], [[0.1, 0, 0]], [[0, 0, 0]], [1])
    with pytest.raises(conv.ConversionError, match="pose of 'a' holds NaN"):
        conv.SceneArrays(["a"], [[np.nan, 0, 0, 0, 0, 0, 1]], [[0, 0, 0]], [[0, 0, 0]], [1])


def test_camera_info_round_trip_and_bad_intrinsics():
    k = np.array([[600.0, 0, 320], [0, 601.0, 240], [0, 0, 1]])
    intr = conv.camera_info_to_intrinsics(
        conv.intrinsics_to_camera_info(conv.Intrinsics(640, 480, k, [0.1, 0, 0, 0, 0])))
    np.testing.assert_allclose(intr.k, k)
    assert (intr.width, intr.height) == (640, 480) and intr.d[0] == pytest.approx(0.1)
    with pytest.raises(conv.ConversionError, match="fx, fy > 0"):
        conv.camera_info_to_intrinsics(CameraInfo(width=640, height=480))
    with pytest.raises(conv.ConversionError, match="distortion model 'fisheye'"):
        conv.camera_info_to_intrinsics(CameraInfo(distortion_model="fisheye"))


def test_view_checks_sizes_agree():
    rgb = np.zeros((4, 6, 3), np.uint8)
    k = [[100.0, 0, 3], [0, 100.0, 2], [0, 0, 1]]
    view = conv.ViewArrays("cam0", rgb, np.zeros((4, 6), np.uint8), [], conv.Intrinsics(6, 4, k),
                           np.array([0, 0, 1.0, 0, 0, 0, 1]))
    back = conv.view_to_arrays(conv.arrays_to_view(view))
    assert back.camera_name == "cam0" and back.mask.shape == (4, 6)
    msg = conv.arrays_to_view(view)
    msg.camera_info.width = 12
    with pytest.raises(conv.ConversionError, match="view 'cam0': camera_info is 12x4"):
        conv.view_to_arrays(msg)
    no_mask = conv.arrays_to_view(conv.ViewArrays("cam1", rgb, None, [], view.intrinsics,
                                                  view.table_from_camera))
    assert conv.view_to_arrays(no_mask).mask is None


def test_joint_trajectory_and_state_round_trips_and_checks():
    from sensor_msgs.msg import JointState

    names = ["a", "b"]
    times = np.array([0.02, 1.5, 2.9999999999])
    positions = np.array([[0.1, -0.2], [0.3, 0.4], [-1.0, 2.0]])
    msg = conv.arrays_to_joint_trajectory(names, times, positions)
    assert msg.header.stamp.sec == 0 and msg.header.stamp.nanosec == 0
    assert all(p.time_from_start.nanosec < 1_000_000_000 for p in msg.points)
    got_names, got_times, got_positions = conv.joint_trajectory_to_arrays(msg)
    assert got_names == names
    np.testing.assert_allclose(got_times, times, atol=1e-9)
    np.testing.assert_allclose(got_positions, positions)
    assert conv.stamp_age(msg.header, conv.seconds_to_time(5.0)) is None  # start on receipt
    stamped = conv.arrays_to_joint_trajectory(names, times, positions, conv.seconds_to_time(100.25))
    assert conv.stamp_age(stamped.header, conv.seconds_to_time(100.5)) == pytest.approx(0.25)
    msg.points[1].positions = [0.3]
    with pytest.raises(conv.ConversionError, match="one position per joint"):
        conv.joint_trajectory_to_arrays(msg)

    state = conv.arrays_to_joint_state(["b", "x", "a"], [2.0, 9.0, 1.0], [0.0, 0.0, 0.0])
    np.testing.assert_allclose(conv.joint_state_to_array(state, names), [1.0, 2.0])
    with pytest.raises(conv.ConversionError, match="lacks the joints"):
        conv.joint_state_to_array(state, ["a", "c"])
    with pytest.raises(conv.ConversionError, match="2 positions"):
        conv.joint_state_to_array(JointState(name=["a", "b", "c"], position=[0.0, 1.0]), names)


def test_pusher_command_round_trip_and_refusals():
    msg = conv.planar_velocity_to_twist([0.1, -0.2])
    assert msg.header.frame_id == conv.TABLE_FRAME
    v, not_planar = conv.twist_to_planar_velocity(msg)
    np.testing.assert_array_equal(v, [0.1, -0.2])
    assert not not_planar
    msg.twist.angular.z = 0.5                        # ignored by a planar pusher, but flagged
    assert conv.twist_to_planar_velocity(msg)[1]
    msg.twist.linear.z = float("nan")                # NaN anywhere: refused
    with pytest.raises(conv.ConversionError, match="NaN or inf"):
        conv.twist_to_planar_velocity(msg)
    other = conv.planar_velocity_to_twist([0.1, 0.0])
    other.header.frame_id = "map"
    with pytest.raises(conv.ConversionError, match="'table' frame.*'map'"):
        conv.twist_to_planar_velocity(other)
    with pytest.raises(conv.ConversionError, match="finite"):
        conv.planar_velocity_to_twist([np.inf, 0.0])


def test_pusher_state_round_trip_and_refusals():
    msg = conv.array_to_pusher_state([0.05, -0.1, 0.002])
    np.testing.assert_array_equal(conv.pusher_state_to_array(msg), [0.05, -0.1, 0.002])
    msg.point.y = float("inf")
    with pytest.raises(conv.ConversionError, match="pusher state holds NaN or inf"):
        conv.pusher_state_to_array(msg)


def test_arm_body_round_trip_and_refusals():
    segments = np.array([[[0.0, 0.0, 0.0], [0.0, 0.0, 0.07]],
                         [[0.1, -0.2, 0.3], [0.35, -0.1, 0.12]],
                         [[0.2, 0.2, 0.2], [0.2, 0.2, 0.1]]])    # pointing straight down
    radii = np.array([0.05, 0.03, 0.02])
    msg = conv.capsules_to_markers(segments, radii, Time(sec=3), "vx300s")
    assert [(m.ns, m.id, m.header.frame_id) for m in msg.markers] == [
        ("vx300s", k, conv.TABLE_FRAME) for k in range(3)]
    back, back_radii = conv.markers_to_capsules(msg)
    np.testing.assert_allclose(back, segments, atol=1e-12)
    np.testing.assert_allclose(back_radii, radii)
    assert conv.markers_to_capsules(conv.capsules_to_markers(np.zeros((0, 2, 3)), []))[0] \
        .shape == (0, 2, 3)
    with pytest.raises(conv.ConversionError, match="positive radius"):
        conv.capsules_to_markers(segments, [0.05, float("nan"), 0.02])
    msg.markers[1].pose.position.x = float("nan")
    with pytest.raises(conv.ConversionError, match="body marker vx300s/1 holds NaN"):
        conv.markers_to_capsules(msg)
    msg.markers[1].pose.position.x = 0.0
    msg.markers[2].type = msg.markers[2].SPHERE
    with pytest.raises(conv.ConversionError, match="must be CYLINDERs"):
        conv.markers_to_capsules(msg)
    msg.markers[2].type = msg.markers[2].CYLINDER
    msg.markers[0].header.frame_id = "map"
    with pytest.raises(conv.ConversionError, match="'table' frame.*'map'"):
        conv.markers_to_capsules(msg)


def test_light_round_trip_and_refusals():
    light = conv.LightArrays([0.3, -0.4, 0.85], [0.0, 0.0, 0.0], 1.2, 0.004)
    back = conv.light_to_arrays(conv.arrays_to_light(light))
    np.testing.assert_array_equal(back.position, light.position)
    np.testing.assert_array_equal(back.look_at, light.look_at)
    assert (back.intensity, back.loss) == (1.2, 0.004)
    with pytest.raises(conv.ConversionError, match="light estimate holds NaN"):
        conv.LightArrays([np.nan, 0, 1], [0, 0, 0])


def test_stamps_round_trip_through_seconds():
    for sec, nanosec in ((1797347059, 100355891), (1797347059, 999_999_999), (3, 0)):
        t = conv.seconds_to_time(conv.time_to_seconds(Time(sec=sec, nanosec=nanosec)))
        assert abs((t.sec - sec) * 1e9 + t.nanosec - nanosec) < 500   # float64: ~0.2 us
        assert 0 <= t.nanosec <= 999_999_999
