"""Masks without names: background subtraction against the empty-table capture (shadows, the
pusher in view) gives blobs with no identity; the tracker finds which object is which and
where, on scenes simulated here at the cameras' native 640x480, judged on the simulator."""

from pathlib import Path

import cv2
import numpy as np
import pytest

from osf_interfaces.arrays import ViewArrays
from osf_interfaces.calibration_file import load_calibration
from osf_perception.estimation.pose import UNSEEN
from osf_perception.estimation.tracker import (
    Tracker,
    TrackerSettings,
    observation_from_views,
    unnamed_blobs,
)
from osf_perception.ingest import (
    PUSHER_LENGTH,
    PUSHER_RADIUS,
    ROBOT_LABEL,
    background_labels,
    background_mask,
    pusher_silhouette,
    resize_view,
)
from osf_perception.kiloosf.renderer import RenderLight
from osf_sim_bridge.camera import Light, SimCamera
from osf_sim_bridge.rig import SimRig

from touching import mustard_against_the_cracker_box

REPO = Path(__file__).resolve().parents[1]
NAMES = ["003_cracker_box", "006_mustard_bottle", "010_potted_meat_can"]
SETTINGS = TrackerSettings(light=None)


@pytest.fixture(scope="module")
def models(shipped_models):
    return [shipped_models(n) for n in NAMES]


@pytest.fixture(scope="module")
def rig():
    """(rig, observe()): the simulated rig at 640x480 with its shadows, and its views as
    camera_ingest makes them with background masks: blobs named object_k and the pusher
    labelled robot, at 128x128."""
    calib = load_calibration(REPO / "calib" / "sim_default.yaml")
    sim = SimRig([SimCamera.from_calibration(c) for c in calib], light=Light())
    empty = {cam.name: rgb for cam, rgb in sim.empty_table()}

    def observe():
        state, views = sim.state(), []
        for (cam, render), c in zip(sim.observe(), calib, strict=True):
            h, w = render.labels.shape
            pusher = pusher_silhouette(c, w, h, state.pusher, PUSHER_RADIUS, PUSHER_LENGTH)
            blobs, labels = background_labels(render.rgb, empty[cam.name], pusher)
            small, mask, intr = resize_view(render.rgb, blobs, c.intrinsics, 128, 128)
            views.append(ViewArrays(cam.name, small, mask, labels, intr, c.table_from_camera))
        return views, state.poses

    yield sim, observe
    sim.close()


def errors(estimate, truth):
    return np.linalg.norm(estimate[:, :3] - truth[:, :3], axis=1)


def against_the_cracker_box(sim, seed):
    """Seed's scene with the mustard bottle against the cracker box, settled."""
    sim.reset(seed, NAMES)
    state = sim.state()
    poses = mustard_against_the_cracker_box(state.poses, state.bbox_min, state.bbox_max)
    return sim.reset(0, NAMES, poses, state.pusher[:2])


@pytest.mark.parametrize("seed", [3, 8])
def test_objects_are_named_and_found_from_masks_without_names(models, rig, seed):
    """Every object within 1.5 cm of where it truly is, each named right (an estimate with two
    objects swapped is centimetres off for both), from blobs alone; then a 4 cm push of one
    object is tracked, the blobs labelled at the last estimate, to within a third of not
    following it."""
    sim, observe = rig
    sim.reset(seed, NAMES)
    views, truth = observe()
    assert unnamed_blobs(views, NAMES) is not None
    tracker = Tracker(models, SETTINGS)
    result = tracker.update(views)
    assert tracker.state.identified == 1
    assert errors(result.poses, truth).max() < 0.015, errors(result.poses, truth)

    moved = truth.copy()
    moved[0, :2] += (0.0, 0.04) if seed == 3 else (0.04, 0.0)
    sim.reset(0, NAMES, moved, sim.state().pusher[:2])
    views, truth = observe()
    still = errors(result.poses, truth)[0]
    tracked = tracker.update(views)
    assert tracker.state.identified == 1     # tracked, not matched anew
    assert errors(tracked.poses, truth).max() < 0.015, errors(tracked.poses, truth)
    assert errors(tracked.poses, truth)[0] < still / 3


@pytest.mark.parametrize("seed", [3, 5])
def test_objects_touching_each_other_are_told_apart(models, rig, seed):
    """The mustard bottle against the cracker box: one blob for the two in every camera, and
    still each object within 1.5 cm, named right."""
    sim, observe = rig
    state = against_the_cracker_box(sim, seed)
    views, truth = observe()
    assert np.linalg.norm(truth[1, :2] - truth[0, :2]) < 0.06     # they touch once settled
    blobs = unnamed_blobs(views, NAMES)
    assert all(b.max() < len(NAMES) for b in blobs), [int(b.max()) for b in blobs]
    # The pusher is no blob; its pixels stay unseen, for no object.
    assert any(ROBOT_LABEL in v.labels for v in views)
    hidden = observation_from_views(views, NAMES, RenderLight(), True).labels == UNSEEN
    robot = np.stack([v.mask == v.labels.index(ROBOT_LABEL) + 1 if ROBOT_LABEL in v.labels
                      else np.zeros_like(v.mask, bool) for v in views])
    assert (hidden == robot).all() and not blobs[robot].any()
    tracker = Tracker(models, SETTINGS)
    result = tracker.update(views)
    assert errors(result.poses, truth).max() < 0.015, errors(result.poses, truth)
    assert state.names == NAMES


def test_background_masks_leave_out_shadows_and_the_pusher(rig):
    """At 640x480 against the empty-table capture: no pixel of the table, shadows included,
    nor of the pusher becomes foreground, and the objects' pixels are found but where the
    pusher hides them."""
    sim, _ = rig
    calib = load_calibration(REPO / "calib" / "sim_default.yaml")
    empty = {cam.name: rgb for cam, rgb in sim.empty_table()}
    sim.reset(5, NAMES)
    state = sim.state()
    for (cam, render), c in zip(sim.observe(), calib, strict=True):
        h, w = render.labels.shape
        pusher = pusher_silhouette(c, w, h, state.pusher, 0.015, 0.12)
        assert pusher.sum() > 200, cam.name
        fg = background_mask(render.rgb, empty[cam.name], exclude=pusher) > 0
        objects = render.labels > 0
        assert (fg & ~objects).sum() == 0, cam.name
        assert (objects & ~fg & ~pusher).sum() < 0.01 * objects.sum(), cam.name
        # Without the pusher left out, it is a blob of its own.
        with_pusher = background_mask(render.rgb, empty[cam.name]) > 0
        assert (with_pusher & pusher & ~objects).sum() > 100, cam.name
    # The intrinsics follow the frame size: the same silhouette at half resolution.
    half = pusher_silhouette(calib[0], 320, 240, state.pusher, 0.015, 0.12)
    full = pusher_silhouette(calib[0], 640, 480, state.pusher, 0.015, 0.12)
    small = cv2.resize(full.astype(np.uint8), (320, 240), interpolation=cv2.INTER_AREA) > 0
    assert (half ^ small).sum() < 0.15 * half.sum()
