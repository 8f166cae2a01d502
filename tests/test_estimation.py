"""Light and pose estimation by CMA-ES over the shipped quick KiloOSF models, on scenes
simulated here."""

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from osf_interfaces.arrays import CameraArrays
from osf_interfaces.calibration_file import load_calibration
from osf_perception.estimation.light import REAL_LIGHT, SIM_LIGHT, estimate_light
from osf_perception.estimation.pose import (
    BY_OBJECT,
    INITIAL_START,
    REFINE_MASKS,
    REST_PRIOR,
    REST_TOLERANCE,
    TRACKING_APPEARANCE,
    TRACKING_MASKS,
    UNSEEN,
    ObservedViews,
    PoseSearch,
    estimate_poses,
    image_error,
    object_iou_losses,
    params_to_poses,
    refine_estimate,
    score,
    tilt_off_rest,
    triangulate_masks,
)
from osf_perception.kiloosf.renderer import RenderLight, render_views
from osf_sim_bridge.camera import Light, SimCamera
from osf_sim_bridge.catalogue import object_spec
from osf_sim_bridge.scenes import sample_scene
from osf_sim_bridge.world import World

REPO = Path(__file__).resolve().parents[1]
NAMES = ["003_cracker_box", "006_mustard_bottle", "010_potted_meat_can"]
SIM_LIGHT_DIR = (0.35, -0.45, 0.82)


@pytest.fixture(scope="module")
def models(shipped_models):
    return [shipped_models(n) for n in NAMES]


@pytest.fixture(scope="module")
def scene():
    rig = load_calibration(REPO / "calib" / "sim_default.yaml")
    sims = [SimCamera.from_calibration(c).scaled(128, 128) for c in rig]
    cams = [CameraArrays(s.name, s.intrinsics, s.table_from_camera) for s in sims]
    light = Light(direction=SIM_LIGHT_DIR, shadow=False)
    with World() as empty:
        empty.reset([], np.zeros((0, 7)))
        background = np.stack([empty.render(c, light).rgb for c in sims])
    world = World()
    layout = sample_scene(np.random.default_rng(21), [object_spec(n) for n in NAMES])
    world.reset(NAMES, layout.poses, layout.pusher_xy)

    def observe():
        renders = [world.render(c, light) for c in sims]
        return ObservedViews(cams, np.stack([r.rgb for r in renders]),
                           np.stack([r.labels for r in renders]),
                           RenderLight(direction=SIM_LIGHT_DIR), background)

    yield world, observe
    world.close()


def position_errors(estimate, truth):
    return np.linalg.norm(estimate[:, :3] - truth[:, :3], axis=1)


def test_params_normalise_quaternions_before_rendering():
    poses = params_to_poses(np.array([[0.1, 0.2, 0.05, 0.0, 0.0, 0.3, 0.3]]), 1)
    np.testing.assert_allclose(np.linalg.norm(poses[0, 0, 3:]), 1.0)
    with pytest.raises(ValueError, match="loss must be one of"):
        PoseSearch(0.1, 10, 1, loss="l2")
    with pytest.raises(ValueError, match="iterations >= 0"):
        PoseSearch(0.1, 10, -1)


# Pushes of one object at a time in three directions, as a planner's actions would move them.
PUSHES = [(0.02, 0.0), (0.0, -0.02), (-0.014, 0.014)]


def pushed(truth: np.ndarray, k: int, push) -> np.ndarray:
    moved = truth.copy()
    moved[k, :2] += push
    return moved


def assert_followed(tracked: list[np.ndarray], truths, starts):
    """Each pushed object's error against a tracker that returns its start (the no-motion
    baseline, measured here): at most 0.6 of it in every push and half of it on average.
    Objects not pushed stay within 1.2 cm."""
    ratios = []
    for k, (est, truth, start) in enumerate(zip(tracked, truths, starts, strict=True)):
        error, baseline = position_errors(est, truth), position_errors(start, truth)
        ratios.append(error[k] / baseline[k])
        assert np.all(np.delete(error, k) < 0.012), (k, error)
    assert max(ratios) <= 0.6 and np.mean(ratios) <= 0.5, ratios


