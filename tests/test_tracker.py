"""The estimator's loop without ROS: a lost track is searched again (narrowly first), a warm
start skips the initial search, and the kept estimate a restart reads is checked before use."""

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from osf_interfaces.arrays import CameraArrays, ViewArrays
from osf_interfaces.calibration_file import load_calibration
from osf_perception.estimation import tracker as tracker_module
from osf_perception.estimation.light import LightSearch
from osf_perception.estimation.pose import (
    REAL_FROM_PRIOR,
    PoseSearch,
    object_losses,
    refine_estimate,
)
from osf_perception.estimation.tracker import (
    Tracker,
    TrackerSettings,
    observation_from_views,
    save_poses,
    saved_poses,
)
from osf_perception.ingest import PUSHER_LENGTH, PUSHER_RADIUS, label_robot, pusher_silhouette
from osf_perception.kiloosf.renderer import RenderLight
from osf_sim_bridge.camera import Light, SimCamera
from osf_sim_bridge.catalogue import object_spec
from osf_sim_bridge.scenes import sample_scene
from osf_sim_bridge.world import World

REPO = Path(__file__).resolve().parents[1]
NAMES = ["003_cracker_box", "006_mustard_bottle", "010_potted_meat_can"]
# The node's searches, the initial one cut down as in the perception chain test.
SETTINGS = TrackerSettings(initial=PoseSearch(sigma=0.2, population=80, iterations=4),
                           light=None)


@pytest.fixture(scope="module")
def models(shipped_models):
    return [shipped_models(n) for n in NAMES]


@pytest.fixture(scope="module")
def rig():
    """(world, observe(seed) -> (views, true poses)): settled scenes seen by the three
    calibrated cameras at 128x128 with their masks."""
    cams = [SimCamera.from_calibration(c).scaled(128, 128)
            for c in load_calibration(REPO / "calib" / "sim_default.yaml")]
    world = World()

    def observe(seed, poses=None):
        """The scene of ``seed``, or that scene's objects placed at ``poses`` and settled."""
        layout = sample_scene(np.random.default_rng(seed), [object_spec(n) for n in NAMES])
        world.reset(NAMES, layout.poses if poses is None else poses, layout.pusher_xy)
        views = []
        for cam in cams:
            r = world.render(cam, Light(shadow=False))
            views.append(ViewArrays(cam.name, r.rgb, r.labels.astype(np.uint8), list(NAMES),
                                    cam.intrinsics, cam.table_from_camera))
        return views, world.object_poses()

    yield world, observe
    world.close()


def errors(estimate, truth):
    return np.linalg.norm(estimate[:, :3] - truth[:, :3], axis=1)


def test_a_scene_that_changed_under_the_tracker_is_searched_again(models, rig, monkeypatch):
    """Narrowly first; that search is part of tracking, so it keeps tracking's rest prior
    (objects rest on the table) while the first estimate's refinement is free."""
    _, observe = rig
    priors = []

    def refine(*args, **kwargs):
        priors.append(args[3].rest_prior)
        return refine_estimate(*args, **kwargs)
    monkeypatch.setattr(tracker_module, "refine_estimate", refine)
    tracker = Tracker(models, SETTINGS)
    assert SETTINGS.tracking.rest_prior > 0
    views, truth = observe(31)
    assert errors(tracker.update(views).poses, truth).max() < 0.03
    assert tracker.state.reinitialised == 0
    views, truth = observe(32)            # the world reset to another scene
    result = tracker.update(views)
    assert tracker.state.reinitialised == 1
    assert errors(result.poses, truth).max() < 0.03
    # found again by the narrow search from the masks' centres, not the initial search
    assert tracker.state.found_narrowly == 1
    assert priors == [0.0, SETTINGS.tracking.rest_prior]


def test_objects_pushed_beyond_trackings_reach_are_followed_without_the_initial_search(
        models, rig):
    """The planner pushes an object up to ~9 cm per action; tracking's sigma (1 cm, two
    iterations) follows about 1 cm. Each object in turn is moved 3-4 cm, in its own direction:
    the estimate follows it to within a third of the move, by the moved start and the narrow
    search, not the initial one."""
    _, observe = rig
    tracker = Tracker(models, SETTINGS)
    views, truth = observe(35)
    tracker.update(views)
    for k, shift in enumerate([(0.035, 0.0), (0.0, -0.03), (-0.025, 0.025)]):
        poses = truth.copy()
        poses[k, :2] += shift
        views, moved = observe(35, poses)
        push = np.linalg.norm(moved[:, :2] - truth[:, :2], axis=1)
        assert push[k] > 0.025                 # the world moved it (settling keeps most)
        estimate = tracker.update(views).poses
        assert errors(estimate, moved)[k] < push[k] / 3, (k, errors(estimate, moved), push)
        assert errors(estimate, moved).max() < 0.01
        truth = moved
    assert tracker.state.reinitialised == tracker.state.found_narrowly   # no initial search


