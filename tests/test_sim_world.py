"""The simulated world (osf_sim_bridge library, no ROS): physics, catalogue, pusher, cameras."""

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from osf_interfaces.arrays import pose_to_matrix
from osf_interfaces.calibration_file import load_calibration
from osf_sim_bridge.camera import Light, SimCamera
from osf_sim_bridge.catalogue import CATALOGUE, OBJECT_NAMES, object_spec
from osf_sim_bridge.scenes import SceneConfig, _corners, footprints_overlap, sample_scene
from osf_sim_bridge.world import World, WorldConfig

REPO = Path(__file__).resolve().parents[1]
APPENDIX_OBJECTS = [
    "002_master_chef_can", "003_cracker_box", "004_sugar_box", "006_mustard_bottle",
    "007_tuna_fish_can", "008_pudding_box", "009_gelatin_box", "010_potted_meat_can",
    "011_banana", "019_pitcher_base", "021_bleach_cleanser", "022_windex_bottle", "024_bowl",
    "029_plate", "036_wood_block", "071_nine_hole_peg_test", "072a_toy_airplane",
    "073g_lego_duplo"]


def rig(width=320, height=240) -> list[SimCamera]:
    cams = load_calibration(REPO / "calib" / "sim_default.yaml")
    return [SimCamera.from_calibration(c).scaled(width, height) for c in cams]


def standing(name, x=0.0, y=0.0, yaw=0.0):
    z = CATALOGUE[name].dimensions[2] / 2 + 0.001
    return [x, y, z, *Rotation.from_euler("z", yaw).as_quat()]


@pytest.fixture
def world():
    with World(WorldConfig(settle_steps=240)) as w:
        yield w


def test_catalogue_holds_the_appendix_objects_with_sources():
    assert list(OBJECT_NAMES) == APPENDIX_OBJECTS
    for spec in CATALOGUE.values():
        assert spec.source and spec.mass > 0
        np.testing.assert_allclose(spec.bbox_max - spec.bbox_min, spec.dimensions)
    colours = {spec.parts[0].rgba for spec in CATALOGUE.values()}
    assert len(colours) >= 15, "proxies should look different from one another"
    with pytest.raises(KeyError, match="unknown object '999_nothing'"):
        object_spec("999_nothing")


@pytest.mark.parametrize("name", APPENDIX_OBJECTS)
def test_proxy_aabb_in_pybullet_matches_catalogue_dimensions(world, name):
    world.reset([name], [standing(name)], settle_steps=0)
    lo, hi = world.object_aabbs()[0]
    np.testing.assert_allclose(hi - lo, CATALOGUE[name].dimensions, atol=0.005)