def test_initial_estimate_improves_on_triangulated_masks_then_tracks_pushes(models, scene):
    world, observe = scene
    truth0 = world.object_poses()
    obs = observe()
    # As the estimator makes it by default: the triangulated start with no joint search (the
    # appendix's joint stage, INITIAL_MASKS, returned it unchanged here: issue 16, point 9),
    # then the narrow per-object one.
    stage = estimate_poses(models, obs, INITIAL_START, None, seed=0)
    first = refine_estimate(stage, models, obs, REFINE_MASKS, seed=0)
    # Triangulated mask centroids, the search's start, put every object within a few
    # centimetres; the search must do better on the simulator's truth, not only on its loss.
    start = triangulate_masks(obs, len(models), models)
    np.testing.assert_array_equal(stage.poses, start)
    before, after = position_errors(start, truth0), position_errors(first.poses, truth0)
    assert np.all(before < 0.04) and np.all(after < 0.02), (before, after)
    assert after.mean() <= 0.7 * before.mean(), (before, after)
    assert first.loss < score(models, start[None], obs, "iou")[0]
    tracked, truths = [], []
    for k, push in enumerate(PUSHES):
        world.reset(NAMES, pushed(truth0, k, push), settle_steps=60)
        truths.append(world.object_poses())
        result = estimate_poses(models, observe(), TRACKING_MASKS, first.poses, seed=1)
        tracked.append(result.poses)
        assert result.seconds < first.seconds
    assert_followed(tracked, truths, [first.poses] * len(PUSHES))
    world.reset(NAMES, truth0, settle_steps=60)  # as the other tests expect the scene


def test_tracking_pushes_by_appearance_with_masks_in_the_first_frame_only(models, scene):
    world, observe = scene
    truth0 = world.object_poses()
    # The last estimate: the truth off by a few millimetres (the initial search is tested above).
    last = truth0.copy()
    last[:, :3] += np.random.default_rng(5).normal(0.0, 0.003, (len(last), 3))
    assert TRACKING_APPEARANCE.loss == "mse" and TRACKING_APPEARANCE.image_size == 32
    tracked, truths = [], []
    for k, push in enumerate(PUSHES):
        world.reset(NAMES, pushed(truth0, k, push), settle_steps=60)
        truths.append(world.object_poses())
        later = observe()
        unmasked = ObservedViews(later.cameras, later.rgb, None, later.light, later.background)
        tracked.append(estimate_poses(models, unmasked, TRACKING_APPEARANCE, last,
                                      seed=2).poses)
    assert_followed(tracked, truths, [last] * len(PUSHES))
    world.reset(NAMES, truth0, settle_steps=60)  # as the other tests expect the scene


def test_pixels_the_robot_hides_count_for_no_object():
    """Object 1 rendered whole; its mask cut in half by the pusher in front of it. Observed as
    the table there, the cut costs half the IoU; observed UNSEEN, nothing. A render that puts
    object 2 on UNSEEN pixels is not charged for them either, and the appearance error skips
    them."""
    pred = torch.zeros((2, 1, 8, 8), dtype=torch.uint8)
    pred[:, 0, 2:6, 2:6] = 1
    pred[:, 0, 0:2, 6:8] = 2
    pred[1, 0, 6:8, 0:2] = 2            # and on pixels the robot hides
    cut = torch.zeros((1, 8, 8), dtype=torch.uint8)
    cut[0, 2:6, 2:4] = 1
    cut[0, 0:2, 6:8] = 2
    hidden = cut.clone()
    hidden[0, 2:6, 4:6] = UNSEEN
    hidden[0, 6:8, 0:2] = UNSEEN
    plain = object_iou_losses(pred, cut, 2)
    robot = object_iou_losses(pred, hidden, 2)
    np.testing.assert_allclose(plain, [[0.5, 0.0], [0.5, 0.5]])
    np.testing.assert_allclose(robot, [[0.0, 0.0], [0.0, 0.0]])

    rgb = torch.zeros((1, 1, 8, 8, 3))
    target = np.zeros((1, 8, 8, 3), np.uint8)
    target[0, 2:6, 4:6] = 255           # the pusher, in front of object 1
    obs = ObservedViews([], target, hidden.numpy())
    assert float(image_error(rgb, pred[:1], obs)[0]) == 0.0
    assert float(image_error(rgb, pred[:1], replace(obs, labels=cut.numpy()))[0]) > 0.1


