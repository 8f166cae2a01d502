"""camera_ingest's library: resizing with intrinsics, background masks, sources, bundling."""

import cv2
import numpy as np
import pytest

from osf_interfaces.arrays import Intrinsics, pose_to_matrix
from osf_perception.ingest import (
    Frame,
    FrameSource,
    IngestError,
    ViewBundler,
    background_mask,
    resize_view,
)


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
