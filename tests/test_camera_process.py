"""The continuous bridge's cameras in a process of their own: each frame shows the world as
it was at its snapshot, pixel for pixel what the world itself renders, while the world steps
on; a camera process that dies is a clear error, not a hang."""

from pathlib import Path

import numpy as np
import pytest

from osf_interfaces.calibration_file import load_calibration
from osf_sim_bridge.camera import SimCamera
from osf_sim_bridge.camera_process import CameraProcessError
from osf_sim_bridge.rig import SimRig

REPO = Path(__file__).resolve().parents[1]
NAMES = ["003_cracker_box", "006_mustard_bottle", "010_potted_meat_can"]


@pytest.fixture()
def rig():
    cams = [SimCamera.from_calibration(c).scaled(160, 120)
            for c in load_calibration(REPO / "calib" / "sim_default.yaml")]
    rig = SimRig(cams)
    rig.reset(3, NAMES)
    yield rig
    rig.close()


def test_frames_show_the_snapshot_while_the_world_steps_on(rig):
    apart = rig.cameras_apart()
    rig.act([0.3, 0.1])
    _, snapshot = rig.snapshot()
    expected = rig.observe()
    apart.request(snapshot)
    with pytest.raises(CameraProcessError, match="still being rendered"):
        apart.request(snapshot)
    for _ in range(3):                      # the world moves on while the frame renders
        rig.act([0.3, 0.1])
    frames = apart.frames(timeout=60)
    assert frames is not None and not apart.busy
    moved = rig.observe()
    for (cam, want), (cam_b, got), (_, now) in zip(expected, frames, moved, strict=True):
        assert cam.name == cam_b.name
        np.testing.assert_array_equal(got.rgb, want.rgb)
        np.testing.assert_array_equal(got.labels, want.labels)
        assert np.any(now.rgb != got.rgb)   # the frame is of its snapshot, not of now
    # A reset's new scene reaches the process: its frames show the new objects.
    rig.reset(4, NAMES[:2])
    apart.request(rig.snapshot()[1])
    frames = apart.frames(timeout=60)
    np.testing.assert_array_equal(frames[0][1].labels, rig.observe()[0][1].labels)
    assert frames[0][1].labels.max() == 2


def test_a_dead_camera_process_is_a_clear_error(rig):
    apart = rig.cameras_apart()
    apart._process.kill()
    apart._process.join(10)
    with pytest.raises(CameraProcessError, match="camera process"):
        apart.request(rig.snapshot()[1])
        apart.frames(timeout=5)