def test_any_renderer_can_score_the_search():
    """The search needs only a scorer: here a quadratic bowl around a known scene."""
    class Box:
        bbox = (np.array([-0.02, -0.02, -0.02]), np.array([0.02, 0.02, 0.02]))

    target = np.array([[0.12, -0.07, 0.03, 0.0, 0.0, 0.0, 1.0],
                       [-0.05, 0.15, 0.04, 0.0, 0.0, 0.0, 1.0]])
    calls = []

    def bowl(poses, obs, loss):
        calls.append(len(poses))
        return ((poses[..., :3] - target[None, :, :3]) ** 2).sum(axis=(1, 2))

    start = target.copy()
    start[:, :2] += [[0.03, -0.02], [-0.02, 0.03]]
    result = estimate_poses([Box(), Box()], ObservedViews([], None, None), PoseSearch(0.02, 40, 30),
                            start, seed=3, scorer=bowl)
    assert np.abs(result.poses[:, :3] - target[:, :3]).max() < 0.003
    assert sum(calls) == result.renders and result.history == sorted(result.history,
                                                                     reverse=True)


def test_per_object_search_moves_one_object_at_a_time():
    class Box:
        bbox = (np.array([-0.02, -0.02, -0.02]), np.array([0.02, 0.02, 0.02]))

    target = np.array([[0.10, 0.05, 0.03, 0.0, 0.0, 0.0, 1.0],
                       [-0.08, -0.12, 0.04, 0.0, 0.0, 0.0, 1.0]])
    varied = []

    def bowl(poses, obs, loss):
        # Which objects differ between the candidates of this call.
        varied.append(tuple(np.flatnonzero(np.ptp(poses[..., :3], axis=0).max(axis=1) > 0)))
        return ((poses[..., :3] - target[None, :, :3]) ** 2).sum(axis=(1, 2))

    start = target.copy()
    start[:, :2] += [[-0.02, 0.02], [0.02, 0.01]]
    search = PoseSearch(0.01, 16, 25, per_object=True)
    result = estimate_poses([Box(), Box()], ObservedViews([], None, None), search, start, seed=4,
                            scorer=bowl)
    assert np.abs(result.poses[:, :3] - target[:, :3]).max() < 0.003
    assert {v for v in varied if v} == {(0,), (1,)}
    assert len(result.history) == 2 * search.iterations


