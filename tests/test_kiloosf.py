"""KiloOSF: a model trained briefly here on views the simulator renders here, then checked."""

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from osf_interfaces.arrays import CameraArrays
from osf_interfaces.calibration_file import load_calibration
from osf_perception.kiloosf.model import KiloOSF, ModelFileError, model_path
from osf_perception.kiloosf.renderer import (
    RenderLight,
    RenderSettings,
    render_views,
    trace_views,
)
from osf_perception.kiloosf.silhouette import render_silhouettes
from osf_perception.kiloosf.tiny_mlps import Blocks, GroupedLinear
from osf_perception.kiloosf.training import (
    PRESETS,
    TrainPreset,
    fit,
    load_views,
    silhouette_bands,
    training_rays,
)
from osf_sim_bridge.camera import Light, SimCamera
from osf_sim_bridge.catalogue import object_spec
from osf_sim_bridge.world import World, WorldConfig

REPO = Path(__file__).resolve().parents[1]
OBJECT = "010_potted_meat_can"
TRAINED_PSNR_DB = 28.0          # full-image PSNR, 128x128 held out (28.9 dB here)
TRAINED_OBJECT_PSNR_DB = 20.0   # the same over object pixels only (22.7 dB here)


@pytest.fixture(scope="module")
def trained(briefly_trained_models):
    model, report = briefly_trained_models(OBJECT)
    return model, report, briefly_trained_models.cache


def rig_cameras(size=128):
    cams = load_calibration(REPO / "calib" / "sim_default.yaml")
    sims = [SimCamera.from_calibration(c).scaled(size, size) for c in cams]
    return sims, [CameraArrays(s.name, s.intrinsics, s.table_from_camera) for s in sims]


def standing(x=0.0, y=0.0, yaw=0.3, name=OBJECT):
    from scipy.spatial.transform import Rotation

    z = object_spec(name).dimensions[2] / 2
    return np.array([x, y, z, *Rotation.from_euler("z", yaw).as_quat()])


def project(cam: CameraArrays, point) -> np.ndarray:
    from osf_interfaces.arrays import pose_to_matrix

    q = np.linalg.inv(pose_to_matrix(cam.table_from_camera)) @ np.r_[point, 1.0]
    return (cam.intrinsics.k @ (q[:3] / q[2]))[:2]


def iou(a, b):
    return np.logical_and(a, b).sum() / np.logical_or(a, b).sum()


def test_a_briefly_trained_model_reaches_its_psnr(trained):
    model, report, _ = trained
    assert report["psnr_db"] >= TRAINED_PSNR_DB, report
    assert report["psnr_object_pixels_db"] >= TRAINED_OBJECT_PSNR_DB, report
    assert report["seconds_total"] < 600


def test_bbox_is_read_from_occupancy_and_covers_the_object(trained):
    model, _, _ = trained
    lo, hi = model.bbox
    spec = object_spec(OBJECT)
    assert np.all(lo <= spec.bbox_min + 1e-6) and np.all(hi >= spec.bbox_max - 1e-6)
    # Carving leaves at most ~2 voxels more all round; the bottom face, never seen from the
    # upper hemisphere the views come from, keeps a few more.
    slack = hi - spec.bbox_max, spec.bbox_min - lo
    assert np.all(slack[0] <= 2.5 * model.voxel_size)
    assert np.all(slack[1][:2] <= 2.5 * model.voxel_size)
    assert slack[1][2] <= 8 * model.voxel_size


def test_rendered_masks_overlap_the_simulator_masks(trained):
    model, _, _ = trained
    sims, cams = rig_cameras(128)
    pose = standing(0.03, -0.02)
    with World(WorldConfig(settle_steps=0)) as world:
        world.reset([OBJECT], [pose], settle_steps=0)
        truth = [world.render(c, Light(shadow=False)).labels == 1 for c in sims]
    ours = render_views([model], pose[None], cams, RenderLight())
    sil = render_silhouettes([model], pose[None, None], cams)[0]
    for v in range(len(cams)):
        assert iou(ours.labels[v].numpy() == 1, truth[v]) >= 0.9
        assert iou(sil[v].numpy() == 1, truth[v]) >= 0.9