def test_objects_at_rest_are_tracked_at_a_finer_step_than_a_pushed_one(models, rig,
                                                                       monkeypatch):
    """An object whose masks' centre stayed put since the last observation is searched at
    ``still_sigma`` of tracking's sigma (its estimate settles instead of jittering by tracking's
    steps, as at a goal); one that moved, at tracking's sigma. Moving the box 2 cm also shifts
    the can's masks (the box hides more of it in a view), so the can, though it did not move,
    gets tracking's sigma too: the masks' centre errs on the side of searching wide."""
    _, observe = rig
    scales, searched = [], tracker_module.estimate_poses

    def estimate(*args, **kwargs):
        scales.append(kwargs.get("sigma_scale"))
        return searched(*args, **kwargs)
    monkeypatch.setattr(tracker_module, "estimate_poses", estimate)
    tracker = Tracker(models, SETTINGS)
    views, truth = observe(35)
    tracker.update(views)
    poses = truth.copy()
    poses[0, :2] += (0.02, 0.0)
    moved_views, _ = observe(35, poses)
    tracker.update(moved_views)
    tracker.update(moved_views)         # nothing moved since
    still = SETTINGS.still_sigma
    assert still < 1 and SETTINGS.still_below > 0
    np.testing.assert_allclose(scales[-2], [1.0, still, 1.0])
    np.testing.assert_allclose(scales[-1], [still, still, still])
    tracker = Tracker(models, replace(SETTINGS, still_below=None))
    tracker.update(views)
    tracker.update(views)
    assert scales[-1] is None


def yaw_errors_deg(estimate, truth):
    """Per object, the yaw between two poses modulo a half turn (a silhouette cannot tell)."""
    turn = (Rotation.from_quat(estimate[:, 3:]) * Rotation.from_quat(truth[:, 3:]).inv())
    yaw = np.degrees(turn.as_euler("zyx")[:, 0]) % 180
    return np.minimum(yaw, 180 - yaw)


def test_objects_a_push_turned_are_followed_from_a_turned_start(models, rig):
    """A push turns a box as well as moving it; tracking's sigma turns it by about two degrees.
    Each object in turn moved 1.5 cm and turned 18 degrees: from a start also tried turned by
    +-15 degrees each is followed to within 1 cm without the narrow search, the box's yaw to
    within 3 degrees. From a start never turned, tracking leaves the box 12 degrees off (the
    test asked, before, that every object then needed the narrow search: which of them trips
    it depends on the seed, 1 of 3 with seed 1 even before objects at rest got finer steps)."""
    _, observe = rig
    turn = Rotation.from_euler("z", 18, degrees=True)

    def follow(settings):
        tracker = Tracker(models, settings)
        views, truth = observe(36)
        tracker.update(views)
        yaw_errors, searched = [], []
        for k, shift in enumerate([(0.015, 0.0), (0.0, -0.015), (-0.011, 0.011)]):
            poses = truth.copy()
            poses[k, :2] += shift
            poses[k, 3:] = (turn * Rotation.from_quat(poses[k, 3:])).as_quat()
            views, moved = observe(36, poses)
            before = tracker.state.reinitialised
            estimate = tracker.update(views).poses
            yaw_errors.append(yaw_errors_deg(estimate, moved)[k])
            searched.append(tracker.state.reinitialised > before)
            assert errors(estimate, moved).max() < 0.01, (k, errors(estimate, moved))
            truth = moved
        return np.array(yaw_errors), searched

    turned, turned_searched = follow(SETTINGS)
    # The cracker box's silhouettes pin its yaw; the bottle's and the can's, from the quick
    # models at 128 px, to some degrees (the narrow search leaves 3-12 degrees here).
    assert not any(turned_searched) and turned[0] < 3 and turned.max() < 12, (turned,
                                                                              turned_searched)
    never_turned, _ = follow(replace(SETTINGS, start_turns=(0.0,)))
    assert never_turned[0] > 8, never_turned


