"""Training-data generators: the appendix's recipes, resumable shards, clear errors."""

import numpy as np
import pytest

from osf_common.shards import DatasetError, read_dataset, shard_path
from osf_interfaces.arrays import pose_to_matrix
from osf_sim_bridge.catalogue import object_spec
from osf_sim_bridge.datagen import (
    PushDataConfig,
    ViewDataConfig,
    generate_object_views,
    generate_push_data,
    object_views_main,
    push_data_main,
)
from osf_sim_bridge.scenes import PushRecipe, aimed_push
from osf_sim_bridge.world import WorldConfig

NAMES = ("003_cracker_box", "004_sugar_box", "006_mustard_bottle", "010_potted_meat_can")


def small_push_config(**kw):
    return PushDataConfig(**{"trajectories": 5, "steps": 4, "object_names": NAMES,
                             "shard_size": 2, "world": WorldConfig(settle_steps=300), **kw})


def test_push_trajectories_follow_the_recipe(tmp_path):
    cfg = small_push_config()
    assert generate_push_data(tmp_path, cfg, progress=False) == 3
    manifest, shards = read_dataset(tmp_path, "push_trajectories")
    assert manifest["settings"]["steps"] == 4
    data = {k: np.concatenate([s[k] for s in shards]) for k in shards[0]}
    assert data["object_poses"].shape == (5, 5, 3, 7)
    assert data["pusher"].shape == (5, 5, 3) and data["actions"].shape == (5, 4, 2)
    assert np.all(np.abs(data["actions"]) <= 0.3)
    assert all(len(set(row)) == 3 and set(row) <= set(NAMES) for row in data["object_names"])
    # Scenes start inside the appendix's square, settled on the table.
    assert np.all(np.abs(data["object_poses"][:, 0, :, :2]) < 0.16)
    # The pusher moves by the integrated actions.
    moved = data["pusher"][:, 1:, :2] - data["pusher"][:, :-1, :2]
    np.testing.assert_allclose(moved, data["actions"] * cfg.world.action_duration, atol=1.5e-3)
    for row, lo, hi in zip(data["object_names"], data["bbox_min"], data["bbox_max"], strict=True):
        for name, a, b in zip(row, lo, hi, strict=True):
            np.testing.assert_allclose(b - a, object_spec(str(name)).dimensions)