def test_moving_by_5cm_moves_the_mask_centroid_as_the_camera_projects(trained):
    model, _, _ = trained
    _, cams = rig_cameras(128)
    a, b = standing(0.0, 0.0), standing(0.05, 0.0)
    ra = render_views([model], a[None], cams).labels.numpy()
    rb = render_views([model], b[None], cams).labels.numpy()
    for v, cam in enumerate(cams):
        expected = project(cam, b[:3]) - project(cam, a[:3])
        ya, xa = np.nonzero(ra[v] == 1)
        yb, xb = np.nonzero(rb[v] == 1)
        moved = np.array([xb.mean() - xa.mean(), yb.mean() - ya.mean()])
        assert np.linalg.norm(expected) > 4  # 5 cm is several pixels in every camera
        assert np.linalg.norm(moved - expected) < 1.0 + 0.1 * np.linalg.norm(expected)


def test_shading_follows_a_light_it_was_not_trained_on(trained):
    model, _, cache = trained
    train_lights = load_views(next((cache / "views").glob(f"{OBJECT}_600x*"))).light
    new = np.array([-0.55, 0.7, 0.45])
    new /= np.linalg.norm(new)
    other = np.array([0.6, 0.5, 0.62])
    other /= np.linalg.norm(other)
    angles = np.degrees(np.arccos(np.clip(train_lights @ new, -1, 1)))
    assert angles.min() > 0.5, "the test light must be one the model never saw"
    sims, cams = rig_cameras(128)
    pose = standing()
    with World(WorldConfig(settle_steps=0)) as world:
        world.reset([OBJECT], [pose], settle_steps=0)
        truth = {tuple(d): world.render(sims[1], Light(direction=tuple(d), shadow=False))
                 for d in (new, other)}
    mask = truth[tuple(new)].labels == 1
    ours = {tuple(d): render_views([model], pose[None], cams[1:2],
                                   RenderLight(direction=tuple(d))).rgb[0].numpy()
            for d in (new, other)}
    shading_change = np.abs(ours[tuple(new)] - ours[tuple(other)])[mask].mean()
    assert shading_change > 0.02
    err_same = np.abs(ours[tuple(new)] - truth[tuple(new)].rgb / 255.0)[mask].mean()
    err_other = np.abs(ours[tuple(new)] - truth[tuple(other)].rgb / 255.0)[mask].mean()
    assert err_same < err_other


def test_compositing_puts_the_nearer_object_in_front(trained):
    model, _, _ = trained
    _, cams = rig_cameras(96)
    cam = cams[1]  # looks along +y from the front
    near, far = standing(0.0, -0.08, 0.0), standing(0.0, 0.08, 0.0)
    both = render_views([model, model], np.stack([near, far]), [cam])
    near_alone = render_views([model], near[None], [cam]).labels[0].numpy() == 1
    far_alone = render_views([model], far[None], [cam]).labels[0].numpy() == 1
    overlap = near_alone & far_alone
    assert overlap.sum() > 20
    assert np.all(both.labels[0].numpy()[overlap] == 1)  # the near one (label 1) hides it
    sil = render_silhouettes([model, model], np.stack([near, far])[None], [cam])[0, 0].numpy()
    assert (sil[overlap] == 1).mean() > 0.95


def test_batched_render_equals_one_by_one(trained):
    model, _, _ = trained
    _, cams = rig_cameras(64)
    poses = np.stack([standing(0.02 * i, -0.01 * i, 0.4 * i) for i in range(3)])[:, None]
    # A small pass size makes the batch go through in several passes, as big populations do.
    batch = render_views([model], poses, cams[:2],
                         settings=RenderSettings(max_rays_per_pass=9000))
    for b in range(3):
        one = render_views([model], poses[b], cams[:2])
        np.testing.assert_allclose(batch.rgb[b].numpy(), one.rgb.numpy(), atol=1e-5)
        np.testing.assert_array_equal(batch.labels[b].numpy(), one.labels.numpy())