def test_what_the_pusher_hides_of_an_object_counts_against_it_only_unlabelled(models, rig):
    """The pusher pressed against each object in turn cuts its masks where it stands in front:
    at the object's true pose its (1 - IoU) rises well above its value with the pusher away,
    enough for tracking to take it for a stray. With the pusher's silhouette labelled robot,
    as camera_ingest passes the masks on, the loss at the truth is back near that value."""
    world, _ = rig
    cams = [SimCamera.from_calibration(c).scaled(128, 128)
            for c in load_calibration(REPO / "calib" / "sim_default.yaml")]
    specs = [object_spec(n) for n in NAMES]

    def loss_at_truth(k, robot):
        views = []
        for cam in cams:
            r = world.render(cam, Light(shadow=False))
            mask, labels = r.labels.astype(np.uint8), list(NAMES)
            if robot:
                silhouette = pusher_silhouette(
                    CameraArrays(cam.name, cam.intrinsics, cam.table_from_camera), 128, 128,
                    world.pusher_position(), PUSHER_RADIUS, PUSHER_LENGTH)
                mask, labels = label_robot(mask, labels, silhouette)
            views.append(ViewArrays(cam.name, r.rgb, mask, labels, cam.intrinsics,
                                    cam.table_from_camera))
        obs = observation_from_views(views, NAMES, RenderLight(), True)
        return object_losses(models, world.object_poses()[None], obs)[0, k]

    touching, labelled, away = [], [], []
    for seed in range(4):
        rng = np.random.default_rng(40 + seed)
        layout = sample_scene(rng, specs)
        for k in range(len(NAMES)):
            heading = rng.uniform(0, 2 * np.pi)
            d = np.array([np.cos(heading), np.sin(heading)])
            reach = np.linalg.norm(specs[k].dimensions[:2]) / 2 + 0.02
            world.reset(NAMES, layout.poses, layout.poses[k, :2] - d * reach)
            for _ in range(4):
                world.step(d * 0.05)
            touching.append(loss_at_truth(k, False))
            labelled.append(loss_at_truth(k, True))
            world.reset(NAMES, world.object_poses(), [0.45, 0.45], settle_steps=0)
            away.append(loss_at_truth(k, False))
    touching, labelled, away = map(np.mean, (touching, labelled, away))
    assert touching > away + 0.03, (touching, labelled, away)
    assert labelled < away + 0.3 * (touching - away), (touching, labelled, away)


def test_a_warm_start_tracks_without_the_initial_search(models, rig):
    _, observe = rig
    views, truth = observe(33)
    first = Tracker(models, SETTINGS).update(views)
    restarted = Tracker(models, SETTINGS)
    restarted.warm_start(first.poses)
    result = restarted.update(views)
    assert restarted.state.reinitialised == 0
    assert result.renders < first.renders / 3
    assert errors(result.poses, truth).max() < 0.03
    with pytest.raises(ValueError, match="finite poses of shape \\(3, 7\\)"):
        restarted.warm_start(np.full((3, 7), np.nan))


def test_a_detectors_prior_starts_the_estimate_once(models, rig):
    """Each object 3 cm off (in its own direction) and 20 degrees off in yaw, as a detector's
    poses might be: the appendix's 125 x 15 at sigma 0.05 then the refinement, each object's
    result against the initial search's from its masks alone (refined too), brings every
    object within 1 cm; the next update tracks as usual."""
    _, observe = rig
    tracker = Tracker(models, SETTINGS)
    views, truth = observe(35)
    rng = np.random.default_rng(35)
    prior = truth.copy()
    for k in range(len(prior)):
        heading = rng.uniform(0, 2 * np.pi)
        prior[k, :2] += 0.03 * np.array([np.cos(heading), np.sin(heading)])
        prior[k, 3:] = (Rotation.from_euler("z", rng.choice([-20, 20]), degrees=True)
                        * Rotation.from_quat(truth[k, 3:])).as_quat()
    tracker.set_prior(prior)
    result = tracker.update(views)
    both = (REAL_FROM_PRIOR.iterations * REAL_FROM_PRIOR.population
            + SETTINGS.initial.iterations * SETTINGS.initial.population)
    # both searches ran, then a refinement each (under 1000 renders apiece), nothing more
    assert both <= result.renders < both + 2000
    assert errors(result.poses, truth).max() < 0.01, errors(result.poses, truth)
    assert tracker.state.from_prior == 1 and tracker.state.prior is None
    tracked = tracker.update(views)
    assert tracked.renders < result.renders / 10 and tracker.state.from_prior == 1
    with pytest.raises(ValueError, match="a pose prior needs finite poses of shape"):
        tracker.set_prior(prior[:2])
    with pytest.raises(ValueError, match="with NaN or inf"):
        tracker.set_prior(np.where(np.eye(3, 7, dtype=bool), np.nan, prior))