def test_separable_search_follows_every_object_where_the_joint_one_keeps_its_start():
    """Three objects each pushed 1.5 cm, tracking's 50 x 2 at sigma 0.01: the joint 21-D search
    keeps a candidate only if it betters the three together; one run per object in the same
    renders, each told its own object's loss, takes every object further (five seeds). Every
    candidate scene moves every object, and a coupling that makes an object worse where the
    others moved sends it back to its start."""
    class Box:
        bbox = (np.array([-0.02, -0.02, -0.02]), np.array([0.02, 0.02, 0.02]))

    target = np.array([[0.10, 0.05, 0.03, 0.0, 0.0, 0.0, 1.0],
                       [-0.08, -0.12, 0.03, 0.0, 0.0, 0.0, 1.0],
                       [0.02, 0.15, 0.03, 0.0, 0.0, 0.0, 1.0]])
    start = target.copy()
    start[:, :2] += [[0.015, 0.0], [0.0, -0.015], [-0.011, 0.011]]
    calls, varied = [], []

    def bowls(poses, obs, loss):
        calls.append(len(poses))
        if len(poses) > 1:
            varied.append(np.ptp(poses[..., :3], axis=0).max(axis=1) > 0)
        per_object = 100 * ((poses[..., :3] - target[None, :, :3]) ** 2).sum(-1)
        return per_object if loss == BY_OBJECT else per_object.sum(-1)

    def errors(poses):
        return np.linalg.norm(poses[:, :2] - target[:, :2], axis=1)

    obs, boxes = ObservedViews([], None, None), [Box(), Box(), Box()]
    before, joint_errors, separable_errors = errors(start), [], []
    for seed in range(5):
        joint = estimate_poses(boxes, obs, TRACKING_MASKS, start, seed=seed, scorer=bowls)
        joint_errors.append(errors(joint.poses))
        calls.clear()
        varied.clear()
        separable = estimate_poses(boxes, obs, replace(TRACKING_MASKS, separable=True), start,
                                   seed=seed, scorer=bowls)
        separable_errors.append(errors(separable.poses))
        assert all(v.all() for v in varied) and len(varied) == TRACKING_MASKS.iterations
        assert sum(calls) == separable.renders <= joint.renders + 5
        assert separable.loss == pytest.approx(bowls(separable.poses[None], obs, "iou")[0])
    assert np.all(np.array(separable_errors) < 0.4 * before), separable_errors
    assert np.mean(separable_errors) < 0.6 * np.mean(joint_errors), (separable_errors,
                                                                       joint_errors)
    # Each run learns from its own object's losses: over a longer search (16 x 10 from 3 cm)
    # runs told the scene's total instead end 2.9 mm off on average, against 1.6.
    far = target.copy()
    far[:, :2] += 2 * (start[:, :2] - target[:, :2])
    longer = [errors(estimate_poses(boxes, obs, PoseSearch(0.01, 16, 10, separable=True), far,
                                    seed=seed, scorer=bowls).poses) for seed in range(5)]
    assert np.mean(longer) < 0.0022, longer

    def hidden(poses, obs, loss):
        # Object 0's loss grows where object 1 moved over 6 mm from its start (it hides object
        # 0 there): object 0 gains in the candidates where object 1 stayed near, not with
        # object 1 where its own run takes it.
        per_object = 100 * ((poses[..., :3] - target[None, :, :3]) ** 2).sum(-1)
        moved = np.linalg.norm(poses[:, 1, :2] - start[1, :2], axis=-1)
        per_object[:, 0] += 50 * np.maximum(0.0, moved - 0.006)
        return per_object if loss == BY_OBJECT else per_object.sum(-1)

    coupled = estimate_poses(boxes, obs, replace(TRACKING_MASKS, separable=True), start,
                             seed=2, scorer=hidden)
    np.testing.assert_array_equal(coupled.poses[0], start[0])
    assert errors(coupled.poses)[1] < 0.5 * before[1]
    with pytest.raises(ValueError, match="separable"):
        PoseSearch(0.01, 16, 8, per_object=True, separable=True)
    with pytest.raises(ValueError, match="separable"):
        PoseSearch(0.01, 16, 8, loss="mse", separable=True)


def test_a_finer_step_settles_an_estimate_at_rest_where_trackings_jitters():
    """Tracking the same scene again and again (objects at rest near a goal), each search from
    the last: three objects 2 mm off their losses' minima end 0.27 mm off on average at a
    third of tracking's sigma (five seeds of five searches), 0.94 mm at tracking's own, whose
    samples land too far to find the last millimetre. Per-object step sizes need a separable
    search, and as many positive factors as objects."""
    class Box:
        bbox = (np.array([-0.02, -0.02, -0.02]), np.array([0.02, 0.02, 0.02]))

    target = np.array([[0.10, 0.05, 0.03, 0.0, 0.0, 0.0, 1.0],
                       [-0.08, -0.12, 0.03, 0.0, 0.0, 0.0, 1.0],
                       [0.02, 0.15, 0.03, 0.0, 0.0, 0.0, 1.0]])

    def bowls(poses, obs, loss):
        per_object = 100 * ((poses[..., :3] - target[None, :, :3]) ** 2).sum(-1)
        return per_object if loss == BY_OBJECT else per_object.sum(-1)

    obs, boxes = ObservedViews([], None, None), [Box(), Box(), Box()]
    search = replace(TRACKING_MASKS, separable=True)

    def settled(scale):
        out = []
        for seed in range(5):
            poses = target.copy()
            poses[:, :2] += 0.002 * np.array([[1.0, 0.0], [0.0, -1.0], [-0.7, 0.7]])
            for step in range(5):
                poses = estimate_poses(boxes, obs, search, poses, seed=10 * seed + step,
                                       scorer=bowls, sigma_scale=np.full(3, scale)).poses
            out.append(np.linalg.norm(poses[:, :3] - target[:, :3], axis=1))
        return np.array(out)

    fine, full = settled(0.3), settled(1.0)
    assert fine.mean() < 0.0005 and fine.max() < 0.0008, fine
    assert full.mean() > 2 * fine.mean(), (full, fine)
    with pytest.raises(ValueError, match="separable"):
        estimate_poses(boxes, obs, TRACKING_MASKS, target, scorer=bowls,
                       sigma_scale=np.full(3, 0.3))
    with pytest.raises(ValueError, match="3 positive"):
        estimate_poses(boxes, obs, search, target, scorer=bowls, sigma_scale=[0.3, 0.0, 1.0])