def test_ycb_mesh_is_used_when_the_folder_has_it(tmp_path):
    mesh = tmp_path / "003_cracker_box" / "google_16k" / "textured.obj"
    mesh.parent.mkdir(parents=True)
    lo, hi = np.array([0.01, -0.05, 0.0]), np.array([0.07, 0.12, 0.2])  # off-centre on purpose
    corners = [[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]
    faces = [(1, 2, 4, 3), (5, 7, 8, 6), (1, 5, 6, 2), (3, 4, 8, 7), (1, 3, 7, 5), (2, 6, 8, 4)]
    mesh.write_text("".join(f"v {x} {y} {z}\n" for x, y, z in corners)
                    + "".join(f"f {a} {b} {c}\nf {a} {c} {d}\n" for a, b, c, d in faces))
    spec = object_spec("003_cracker_box", tmp_path)
    assert spec.mesh_file == str(mesh)
    np.testing.assert_allclose(spec.dimensions, hi - lo)
    assert object_spec("004_sugar_box", tmp_path).mesh_file is None  # no mesh: the proxy
    with World(WorldConfig(settle_steps=0), ycb_root=str(tmp_path)) as w:
        w.reset(["003_cracker_box"], [[0, 0, 0.3, 0, 0, 0, 1]], settle_steps=0)
        box_lo, box_hi = w.object_aabbs()[0]
        np.testing.assert_allclose(box_hi - box_lo, hi - lo, atol=0.005)
        np.testing.assert_allclose((box_lo + box_hi) / 2, [0, 0, 0.3], atol=0.005)


def test_push_along_x_moves_a_box_along_x(world):
    world.reset(["003_cracker_box"], [standing("003_cracker_box")], pusher_xy=[-0.1, 0.0])
    before = world.object_poses()[0]
    for _ in range(6):
        world.step([0.2, 0.0])  # 6 x 50/240 s x 0.2 m/s = 0.25 m of pusher travel
    after = world.object_poses()[0]
    # The pusher meets the box's -x face (at -0.03) after 0.06 m, then pushes it ~0.19 m.
    assert 0.15 < after[0] - before[0] < 0.21
    assert abs(after[1] - before[1]) < 0.02
    assert abs(after[2] - before[2]) < 0.005  # still standing on the table


def test_pusher_tracks_its_commanded_path_within_a_millimetre(world):
    world.reset(["036_wood_block"], [standing("036_wood_block", 0.1, 0.0)], pusher_xy=[-0.1, 0])
    start = world.pusher_position()
    path = start[:2].copy()
    worst = 0.0
    for v in ([0.25, 0.0], [0.25, 0.0], [0.3, 0.1], [0.0, -0.2], [-0.1, 0.1], [0.2, 0.0]):
        applied = world.step(v)
        path += applied * world.config.action_duration
        worst = max(worst, np.linalg.norm(world.pusher_position()[:2] - path))
    assert worst < 0.001
    assert world.object_poses()[0][0] > 0.12, "the block was in the way and must have moved"
    assert abs(world.pusher_position()[2] - world.config.pusher_clearance) < 0.001


def test_pusher_speed_is_clamped_to_the_limit():
    with World(WorldConfig(settle_steps=0, pusher_max_speed=0.2)) as w:
        w.reset([], np.zeros((0, 7)), pusher_xy=[0.0, 0.0])
        applied = w.step([3.0, 4.0])
        np.testing.assert_allclose(applied, [0.12, 0.16])
        np.testing.assert_allclose(w.pusher_position()[:2], applied * w.config.action_duration,
                                   atol=0.001)
        with pytest.raises(ValueError, match="finite"):
            w.step([np.nan, 0.0])


def test_same_seed_gives_the_same_trajectory_bit_for_bit():
    def run(seed):
        rng = np.random.default_rng(seed)
        names = ["003_cracker_box", "006_mustard_bottle", "024_bowl"]
        layout = sample_scene(rng, [object_spec(n) for n in names])
        with World() as w:
            w.reset(names, layout.poses, layout.pusher_xy)
            out = [w.object_poses()]
            for a in rng.uniform(-0.3, 0.3, size=(10, 2)):
                w.step(a)
                out.append(np.concatenate([w.object_poses().ravel(), w.pusher_position()]))
        return out[0], np.stack(out[1:])

    a, b, c = run(5), run(5), run(6)
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    assert not np.array_equal(a[1], c[1])


def test_scene_sampler_follows_the_appendix():
    specs = [object_spec(n) for n in ("003_cracker_box", "029_plate", "011_banana")]
    cfg = SceneConfig()
    for seed in range(20):
        layout = sample_scene(np.random.default_rng(seed), specs, cfg)
        assert np.all(np.abs(layout.poses[:, :2]) <= 0.15)
        rot = Rotation.from_quat(layout.poses[:, 3:])
        np.testing.assert_allclose(rot.apply([0, 0, 1])[:, 2], 1.0, atol=1e-9)  # upright
        polys = [_corners(p[:2], np.asarray(s.dimensions[:2]) / 2,
                          Rotation.from_quat(p[3:]).as_euler("xyz")[2])
                 for p, s in zip(layout.poses, specs, strict=True)]
        for i in range(3):
            for j in range(i + 1, 3):
                assert not footprints_overlap(polys[i], polys[j], 0.0)
    again = sample_scene(np.random.default_rng(3), specs, cfg)
    np.testing.assert_array_equal(again.poses, sample_scene(np.random.default_rng(3), specs,
                                                            cfg).poses)


def test_mask_pixels_lie_on_their_objects_by_k_pose_and_depth(world):
    names = ["003_cracker_box", "006_mustard_bottle", "024_bowl"]
    layout = sample_scene(np.random.default_rng(1), [object_spec(n) for n in names])
    world.reset(names, layout.poses, layout.pusher_xy)
    poses = world.object_poses()
    for cam in rig():
        render = world.render(cam)
        k, table_from_cam = cam.intrinsics.k, pose_to_matrix(cam.table_from_camera)
        for label, name in enumerate(names, start=1):
            v, u = np.nonzero(render.labels == label)
            assert len(u) > 100, f"{name} should be visible in {cam.name}"
            z = render.depth[v, u].astype(float)
            assert np.all(z > 0)
            cam_pts = np.stack([(u - k[0, 2]) / k[0, 0] * z, (v - k[1, 2]) / k[1, 1] * z, z,
                                np.ones_like(z)])
            obj_pts = (np.linalg.inv(pose_to_matrix(poses[label - 1])) @ table_from_cam
                       @ cam_pts)[:3]
            spec = object_spec(name)
            outside = (np.maximum(spec.bbox_min[:, None] - obj_pts, 0)
                       + np.maximum(obj_pts - spec.bbox_max[:, None], 0))
            assert np.linalg.norm(outside, axis=0).max() < 0.004, (cam.name, name)
        # And the other way round: each object's centre projects onto its own label.
        for label, pose in enumerate(poses, start=1):
            p = np.linalg.inv(table_from_cam) @ np.r_[pose[:3], 1.0]
            u, v = (k @ (p[:3] / p[2]))[:2]
            window = render.labels[int(round(v)) - 1:int(round(v)) + 2,
                                   int(round(u)) - 1:int(round(u)) + 2]
            assert label in window, (cam.name, names[label - 1])


def test_light_and_shadow_change_the_image_not_the_masks(world):
    world.reset(["003_cracker_box"], [standing("003_cracker_box")], settle_steps=0)
    cam = rig()[1]
    base = world.render(cam, Light(direction=(0.5, -0.5, 1.0), shadow=False))
    other = world.render(cam, Light(direction=(-0.8, 0.6, 0.3), shadow=False))
    shadowed = world.render(cam, Light(direction=(0.5, -0.5, 1.0), shadow=True))
    tinted = world.render(cam, Light(direction=(0.5, -0.5, 1.0), colour=(1.0, 0.4, 0.4),
                                     shadow=False))
    np.testing.assert_array_equal(base.labels, other.labels)
    on_box = base.labels == 1
    assert np.abs(base.rgb[on_box].astype(int) - other.rgb[on_box]).mean() > 5
    assert np.abs(base.rgb.astype(int) - shadowed.rgb).sum() > 0
    assert tinted.rgb[on_box][:, 1].mean() < base.rgb[on_box][:, 1].mean()
    with pytest.raises(ValueError, match="light direction"):
        Light(direction=(0.0, 0.0, 0.0))


def test_default_rig_is_three_webcams_looking_at_the_table():
    cams = load_calibration(REPO / "calib" / "sim_default.yaml")
    assert [c.name for c in cams] == ["cam0", "cam1", "cam2"]
    for cam in cams:
        assert (cam.intrinsics.width, cam.intrinsics.height) == (640, 480)
        assert 500 < cam.intrinsics.k[0, 0] < 800  # a webcam's 50-65 degree horizontal view
        p = np.linalg.inv(pose_to_matrix(cam.table_from_camera)) @ [0, 0, 0, 1]
        u, v = (cam.intrinsics.k @ (p[:3] / p[2]))[:2]
        assert p[2] > 0 and abs(u - 320) < 40 and abs(v - 240) < 60


def test_scaled_camera_keeps_the_field_of_view():
    cam = rig(640, 480)[0]
    small = cam.scaled(128, 128)
    fov = 2 * np.arctan(np.array([640, 480]) / 2 / np.diag(cam.intrinsics.k)[:2])
    fov_small = 2 * np.arctan(np.array([128, 128]) / 2 / np.diag(small.intrinsics.k)[:2])
    np.testing.assert_allclose(fov, fov_small)
    assert small.intrinsics.k[0, 2] == pytest.approx(63.5)


@pytest.mark.parametrize("width,height,cx,cy", [(64, 64, 31.5, 31.5), (64, 64, 20.0, 40.0),
                                                (65, 49, 32.0, 24.0), (128, 128, 63.5, 63.5)])
def test_renders_agree_with_k_to_a_fraction_of_a_pixel(width, height, cx, cy):
    """A block seen face-on, centred on the optical axis, has its mask centroid at (cx, cy)."""
    from osf_interfaces.arrays import Intrinsics
    from osf_sim_bridge.camera import look_at_pose

    k = np.array([[1.25 * width, 0, cx], [0, 1.25 * width, cy], [0, 0, 1]])
    cam = SimCamera("c", Intrinsics(width, height, k), look_at_pose([0, -0.5, 0], [0, 0, 0]))
    with World(WorldConfig(settle_steps=0), with_table=False) as w:
        w.reset(["036_wood_block"], [[0, 0, 0, 0, 0, 0, 1]])
        v, u = np.nonzero(w.render(cam, Light(shadow=False)).labels)
    assert abs(u.mean() - cx) < 0.1 and abs(v.mean() - cy) < 0.1


def test_place_puts_objects_at_poses_without_physics(world):
    names = ["003_cracker_box", "024_bowl"]
    world.reset(names, np.array([[0.0, 0.0, 0.2, 0, 0, 0, 1], [0.2, 0.1, 0.2, 0, 0, 0, 1.0]]),
                settle_steps=0)
    target = np.array([[0.1, -0.1, 0.3, *Rotation.from_euler("z", 0.4).as_quat()],
                       [-0.2, 0.05, 0.5, *Rotation.from_euler("x", 0.2).as_quat()]])
    world.place(target)
    np.testing.assert_allclose(world.object_poses(), target, atol=1e-6)
    with pytest.raises(ValueError, match="NaN"):
        world.place(np.full((2, 7), np.nan))


def test_the_worlds_clock_keeps_real_time_at_a_control_rate_that_does_not_divide_it():
    from osf_sim_bridge.realtime import RealTimeSteps

    steps = RealTimeSteps(1.0 / 240.0, max_steps=96)
    # 100 Hz ticks of 240 Hz physics: 2.4 steps a tick, so a second of ticks is 240 steps.
    total = sum(steps.advance(0.01)[0] for _ in range(100))
    assert abs(total - 240) <= 1, total
    # A stall runs at most max_steps and drops the rest; the time after it is not owed.
    n, dropped = steps.advance(2.0)
    assert n == 96 and dropped == pytest.approx(2.0 - 96 / 240, abs=1 / 240)
    assert steps.advance(0.01)[0] in (2, 3)
    steps.restart()
    assert steps.advance(1.0 / 480)[0] == 0 and steps.advance(1.0 / 480)[0] == 1
    with pytest.raises(ValueError, match="time_step"):
        RealTimeSteps(0.0, 4)


def test_push_demo_reports_an_object_that_fell_over():
    """push_demo names objects whose up axis turned by more than 30 degrees (a toppled bottle
    is a failure no final position error shows); a turn about the vertical is no tilt."""
    from osf_bringup.nodes.push_demo import FALLEN_DEG, tilt_degrees

    def pose(euler, angles):
        return [0.0, 0.0, 0.0, *Rotation.from_euler(euler, angles, degrees=True).as_quat()]

    start = np.array([pose("z", 0), pose("z", 60), pose("z", 60)])
    final = np.array([pose("x", 90), pose("z", 170), pose("zx", [170, 20])])
    np.testing.assert_allclose(tilt_degrees(start, final), [90.0, 0.0, 20.0], atol=1e-6)
    assert 20.0 < FALLEN_DEG < 90.0