def test_a_scene_of_different_objects_renders_each_as_it_renders_alone(shipped_models):
    """Where an object of a scene of three different ones shows alone, the scene's render is
    that object's own render (its colours, its label): no object is drawn with another's grids
    or networks, or under another's pose."""
    from osf_common.task import TASK_OBJECTS

    models = [shipped_models(n) for n in TASK_OBJECTS]
    poses = np.stack([standing(x, y, yaw, n)
                      for n, x, y, yaw in zip(TASK_OBJECTS, (-0.12, 0.0, 0.13), (0.02, -0.05, 0.03),
                                              (0.3, 1.2, -0.7), strict=True)])
    _, cams = rig_cameras(64)
    scene = render_views(models, poses, cams)
    alone = [render_views([m], p[None], cams) for m, p in zip(models, poses, strict=True)]
    for i, own in enumerate(alone):
        shows = own.alpha.numpy() > 0.01
        for j, other in enumerate(alone):
            if j != i:
                shows &= other.alpha.numpy() < 1e-4
        assert shows.sum() > 40
        np.testing.assert_allclose(scene.rgb.numpy()[shows], own.rgb.numpy()[shows], atol=1e-5)
        assert (scene.labels.numpy()[shows & (own.labels.numpy() == 1)] == i + 1).all()


def test_renders_cull_to_the_boxes_projections_without_losing_a_pixel(shipped_models):
    """render_views traces only pixels inside the projections of the objects' boxes: it must
    equal tracing every pixel's ray, for an object beside the camera (its box partly behind
    it: no projection bounds it) and, in another scene of the batch, one half out of the image
    and one in the middle."""
    from scipy.spatial.transform import Rotation

    from osf_common.task import TASK_OBJECTS
    from osf_perception.kiloosf.rays import camera_rays
    from osf_perception.kiloosf.renderer import render_rays

    models = [shipped_models(n) for n in TASK_OBJECTS]
    _, cams = rig_cameras(64)
    cam = cams[0]
    cam_pose = np.asarray(cam.table_from_camera)
    to_table = Rotation.from_quat(cam_pose[3:]).as_matrix()
    edge_ray = to_table @ np.array([(63.5 - cam.intrinsics.k[0, 2]) / cam.intrinsics.k[0, 0],
                                    0.0, 1.0])
    beside = [*(cam_pose[:3] + to_table @ [0.0, 0.12, 0.06]), 0.0, 0.0, 0.0, 1.0]
    at_edge = [*(cam_pose[:3] + 0.45 * edge_ray / np.linalg.norm(edge_ray)), 0.0, 0.0, 0.0, 1.0]
    middle = standing(0.02, -0.03, 0.0, TASK_OBJECTS[2])
    away = [[5.0 + i, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0] for i in range(3)]
    poses = np.array([[beside, away[1], away[2]], [away[0], at_edge, middle]])
    culled = render_views(models, poses, [cam])
    origins, dirs = camera_rays(cam.intrinsics.k, cam.table_from_camera, 64, 64)
    with torch.no_grad():
        rgb, _, labels, _ = render_rays(models, poses, origins.repeat(2, 1), dirs.repeat(2, 1),
                                        torch.arange(2).repeat_interleave(64 * 64),
                                        RenderLight())
    np.testing.assert_array_equal(culled.labels.numpy().reshape(-1), labels.numpy())
    np.testing.assert_allclose(culled.rgb.numpy().reshape(-1, 3), rgb.numpy(), atol=1e-6)
    drawn = labels.numpy().reshape(2, 64, 64)
    assert (drawn[0] == 1).sum() > 20
    assert (drawn[1, :, -1] == 2).any() and (drawn[1, :, :48] == 2).sum() == 0
    assert (drawn[1] == 3).sum() > 20