def test_the_light_is_left_to_after_the_first_scene_then_searched_once(models, rig):
    """The update returns the first poses without searching the light (the mask loss does
    not need it; the node publishes the scene first), and says the light is due."""
    _, observe = rig
    tracker = Tracker(models, replace(SETTINGS, light=LightSearch("sim", 0.8, 6, 1)))
    assert not tracker.light_due                  # no poses to light yet
    views, _ = observe(34)
    tracker.update(views)
    assert tracker.state.light_fit is None and tracker.light_due
    fit = tracker.estimate_light(views)
    assert np.isfinite(fit.loss) and not tracker.light_due
    tracker.update(views)
    assert tracker.state.light_fit is fit          # searched once, not at every update


def test_the_kept_estimate_is_used_only_when_fresh_and_of_these_objects(tmp_path):
    path, poses = tmp_path / "last.json", np.tile([0.1, 0.0, 0.05, 0, 0, 0, 1.0], (3, 1))
    assert saved_poses(path, NAMES, 30, 100.0)[0] is None
    save_poses(path, NAMES, poses, now=100.0)
    kept, why, saved_at = saved_poses(path, NAMES, 30, 110.0)
    np.testing.assert_allclose(kept, poses)
    assert "10.0 s old" in why and saved_at == 100.0
    assert saved_poses(path, NAMES, 30, 131.0)[0] is None
    assert "other objects" in saved_poses(path, NAMES[:2], 30, 110.0)[1]
    path.write_text("{not json")
    assert "unreadable" in saved_poses(path, NAMES, 30, 110.0)[1]


def _hide(views, name):
    """The views with ``name``'s mask pixels gone, as when it is hidden in every view."""
    out = []
    for v in views:
        mask = v.mask.copy()
        mask[mask == v.labels.index(name) + 1] = 0
        out.append(replace(v, mask=mask))
    return out


def test_an_object_hidden_in_every_view_is_held_and_found_when_it_shows_again(models, rig):
    """The scene goes on: the hidden object keeps its last pose at confidence 0 while the
    others are tracked; moved while hidden, it is searched again where it shows."""
    _, observe = rig
    tracker = Tracker(models, SETTINGS)
    views, truth = observe(41)
    first = tracker.update(views)
    with pytest.raises(tracker_module.EstimationError, match="no mask pixels for "
                                                             "010_potted_meat_can"):
        Tracker(models, SETTINGS).update(_hide(views, NAMES[2]))  # nothing to hold yet
    moved = truth.copy()
    moved[0, :2] += [0.02, -0.01]               # the box pushed, the can hidden and moved
    moved[2, :2] += [0.04, 0.03]
    views, truth = observe(41, moved)
    held = tracker.update(_hide(views, NAMES[2]))
    assert tracker.state.hidden == [NAMES[2]]
    np.testing.assert_array_equal(held.poses[2], first.poses[2])
    assert errors(held.poses, truth)[:2].max() < 0.01, errors(held.poses, truth)
    conf = tracker.confidences(held, len(views))
    assert conf[2] == 0.0 and conf[:2].min() > 0.5, conf
    everything = tracker.update([replace(v, mask=np.zeros_like(v.mask)) for v in views])
    np.testing.assert_array_equal(everything.poses, held.poses)
    assert tracker.confidences(everything, len(views)).max() == 0.0
    shown = tracker.update(views)
    assert tracker.state.hidden == [] and NAMES[2] in tracker.state.strays
    assert errors(shown.poses, truth).max() < 0.01, errors(shown.poses, truth)


def test_a_warm_start_that_does_not_fit_the_observation_is_dropped(models, rig):
    """Another episode's kept estimate: with tracking by appearance (masks in the first frame
    only) nothing would notice later, so the masks it starts on judge it; one that fits is
    taken; ``forget`` (a reset) searches anew and keeps the light."""
    _, observe = rig
    appearance = replace(SETTINGS, tracking=PoseSearch(sigma=0.01, population=50,
                                                       iterations=2, loss="mse"))
    old_views, _ = observe(42)
    views, truth = observe(43)
    kept = Tracker(models, SETTINGS).update(old_views).poses
    tracker = Tracker(models, appearance)
    tracker.warm_start(kept)
    result = tracker.update(views)
    assert tracker.state.warm_refused == 1
    assert errors(result.poses, truth).max() < 0.01, errors(result.poses, truth)
    fitting = Tracker(models, appearance)
    fitting.warm_start(result.poses)
    fitting.update(views)
    assert fitting.state.warm_refused == 0 and fitting.state.reinitialised == 0
    light = tracker.state.light
    tracker.forget()
    assert tracker.state.poses is None and tracker.state.light is light
    again = tracker.update(old_views)
    assert again.renders > 10 * SETTINGS.tracking.population   # the initial search ran