def test_yaw_sweep_leaves_a_wrong_yaw_a_narrow_search_cannot():
    """A loss with a local minimum 40 degrees off the true yaw: the narrow search stays there,
    the sweep about the estimate finds the true yaw and the search finishes from it."""
    from scipy.spatial.transform import Rotation

    class Box:
        bbox = (np.array([-0.02, -0.02, -0.02]), np.array([0.02, 0.02, 0.02]))

    target = np.array([[0.05, 0.02, 0.03, 0.0, 0.0, 0.0, 1.0]])
    trap = np.radians(40)

    def loss(poses, obs, kind):
        yaw = Rotation.from_quat(poses[:, 0, 3:]).as_euler("zyx")[:, 0]
        well = np.minimum(np.abs(yaw), 0.3 + 0.5 * np.abs(yaw - trap))
        return ((poses[..., :3] - target[None, :, :3]) ** 2).sum(axis=(1, 2)) + well

    start = target.copy()
    start[0, 3:] = Rotation.from_euler("z", trap).as_quat()
    obs = ObservedViews([], None, np.zeros((1, 2, 2), np.uint8))
    narrow = PoseSearch(0.01, 16, 8, per_object=True)
    stuck = estimate_poses([Box()], obs, narrow, start, seed=5, scorer=loss)
    swept = estimate_poses([Box()], obs, PoseSearch(0.01, 16, 8, per_object=True, yaw_sweep=24),
                           start, seed=5, scorer=loss)

    def yaw_deg(poses):
        return abs(np.degrees(Rotation.from_quat(poses[0, 3:]).as_euler("zyx")[0]))

    assert yaw_deg(stuck.poses) > 30
    assert yaw_deg(swept.poses) < 5
    assert swept.loss < stuck.loss and swept.renders > stuck.renders
    with pytest.raises(ValueError, match="yaw_sweep"):
        PoseSearch(0.01, 16, 8, yaw_sweep=1)


def test_refinement_after_the_initial_search_brings_objects_closer(models, scene):
    world, observe = scene
    truth = world.object_poses()
    obs = observe()
    first = estimate_poses(models, obs, PoseSearch(0.2, 20, 2), None, seed=0)
    refined = refine_estimate(first, models, obs, REFINE_MASKS, seed=0)
    before, after = position_errors(first.poses, truth), position_errors(refined.poses, truth)
    assert after.mean() < before.mean(), (before, after)
    assert np.all(after < 0.02), after
    assert refined.seconds > first.seconds and refined.renders > first.renders


def test_observations_resize_with_their_intrinsics(scene):
    _, observe = scene
    obs = observe()
    small = obs.resized(32)
    assert small.rgb.shape == (3, 32, 32, 3) and small.labels.shape == (3, 32, 32)
    assert small.background.shape == (3, 32, 32, 3)
    for big, cam in zip(obs.cameras, small.cameras, strict=True):
        np.testing.assert_allclose(cam.intrinsics.k[0, 0], big.intrinsics.k[0, 0] / 4)
        np.testing.assert_allclose(cam.intrinsics.k[0, 2] + 0.5, (big.intrinsics.k[0, 2] + 0.5)
                                   / 4)
    assert set(np.unique(small.labels)) <= set(np.unique(obs.labels))
    assert obs.resized(128) is obs


def test_light_estimate_is_within_20_degrees(models, scene):
    world, observe = scene
    estimate = estimate_light(models, world.object_poses(), observe(), SIM_LIGHT, seed=0)
    d = np.asarray(estimate.light.direction) / np.linalg.norm(estimate.light.direction)
    truth = np.asarray(SIM_LIGHT_DIR) / np.linalg.norm(SIM_LIGHT_DIR)
    assert np.degrees(np.arccos(np.clip(d @ truth, -1, 1))) < 20