def test_a_render_samples_each_model_as_its_training_fitted_it(shipped_models, tmp_path):
    """The sample window is the model's own (saved in its file): rays rendered through the
    scene renderer composite as the training's window render of the same rays does, for a
    model whose window is not the default one; its file keeps the window, files without one
    load with the window they were fitted with, and a scene of models sampled differently is
    refused with their names."""
    import copy

    from osf_perception.kiloosf.model import KiloOSFConfig
    from osf_perception.kiloosf.rays import camera_rays, first_hit
    from osf_perception.kiloosf.renderer import render_rays
    from osf_perception.kiloosf.training import _window_render

    shipped = shipped_models(OBJECT)
    assert (shipped.config.window_before, shipped.config.window_after,
            shipped.config.samples) == (1.0, 4.0, 12)       # files of before the field
    model = copy.deepcopy(shipped)
    model.config = dataclasses.replace(model.config, window_before=2.0, window_after=6.0,
                                       samples=10)
    _, cams = rig_cameras(96)
    origins, dirs = camera_rays(cams[0].intrinsics.k, cams[0].table_from_camera, 96, 96)
    light = (0.3, -0.4, 0.85)
    pose = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0])   # object frame = table frame
    t_hit = first_hit(model, origins, dirs)
    idx = torch.nonzero(torch.isfinite(t_hit)).squeeze(1)
    assert idx.numel() > 100
    rays = {"o": origins, "d": dirs, "t_hit": t_hit, "light": torch.tensor(light).expand(
        origins.shape[0], 3)}
    background = torch.ones(3)
    with torch.no_grad():
        fitted_rgb, fitted_alpha, _, _ = _window_render(model, rays, idx, background)
        rgb, alpha, _, _ = render_rays([model], pose[None], origins.index_select(0, idx),
                                       dirs.index_select(0, idx),
                                       torch.zeros(idx.numel(), dtype=torch.long),
                                       RenderLight(direction=light))
    # Early termination and the colour threshold leave about 1 % of a ray's weight out.
    np.testing.assert_allclose(alpha.numpy(), fitted_alpha.numpy(), atol=0.015)
    np.testing.assert_allclose(rgb.numpy(), fitted_rgb.numpy(), atol=0.015)
    model.save(tmp_path / "windowed.kiloosf.pt")
    loaded = KiloOSF.load(tmp_path / "windowed.kiloosf.pt")
    assert (loaded.config.window_before, loaded.config.window_after,
            loaded.config.samples) == (2.0, 6.0, 10)
    with pytest.raises(ValueError, match=f"10, 12.*{OBJECT}"):
        render_views([model, shipped], np.stack([standing(), standing(0.1)]), cams[:1])
    with pytest.raises(ValueError, match="samples >= 1"):
        KiloOSFConfig(samples=0)


def test_views_traced_once_shade_as_rendered_under_each_light(trained):
    """The light search traces its held poses once and shades every candidate light: each
    shading must be the render under that light (a spotlight, shadows, several chunks)."""
    model, _, _ = trained
    _, cams = rig_cameras(64)
    poses = np.stack([standing(-0.04, 0.0, 0.2), standing(0.05, 0.02, 1.1)])
    settings = RenderSettings(shadows=True, chunk=700)
    trace = trace_views([model, model], poses, cams[:2], settings)
    for light in (RenderLight(direction=(0.6, 0.1, 0.5)),
                  RenderLight(position=(0.2, -0.4, 0.9), look_at=(0.0, 0.0, 0.0), intensity=1.3),
                  RenderLight(direction=(-0.3, 0.4, 0.8))):
        shaded, rendered = trace.shade(light), render_views([model, model], poses, cams[:2],
                                                             light, settings)
        for field in ("rgb", "alpha", "labels", "depth"):
            np.testing.assert_array_equal(getattr(shaded, field).numpy(),
                                          getattr(rendered, field).numpy())
    assert not np.array_equal(trace.shade(RenderLight(direction=(1, 0, 0.1))).rgb.numpy(),
                              shaded.rgb.numpy())