def test_push_generation_resumes_to_the_same_dataset(tmp_path):
    cfg = small_push_config()
    generate_push_data(tmp_path / "a", cfg, progress=False)
    full = [np.load(shard_path(tmp_path / "a", i))["object_poses"] for i in range(3)]
    # Interrupted run: shard 1 missing, shard 2 truncated.
    generate_push_data(tmp_path / "b", cfg, progress=False)
    shard_path(tmp_path / "b", 1).unlink()
    data = shard_path(tmp_path / "b", 2).read_bytes()
    shard_path(tmp_path / "b", 2).write_bytes(data[: len(data) // 2])
    kept = shard_path(tmp_path / "b", 0).stat().st_mtime_ns
    assert generate_push_data(tmp_path / "b", cfg, progress=False) == 2
    assert shard_path(tmp_path / "b", 0).stat().st_mtime_ns == kept
    for i in range(3):
        np.testing.assert_array_equal(np.load(shard_path(tmp_path / "b", i))["object_poses"],
                                      full[i])
    assert generate_push_data(tmp_path / "b", cfg, progress=False) == 0


def test_other_settings_do_not_mix_into_a_dataset(tmp_path):
    generate_push_data(tmp_path, small_push_config(), progress=False)
    with pytest.raises(DatasetError, match="other settings .*seed"):
        generate_push_data(tmp_path, small_push_config(seed=1), progress=False)
    assert generate_push_data(tmp_path, small_push_config(seed=1), overwrite=True,
                              progress=False) == 3


def test_aimed_pushes_head_for_a_point_of_an_object_box():
    rng = np.random.default_rng(0)
    recipe = PushRecipe("aimed", margin=0.02)
    # One box 6 x 4 cm at (0.1, 0), turned 90 degrees: 4 cm along x, 6 cm along y.
    poses = np.array([[0.1, 0.0, 0.05, 0.0, 0.0, np.sin(np.pi / 4), np.cos(np.pi / 4)]])
    lo, hi = np.array([[-0.03, -0.02, -0.05]]), np.array([[0.03, 0.02, 0.05]])
    pusher = np.array([-0.1, 0.0, 0.002])
    v = np.array([aimed_push(rng, pusher, poses, lo, hi, recipe) for _ in range(300)])
    speed = np.linalg.norm(v, axis=1)
    assert np.all((speed >= 0.03 - 1e-9) & (speed <= 0.3 + 1e-9))
    # Where each line from the pusher crosses the box's centre line x = 0.1: aim points lie at
    # x >= 0.06 and |y| <= 0.05, 0.16 m or more from the pusher.
    y = pusher[1] + v[:, 1] / v[:, 0] * (0.1 - pusher[0])
    assert np.all(v[:, 0] > 0) and np.abs(y).max() <= 0.05 * 0.2 / 0.16 + 1e-9
    assert np.abs(y).max() > 0.03          # grazes beside the box too, not only centre pushes
    # Nothing within reach: the appendix's uniform pushes.
    away = poses.copy()
    away[0, :2] = [0.35, 0.0]
    v = np.array([aimed_push(rng, pusher, away, lo, hi, recipe) for _ in range(300)])
    assert np.all(np.abs(v) <= 0.3) and (v[:, 0] < 0).mean() > 0.3
    with pytest.raises(ValueError, match="kind"):
        PushRecipe("toward")
    with pytest.raises(ValueError, match="aimed_share"):
        PushRecipe("aimed", aimed_share=1.5)


def test_the_aimed_recipe_moves_objects_more_often_than_the_appendix(tmp_path):
    moved = {}
    for kind in ("random", "aimed"):
        cfg = small_push_config(trajectories=6, steps=12, shard_size=6, pushes=PushRecipe(kind))
        generate_push_data(tmp_path / kind, cfg, progress=False)
        manifest, shards = read_dataset(tmp_path / kind, "push_trajectories")
        xy = shards[0]["object_poses"][..., :2]
        moved[kind] = (np.linalg.norm(np.diff(xy, axis=1), axis=-1) > 1e-3).mean()
        assert np.all(np.abs(shards[0]["actions"]) <= 0.3)
        # The appendix's datasets keep the settings they were made with before recipes existed.
        assert ("pushes" in manifest["settings"]) == (kind == "aimed")
    assert moved["aimed"] > max(0.08, 4 * moved["random"])
    with pytest.raises(DatasetError, match="other settings .*pushes"):
        generate_push_data(tmp_path / "random", small_push_config(
            trajectories=6, steps=12, shard_size=6, pushes=PushRecipe("aimed")), progress=False)


def test_object_views_follow_the_recipe(tmp_path):
    cfg = ViewDataConfig("006_mustard_bottle", views=12, width=48, height=48, shard_size=5)
    assert generate_object_views(tmp_path, cfg, progress=False) == 3
    manifest, shards = read_dataset(tmp_path, "object_views")
    np.testing.assert_allclose(manifest["settings"]["dimensions"], [0.05, 0.085, 0.175])
    data = {k: np.concatenate([s[k] for s in shards]) for k in shards[0]}
    assert data["rgb"].shape == (12, 48, 48, 3) and data["mask"].shape == (12, 48, 48)
    eye = data["object_from_camera"][:, :3]
    dist = np.linalg.norm(eye, axis=1)
    assert np.all((dist >= 0.25) & (dist <= 0.4))
    assert np.all(eye[:, 2] >= 0)  # pitch in [-pi/2, 0]: from above
    light = data["light_direction"]
    np.testing.assert_allclose(np.linalg.norm(light, axis=1), 1.0)
    assert np.all(light[:, 2] > 0.1)
    spec = object_spec("006_mustard_bottle")
    for view in range(12):
        k, cam = data["intrinsics"][view], pose_to_matrix(data["object_from_camera"][view])
        # The optical axis goes through the bbox centre (the origin), roll 0: image up is +z.
        np.testing.assert_allclose(cam[:3, 2], -eye[view] / dist[view], atol=1e-9)
        assert cam[2, 0] == pytest.approx(0.0, abs=1e-9)
        v, u = np.nonzero(data["mask"][view])
        assert len(u) > 20
        z = data["depth"][view][v, u].astype(float)
        pts = (cam @ np.stack([(u - k[0, 2]) / k[0, 0] * z, (v - k[1, 2]) / k[1, 1] * z, z,
                               np.ones_like(z)]))[:3]
        assert np.all(np.abs(pts) <= spec.bbox_max[:, None] + 0.006)
        assert np.all(data["depth"][view][data["mask"][view] == 0] == 0)


def test_console_scripts_report_bad_input(tmp_path, capsys):
    assert object_views_main(["--object", "999_nothing", "--out", str(tmp_path / "v")]) == 2
    assert "unknown object '999_nothing'" in capsys.readouterr().err
    assert push_data_main(["--objects", "003_cracker_box", "--out", str(tmp_path / "p")]) == 2
    assert "objects_per_scene" in capsys.readouterr().err