def test_real_light_model_recovers_a_known_spotlight(models, scene):
    """The appendix's 7-D spotlight search (50 x 15 at sigma 7.5, its bounds and start) on views
    the models render under a spotlight off to one side: the light reaches the objects from
    within 10 degrees of where it truly does."""
    world, observe = scene
    poses = world.object_poses()
    obs = observe().resized(48)
    truth = RenderLight(position=(0.6, -0.9, 1.2), look_at=(0.05, 0.0, 0.0), intensity=1.0)
    rgb = render_views(models, poses, obs.cameras, truth).rgb.clamp(0, 1).numpy()
    shone = ObservedViews(obs.cameras, (rgb * 255).round().astype(np.uint8), obs.labels)
    estimate = estimate_light(models, poses, shone, REAL_LIGHT, seed=0)
    assert estimate.light.position is not None and estimate.light.look_at is not None
    centre = poses[:, :3].mean(axis=0)
    got, want = (np.asarray(estimate.light.position) - centre,
                 np.asarray(truth.position) - centre)
    cos = got @ want / np.linalg.norm(got) / np.linalg.norm(want)
    assert np.degrees(np.arccos(np.clip(cos, -1, 1))) < 10


def test_tilt_off_rest_is_zero_on_every_face_and_grows_with_the_tilt():
    from scipy.spatial.transform import Rotation

    faces = Rotation.from_euler("xy", [[0, 0], [90, 0], [180, 0], [-90, 0], [0, 90], [0, -90]],
                                degrees=True)
    yaws = Rotation.from_euler("z", [[0], [33], [150]], degrees=True)
    resting = np.concatenate([(y * faces).as_quat() for y in yaws])
    poses = np.concatenate([np.zeros((len(resting), 3)), resting], 1)[None]
    np.testing.assert_allclose(tilt_off_rest(poses), 0.0, atol=1e-12)
    tilted = Rotation.from_euler("ZX", [[40, 20], [0, -20], [70, 110]], degrees=True) \
        .as_quat()
    poses = np.concatenate([np.zeros((3, 3)), tilted], 1)[:, None]
    np.testing.assert_allclose(tilt_off_rest(poses)[:, 0], 1 - np.cos(np.radians(20)))
    np.testing.assert_allclose(tilt_off_rest(poses, np.radians(15))[:, 0],
                               np.cos(np.radians(15)) - np.cos(np.radians(20)))
    assert np.all(tilt_off_rest(poses, np.radians(25)) == 0)
    with pytest.raises(ValueError, match="rest_prior"):
        PoseSearch(0.01, 16, 8, rest_prior=-1.0)


def test_the_rest_prior_keeps_a_tracked_box_level_where_its_masks_cannot_tell_the_tilt():
    """A loss blind to roll and pitch (a silhouette that barely changes as the can tilts):
    tracked through 120 small pushes free in 6-DoF, the box ends up tipped onto its side; with
    the rest prior it stays within a few degrees of its tolerance, and follows them as closely."""
    from scipy.spatial.transform import Rotation

    class Box:
        bbox = (np.array([-0.03, -0.05, -0.04]), np.array([0.03, 0.05, 0.04]))

    obs = ObservedViews([], None, np.zeros((1, 2, 2), np.uint8))
    start = np.array([[0.0, 0.0, 0.04, 0.0, 0.0, 0.0, 1.0]])

    def track(rest_prior):
        poses, tilts, misses = start.copy(), [], []
        for step in range(1, 121):
            target = start[0, :3] + [0.002 * step, 0.001 * step, 0.0]

            def loss(candidates, obs, kind, target=target):
                yaw = Rotation.from_quat(candidates[:, 0, 3:]).as_euler("zyx")[:, 0]
                return 20 * np.linalg.norm(candidates[:, 0, :3] - target, axis=1) + \
                    np.abs(yaw)

            search = replace(TRACKING_MASKS, rest_prior=rest_prior)
            poses = estimate_poses([Box()], obs, search, poses, seed=step, scorer=loss).poses
            up = Rotation.from_quat(poses[0, 3:]).as_matrix()[2, 2]
            tilts.append(np.degrees(np.arccos(np.clip(up, -1, 1))))
            misses.append(np.linalg.norm(poses[0, :3] - target))
        return np.array(tilts), np.array(misses)

    free_tilt, free_miss = track(0.0)
    level_tilt, level_miss = track(REST_PRIOR)
    assert free_tilt.max() > 45
    assert level_tilt.max() < np.degrees(REST_TOLERANCE) + 5
    assert level_miss.mean() < 0.004 and level_miss.mean() < 1.5 * free_miss.mean()