def test_model_file_round_trip_and_clear_errors(trained, briefly_trained_models, tmp_path):
    model, _, cache = trained
    path = model_path(cache, OBJECT, briefly_trained_models.preset)
    loaded = KiloOSF.load(path, OBJECT)
    _, cams = rig_cameras(48)
    pose = standing()[None]
    np.testing.assert_allclose(render_views([loaded], pose, cams[:1]).rgb.numpy(),
                               render_views([model], pose, cams[:1]).rgb.numpy(), atol=2e-3)
    np.testing.assert_allclose(loaded.bbox[0], model.bbox[0])
    assert path.stat().st_size / 2**20 <= 20
    corrupt = tmp_path / "corrupt.kiloosf.pt"
    corrupt.write_bytes(path.read_bytes()[: path.stat().st_size // 3])
    with pytest.raises(ModelFileError, match="corrupt"):
        KiloOSF.load(corrupt)
    garbage = tmp_path / "garbage.kiloosf.pt"
    garbage.write_bytes(b"not a model at all")
    with pytest.raises(ModelFileError, match="corrupt"):
        KiloOSF.load(garbage)
    with pytest.raises(ModelFileError, match="not '003_cracker_box'"):
        KiloOSF.load(path, "003_cracker_box")
    with pytest.raises(ModelFileError, match="does not exist"):
        KiloOSF.load(tmp_path / "missing.kiloosf.pt")
    doc = torch.load(path, weights_only=True)
    doc["version"] = 99
    torch.save(doc, tmp_path / "future.kiloosf.pt")
    with pytest.raises(ModelFileError, match="version 99"):
        KiloOSF.load(tmp_path / "future.kiloosf.pt")
    doc["version"] = 1
    doc["weights"].pop(next(iter(doc["weights"])))
    torch.save(doc, tmp_path / "partial.kiloosf.pt")
    with pytest.raises(ModelFileError, match="weights missing"):
        KiloOSF.load(tmp_path / "partial.kiloosf.pt")


def test_grouped_tiny_mlps_equal_separate_networks():
    torch.manual_seed(0)
    layer = GroupedLinear(5, 7, 3)
    owner = torch.tensor([4, 0, 0, 2, 4, 4, 1, 0, 2, 4, 4, 4])
    x = torch.randn(len(owner), 7)
    blocks = Blocks(owner, 5, block=2)
    out = blocks.unpack(layer(blocks.pack(x), blocks))
    expected = torch.stack([x[i] @ layer.weight[o] + layer.bias[o, 0]
                            for i, o in enumerate(owner)])
    torch.testing.assert_close(out, expected)


def test_training_resumes_from_its_checkpoint(trained, tmp_path):
    model, _, cache = trained
    tiny = dataclasses.replace(PRESETS["quick"], iterations=6, batch_rays=64, checkpoint_every=3)
    views = load_views(next((cache / "views").glob(f"{OBJECT}_600x*")))
    rays = training_rays(model, views, 50, seed=0, progress=False)
    fresh = KiloOSF(OBJECT, model.grid_min, model.grid_max, model.occupancy, model.config)
    ckpt = tmp_path / "run.checkpoint.pt"
    fit(fresh, rays, dataclasses.replace(tiny, iterations=3), views.background, ckpt,
        progress=False)
    state = torch.load(ckpt, weights_only=True)
    assert state["iteration"] == 3
    # The same run asked for 6 iterations resumes at 3 and ends at 6.
    resumed = KiloOSF(OBJECT, model.grid_min, model.grid_max, model.occupancy, model.config)
    info = fit(resumed, rays, tiny, views.background, ckpt, progress=False)
    assert torch.load(ckpt, weights_only=True)["iteration"] == 6
    assert info["history"][-1][0] == 5
    assert isinstance(tiny, TrainPreset) and not math.isnan(info["history"][-1][1])


def test_silhouette_bands_are_three_pixels_each_side_of_the_edge():
    mask = np.zeros((40, 40), np.uint8)
    mask[10:30, 10:30] = 1
    inside, outside = silhouette_bands(mask)
    assert inside.sum() == 20**2 - 14**2 and (mask[inside] == 1).all()
    assert outside.sum() == 26**2 - 20**2 and (mask[outside] == 0).all()


def test_edge_rays_are_object_rays_drawn_from_inside_the_silhouette(trained):
    from osf_perception.kiloosf.rays import pose_rt

    model, _, cache = trained
    views = load_views(next((cache / "views").glob(f"{OBJECT}_600x*")))
    for v in range(3):
        one = dataclasses.replace(views, **{f: getattr(views, f)[v:v + 1] for f in (
            "rgb", "mask", "depth", "k", "poses", "light")})
        plain = training_rays(model, one, 50, seed=v, progress=False)
        more = training_rays(model, one, 50, seed=v, progress=False, edge_rays_per_view=30)
        n = plain["o"].shape[0]
        for key in plain:  # the draws of the recipe without the band come first, unchanged
            torch.testing.assert_close(more[key][:n], plain[key][:n])
        extra = {k: x[n:] for k, x in more.items()}
        assert extra["o"].shape[0] == 30 and (extra["mask"] == 1).all()
        # Each extra ray's pixel lies in the inner band: project a point of it into the view.
        rot, trans = pose_rt(one.poses[0])
        cam = (extra["o"] + extra["d"] * extra["t_depth"][:, None] - trans) @ rot
        uv = (cam / cam[:, 2:]) @ torch.as_tensor(one.k[0], dtype=torch.float32).T
        u, w = uv[:, 0].round().long().numpy(), uv[:, 1].round().long().numpy()
        assert silhouette_bands(one.mask[0])[0][w, u].all()


def test_shadow_rays_darken_what_another_object_hides_from_the_light(trained):
    model, _, _ = trained
    _, cams = rig_cameras(96)
    front, back = standing(0.0, -0.06, 0.0), standing(0.0, 0.06, 0.0)
    light = RenderLight(direction=(0.0, -1.0, 0.25))  # low, from the front: front shades back
    poses = np.stack([front, back])
    plain = render_views([model, model], poses, cams[1:2], light,
                         RenderSettings(shadows=False))
    shaded = render_views([model, model], poses, cams[1:2], light,
                          RenderSettings(shadows=True))
    labels = plain.labels[0].numpy()
    back_px, front_px = labels == 2, labels == 1
    assert back_px.sum() > 20 and front_px.sum() > 20
    ratio = shaded.rgb[0].numpy()[back_px].mean() / plain.rgb[0].numpy()[back_px].mean()
    assert ratio < 0.9
    # The front object is lit as before (edge pixels also see a little of the shaded back).
    np.testing.assert_allclose(shaded.rgb[0].numpy()[front_px], plain.rgb[0].numpy()[front_px],
                               atol=0.01)


def test_silhouettes_of_a_finer_occupancy_merge_it_to_the_shell_voxels(shipped_models):
    """Silhouettes project a shell of 4 voxels a cell edge (the full preset's 8 are under a
    pixel and cost 6x the points): a model whose occupancy is the shipped one's voxels cut in
    eight has the shipped one's silhouettes, and a merged voxel is opaque where most of its
    eight are."""
    model = shipped_models(OBJECT)

    def cut(grid):
        return grid.repeat_interleave(2, 0).repeat_interleave(2, 1).repeat_interleave(2, 2)

    fine = KiloOSF(model.name, model.grid_min, model.grid_max, cut(model.occupancy),
                   dataclasses.replace(model.config, occupancy_per_cell=8))
    fine.dense_occupancy = cut(model.dense_occupancy)
    _, cams = rig_cameras(96)
    rng = np.random.default_rng(3)
    poses = np.stack([standing(*rng.uniform(-0.1, 0.1, 2), rng.uniform(0, 6.3))
                      for _ in range(6)])[:, None]
    np.testing.assert_array_equal(render_silhouettes([fine], poses, cams).numpy(),
                                  render_silhouettes([model], poses, cams).numpy())
    coarse, size = model.surface_voxels()
    merged, merged_size = fine.surface_voxels(4)
    assert merged_size == pytest.approx(size)
    np.testing.assert_allclose(merged.numpy(), coarse.numpy(), atol=1e-6)
    assert fine.surface_voxels()[0].shape[0] > 3 * coarse.shape[0]
    i, j, k = (int(a) for a in torch.nonzero(model.dense_occupancy)[0])   # a shell voxel
    centre = model.grid_min + (torch.tensor([i, j, k]) + 0.5) * size
    for left, opaque in ((5, True), (4, False)):       # of its eight fine voxels
        dense = cut(model.dense_occupancy)
        dense[2 * i:2 * i + 2, 2 * j:2 * j + 2, 2 * k:2 * k + 2] = (
            torch.arange(8) < left).reshape(2, 2, 2)
        fine.dense_occupancy = dense
        shell = fine.surface_voxels(4)[0]
        assert bool(((shell - centre).abs().amax(1) < 1e-6).any()) is opaque


def test_first_hit_finds_where_each_ray_enters_the_occupancy():
    """Coarse-to-fine marching against a dense reference march, on a shape with a hole, a
    thin plate and a small cube: every hit is occupied and within half a voxel of the entry,
    no ray that runs a voxel through the shape is missed, and no ray that misses it hits."""
    from osf_perception.kiloosf.rays import first_hit

    occ = torch.zeros(64, 32, 16, dtype=torch.bool)
    occ[4:28, 4:28, 2:14] = True
    occ[12:20, 12:20, :] = False          # a hole through the block
    occ[36:60, 2:30, 7] = True            # a plate one voxel thick
    occ[50:53, 10:13, 1:4] = True         # a cube of 3 voxels
    model = KiloOSF("shape", (0.0, 0.0, 0.0), (0.16, 0.08, 0.04), occ)
    voxel = model.voxel_size
    gen = torch.Generator().manual_seed(3)
    n = 2000
    target = torch.rand(n, 3, generator=gen) * torch.tensor([0.16, 0.08, 0.04])
    origins = target + 0.3 * torch.nn.functional.normalize(torch.randn(n, 3, generator=gen), dim=1)
    dirs = torch.nn.functional.normalize(target - origins, dim=1)
    fast = first_hit(model, origins, dirs)

    steps = torch.arange(0.1, 0.5, voxel / 20)
    inside = model.occupied((origins[:, None] + dirs[:, None] * steps[:, None]).reshape(-1, 3))
    inside = inside.reshape(n, -1)
    entered = inside.any(1)
    t_ref = torch.where(entered, steps[inside.to(torch.uint8).argmax(1)],
                        torch.full((n,), float("inf")))
    # Rays that stay inside for at least a voxel after entering: these must not be missed.
    first = inside.to(torch.uint8).argmax(1)
    ahead = (first[:, None] + torch.arange(20)).clamp(max=inside.shape[1] - 1)
    run = inside.gather(1, ahead).all(1) & entered

    hit = torch.isfinite(fast)
    assert int(run.sum()) > 500 and int((~entered).sum()) > 150
    assert not hit[~entered].any()
    assert hit[run].all()
    assert model.occupied(origins[hit] + dirs[hit] * fast[hit, None]).all()
    assert (fast[hit] >= t_ref[hit] - voxel / 20).all()
    assert (fast[run] <= t_ref[run] + voxel / 2 + 1e-6).all()


def test_grid_lookups_equal_indexing_with_an_inside_test():
    """Occupancy, coarse cells and network owners read through the bordered grids agree with
    plain floor indexing and a per-axis inside test, at points inside, outside and on no grid."""
    import torch.nn.functional as F

    gen = torch.Generator().manual_seed(5)
    occ = torch.rand(64, 32, 16, generator=gen) > 0.6
    model = KiloOSF("noise", (0.0, 0.0, 0.0), (0.16, 0.08, 0.04), occ)
    points = torch.rand(20000, 3, generator=gen) * torch.tensor([0.2, 0.12, 0.08]) - 0.02
    points[:5] = float("nan")

    def reference(grid, size, border):
        ijk = torch.floor((points - model.grid_min) / size).nan_to_num(-1).long()
        dims = torch.tensor(grid.shape)
        inside = ((ijk >= 0) & (ijk < dims)).all(-1)
        ijk = torch.minimum(ijk.clamp(min=0), dims - 1)
        value = grid[ijk[:, 0], ijk[:, 1], ijk[:, 2]]
        return torch.where(inside, value, torch.full_like(value, border))

    grown = F.max_pool3d(F.max_pool3d(occ.float()[None, None], 4, stride=4), 3, stride=1,
                         padding=1)[0, 0] > 0
    assert torch.equal(model.occupied(points), reference(occ, model.voxel_size, False))
    assert torch.equal(model.occupied(points, coarse=True),
                       reference(grown, model.cell_size, False))
    assert torch.equal(model.owners(points), reference(model.cell_net, model.cell_size, -1))
    assert model.occupied(points).any() and not model.occupied(points[:5]).any()


def _two_models():
    """Two blocks with ragged surfaces in boxes of their own, untrained but different networks."""
    gen = torch.Generator().manual_seed(11)
    torch.manual_seed(11)
    occ_a = torch.rand(64, 32, 16, generator=gen) > 0.5
    occ_a[6:58, 6:26, 3:13] = True
    occ_b = torch.rand(32, 32, 64, generator=gen) > 0.5
    occ_b[5:27, 5:27, 5:59] = True
    a = KiloOSF("a", (0.0, 0.0, 0.0), (0.16, 0.08, 0.04), occ_a)
    b = KiloOSF("b", (-0.03, -0.05, 0.0), (0.03, 0.01, 0.12), occ_b)
    for model in (a, b):
        with torch.no_grad():
            for p in model.parameters():
                p.add_(0.3 * torch.randn(p.shape, generator=gen))
    return a, b


def test_a_scene_stack_reads_each_objects_own_grids_and_networks():
    """The stacked scene (one call per step for every object) gives each point its own
    object's occupancy, cells and networks, the same as that model alone; and a stack follows a
    model whose weights change in place."""
    from osf_perception.kiloosf.model import EMPTY, SOLID
    from osf_perception.kiloosf.scene import scene_models

    a, b = _two_models()
    stack = scene_models([a, b])
    gen = torch.Generator().manual_seed(12)
    obj = torch.arange(40) % 2
    lo, hi = stack.grid_min.index_select(0, obj), stack.grid_max.index_select(0, obj)
    points = lo[:, None] - 0.01 + torch.rand(40, 25, 3, generator=gen) * (hi - lo + 0.02)[:, None]
    points[0, :3] = float("nan")
    own = [points[obj == i].reshape(-1, 3) for i in (0, 1)]
    for kind in ("fine", "coarse", "owners"):
        got = getattr(stack, kind)(points, obj)
        for i, model in enumerate((a, b)):
            expected = model.lookup(kind)(own[i])
            if kind == "owners":
                expected = torch.where(expected >= 0, expected + i * a.networks, expected)
            assert torch.equal(got[obj == i].reshape(-1), expected), (kind, i)
    density, feature, owner = stack.geometry(points, obj)
    rows = obj.repeat_interleave(points.shape[1])
    dirs = torch.nn.functional.normalize(torch.randn(rows.shape[0], 3, generator=gen), dim=1)
    light = torch.nn.functional.normalize(torch.randn(rows.shape[0], 3, generator=gen), dim=1)
    rgb = stack.scattering_encoded(feature, owner, a.encode_directions(dirs, light))
    for i, model in enumerate((a, b)):
        d_own, rgb_own = model(own[i], dirs[rows == i], light[rows == i])
        torch.testing.assert_close(density[rows == i], d_own)
        torch.testing.assert_close(rgb[rows == i], rgb_own)
        assert ((owner[rows == i] >= 0).sum() > 100 and (owner[rows == i] == SOLID).any()
                and (owner[rows == i] == EMPTY).any())
    with torch.no_grad():
        b.colour_out.weight.zero_()                        # b turns black
        b.colour_out.bias.fill_(-20.0)
    rgb = scene_models([a, b]).scattering_encoded(feature, owner,
                                                  a.encode_directions(dirs, light))
    networked = owner >= 0
    assert (rgb[(rows == 1) & networked] < 1e-6).all()
    assert (rgb[(rows == 0) & networked] > 1e-3).any()


def test_model_files_keep_each_frequencys_sines_and_cosines_together(tmp_path):
    """Model files hold the first layer's rows in the order [x, sin_k, cos_k for each k] (every
    file trained before the encoding was reordered): applied to that encoding, a file's weights
    give the loaded model's density, which is the saved model's."""
    from osf_perception.kiloosf.model import SOLID

    model, _ = _two_models()
    model.save(tmp_path / "a.kiloosf.pt")
    doc = torch.load(tmp_path / "a.kiloosf.pt", weights_only=False)
    w = {k: v.float() for k, v in doc["weights"].items()}
    loaded = KiloOSF.load(tmp_path / "a.kiloosf.pt")
    gen = torch.Generator().manual_seed(13)
    points = torch.rand(4000, 3, generator=gen) * torch.tensor([0.16, 0.08, 0.04])
    net = loaded.owners(points)
    keep = net >= 0
    x = (points[keep] - (loaded.grid_min + loaded.grid_max) / 2) / loaded._half_extent
    angles = x[:, None, :] * (2.0 ** torch.arange(10.0) * math.pi)[:, None]      # (N, 10, 3)
    enc = torch.cat([x, torch.cat([angles.sin(), angles.cos()], -1).flatten(1)], -1)
    n = net[keep]

    def layer(h, name):
        return torch.einsum("ni,nio->no", h, w[f"{name}.weight"][n]) + w[f"{name}.bias"][n, 0]

    h = torch.relu(layer(torch.relu(layer(enc, "layer1")), "layer2"))
    expected = torch.nn.functional.softplus(layer(h, "density_feature")[:, 0] - 1.0) \
        / loaded.voxel_size
    density = loaded(points)[0]
    torch.testing.assert_close(density[keep], expected, rtol=1e-4, atol=1e-3)
    torch.testing.assert_close(density, model(points)[0], rtol=1e-2, atol=1e-2)  # half on disk
    assert keep.sum() > 500 and (net == SOLID).any()
