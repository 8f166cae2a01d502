"""camera_ingest's library: resizing with intrinsics, background masks, sources, bundling."""

import cv2
import numpy as np
import pytest

from osf_interfaces.arrays import Intrinsics, pose_to_matrix
from osf_perception.ingest import (
    ROBOT_LABEL,
    Frame,
    FrameSource,
    IngestError,
    ViewBundler,
    background_mask,
    capsule_silhouette,
    label_robot,
    pusher_silhouette,
    resize_view,
)

from ros_harness import REPO


def test_resizing_keeps_a_projected_point_on_the_same_relative_pixel():
    k = np.array([[615.0, 0, 311.2], [0, 612.0, 247.9], [0, 0, 1]])
    intr = Intrinsics(640, 480, k)
    table_from_cam = pose_to_matrix(np.array([0.05, -0.6, 0.45, -0.88, 0.02, 0.01, 0.47]))
    point = np.array([0.07, -0.03, 0.02, 1.0])
    p = np.linalg.inv(table_from_cam) @ point
    big = (k @ (p[:3] / p[2]))[:2]
    rgb = np.zeros((480, 640, 3), np.uint8)
    u, v = np.round(big).astype(int)
    rgb[v - 2:v + 3, u - 2:u + 3] = 255
    mask = np.zeros((480, 640), np.uint8)
    mask[v - 10:v + 10, u - 10:u + 10] = 2
    small, small_mask, small_intr = resize_view(rgb, mask, intr, 128, 128)
    assert small.shape == (128, 128, 3) and small_mask.shape == (128, 128)
    proj = (small_intr.k @ (p[:3] / p[2]))[:2]
    # Same relative position, OpenCV pixel centres: (u + 0.5) / W is what is preserved.
    np.testing.assert_allclose((proj + 0.5) / 128, (big + 0.5) / [640, 480], atol=1e-9)
    bright = np.argwhere(small.sum(-1) > 0)
    assert np.abs(bright.mean(0)[::-1] - proj).max() < 1.0
    assert set(np.unique(small_mask)) == {0, 2}  # nearest keeps labels as labels
    with pytest.raises(IngestError, match="calibrated at 640x480 .another aspect"):
        resize_view(np.zeros((300, 300, 3), np.uint8), None, intr, 128, 128)
    # The same camera driven at half resolution gives the same intrinsics at 128x128.
    half = cv2.resize(rgb, (320, 240), interpolation=cv2.INTER_AREA)
    _, _, from_half = resize_view(half, None, intr, 128, 128)
    np.testing.assert_allclose(from_half.k, small_intr.k)


def test_background_subtraction_labels_blobs_largest_first():
    empty = np.full((60, 80, 3), 90, np.uint8)
    frame = empty.copy()
    frame[5:15, 5:15] = (200, 30, 30)      # small
    frame[30:55, 40:75] = (20, 200, 40)    # large
    labels = background_mask(frame, empty)
    assert labels[40, 50] == 1 and labels[10, 10] == 2 and labels[0, 0] == 0


def test_the_robot_is_labelled_where_it_shows_and_no_object_does():
    mask = np.zeros((6, 8), np.uint8)
    mask[1:5, 1:4] = 1                  # an object in front of the pusher keeps its pixels
    mask[1:5, 5:7] = 2
    robot = np.zeros((6, 8), bool)
    robot[0:6, 3:6] = True
    out, labels = label_robot(mask, ["a", "b"], robot)
    assert labels == ["a", "b", ROBOT_LABEL]
    assert (out[robot & (mask == 0)] == 3).all() and (out[mask > 0] == mask[mask > 0]).all()
    assert (out[~robot] == mask[~robot]).all()
    # A segmenter's own robot label is added to, not doubled.
    again, labels_again = label_robot(np.where(out == 3, 1, 0).astype(np.uint8),
                                      [ROBOT_LABEL], robot)
    assert labels_again == [ROBOT_LABEL] and (again[robot] == 1).all()
    # The robot out of view (or not known) leaves the mask as it came.
    same, same_labels = label_robot(mask, ["a", "b"], np.zeros_like(robot))
    assert same is mask and same_labels == ["a", "b"]
    with pytest.raises(IngestError, match="robot silhouette is"):
        label_robot(mask, ["a", "b"], robot[:, :4])


def test_the_arms_body_is_kept_out_of_background_masks():
    """The simulated ViperX pushing beside two objects, seen by the rig's cameras against
    empty-table captures (no arm in them, as the bridge gives them): with the pusher alone
    kept out, the arm's links make blobs of their own; with the body's capsules kept out
    (``PusherKinematics.body``, as camera_ingest takes them from /pusher/body), every blob is
    an object's and the objects keep most of their pixels."""
    from scipy.spatial.transform import Rotation

    from osf_interfaces.arrays import CameraArrays
    from osf_interfaces.calibration_file import load_calibration
    from osf_sim_bridge.camera import Light, SimCamera
    from osf_sim_bridge.catalogue import object_spec
    from osf_sim_bridge.world import ArmMount, World, WorldConfig
    from osf_viperx.vx300s import SLEEP_POSE, PusherKinematics, load_mount

    kinematics = PusherKinematics(load_mount(REPO / "calib" / "vx300s_mount.yaml"))
    q = kinematics.solve([0.0, 0.10, 0.005], SLEEP_POSE + [0.0, 0.6, 0.3, 0.0, 0.5, 0.0])
    names = ["003_cracker_box", "006_mustard_bottle"]
    poses = [[x, y, object_spec(n).dimensions[2] / 2, *Rotation.from_euler("z", yaw).as_quat()]
             for n, (x, y, yaw) in zip(names, [(0.06, -0.06, 0.4), (-0.09, 0.0, 1.2)], strict=True)]
    cams = [SimCamera.from_calibration(c).scaled(320, 240)
            for c in load_calibration(REPO / "calib" / "sim_default.yaml")]
    with World(WorldConfig(settle_steps=0)) as empty:
        empty.reset([], np.zeros((0, 7)), settle_steps=0)
        captures = [empty.render(c, Light()).rgb for c in cams]
    with World(WorldConfig(settle_steps=0), arm=ArmMount(kinematics.table_from_base,
                                                          initial=tuple(q))) as world:
        world.reset(names, np.array(poses), settle_steps=0)
        frames = [world.render(c, Light()) for c in cams]
    segments, radii = kinematics.body(q)
    arm_blobs = 0
    for cam, capture, frame in zip(cams, captures, frames, strict=True):
        arrays = CameraArrays(cam.name, cam.intrinsics, cam.table_from_camera)
        h, w = frame.labels.shape
        pusher = pusher_silhouette(arrays, w, h, kinematics.tip(q), 0.015, 0.12)
        body = capsule_silhouette(arrays, w, h, segments, radii + 0.01)
        alone = background_mask(frame.rgb, capture, exclude=pusher)
        arm_blobs += sum((frame.labels[alone == k] == 0).mean() > 0.5
                         for k in range(1, alone.max() + 1))
        labels = background_mask(frame.rgb, capture, exclude=pusher | body)
        for k in range(1, labels.max() + 1):
            assert (frame.labels[labels == k] > 0).mean() > 0.99, (cam.name, k)
        for i in range(1, len(names) + 1):
            seen = frame.labels == i
            assert (labels[seen] > 0).mean() > 0.75, (cam.name, names[i - 1])
    assert arm_blobs >= 2      # without the body, its links became objects


def test_image_folder_source(tmp_path):
    for i in range(3):
        cv2.imwrite(str(tmp_path / f"{i:03d}.png"), np.full((4, 5, 3), (10 * i, 20, 30), np.uint8))
    src = FrameSource(str(tmp_path))
    frames = [src.read() for _ in range(4)]
    assert frames[3] is None
    assert frames[1].shape == (4, 5, 3) and tuple(frames[1][0, 0]) == (30, 20, 10)  # RGB
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(IngestError, match="holds no images"):
        FrameSource(str(empty))
    with pytest.raises(IngestError, match="neither a device"):
        FrameSource(str(tmp_path / "nothing.mp4"))
    (empty / "bad.png").write_bytes(b"not a png")
    with pytest.raises(IngestError, match="cannot read image"):
        FrameSource(str(empty)).read()


def test_bundles_pair_views_by_stamp_and_report_a_missing_camera():
    b = ViewBundler(["cam0", "cam1", "cam2"], tolerance=0.02, timeout=0.5, min_views=2)
    b.add(Frame("cam0", 10.000, "a0"))
    b.add(Frame("cam1", 10.011, "a1"))
    assert b.poll(now=10.1) is None          # cam2 may still come
    b.add(Frame("cam2", 10.006, "a2"))
    full = b.poll(now=10.1)
    assert sorted(full.frames) == ["cam0", "cam1", "cam2"] and full.missing == []
    assert full.frames["cam1"].payload == "a1"
    # Next step: cam2 never arrives.
    b.add(Frame("cam0", 11.0, "b0"))
    b.add(Frame("cam1", 11.004, "b1"))
    assert b.poll(now=11.2) is None
    late = b.poll(now=11.6)
    assert sorted(late.frames) == ["cam0", "cam1"] and late.missing == ["cam2"]
    # Below the minimum: reported with no frames.
    b.add(Frame("cam0", 12.0, "c0"))
    short = b.poll(now=13.0)
    assert short.frames == {} and short.missing == ["cam1", "cam2"]
    with pytest.raises(ValueError, match="unknown camera"):
        b.add(Frame("cam9", 1.0, None))


def test_frames_arriving_late_together_still_make_a_whole_bundle():
    """Frames stamped 10.0 that arrive 3 s late, one after another, are one observation: the
    wait for missing views counts from the first one's arrival, not from its stamp."""
    b = ViewBundler(["cam0", "cam1"], tolerance=0.02, timeout=1.0)
    b.add(Frame("cam0", 10.0, "a0"), now=13.0)
    assert b.poll(now=13.2) is None              # cam1 may still come, though 3 s after 10.0
    b.add(Frame("cam1", 10.0, "a1"), now=13.5)
    whole = b.poll(now=13.5)
    assert whole is not None and not whole.missing and set(whole.frames) == {"cam0", "cam1"}
    b.add(Frame("cam0", 11.0, "b0"), now=14.0)
    assert b.poll(now=14.9) is None
    late = b.poll(now=15.1)                      # 1 s after it arrived: cam1 is missing
    assert late is not None and late.missing == ["cam1"] and not late.frames
