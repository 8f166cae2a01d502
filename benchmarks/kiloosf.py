"""KiloOSF quality and speed on 3 catalogue objects with the `full` preset.

Trains (or reuses, unless --retrain) the full-preset model of each object, then measures held-out
PSNR (128x128, novel views and lights), training time, model size, the compositional RGB render
of the 3-object scene at 128x128 against PyBullet's TinyRenderer rendering the same scene with the
same camera in the same run, and the batched silhouette throughput (500 candidates x 3 cameras).
Usage: source tools/env.sh && python benchmarks/kiloosf.py [--preset full] [--retrain]
"""

from __future__ import annotations

import argparse
import statistics
import sys
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from osf_common.cache import default_cache_dir
from osf_common.task import TASK_OBJECTS
from osf_interfaces.arrays import CameraArrays
from osf_interfaces.calibration_file import load_calibration
from osf_perception.kiloosf.model import KiloOSF, ModelFileError, model_path
from osf_perception.kiloosf.renderer import RenderLight, RenderSettings, render_views
from osf_perception.kiloosf.silhouette import render_silhouettes
from osf_perception.kiloosf.training import PRESETS, train_object
from osf_sim_bridge.camera import Light, SimCamera
from osf_sim_bridge.catalogue import object_spec
from osf_sim_bridge.scenes import sample_scene
from osf_sim_bridge.world import World

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import alternating_times, median_time, write_results  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
OBJECTS = list(TASK_OBJECTS)


def iou(a: np.ndarray, b: np.ndarray) -> float:
    union = np.logical_or(a, b).sum()
    return float(np.logical_and(a, b).sum() / union) if union else 1.0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--preset", default="full", choices=sorted(PRESETS))
    parser.add_argument("--retrain", action="store_true")
    parser.add_argument("--repeats", type=int, default=10)
    parser.add_argument("--candidates", type=int, default=500)
    args = parser.parse_args()
    cache = default_cache_dir()
    preset = PRESETS[args.preset]

    models, reports = [], []
    for name in OBJECTS:
        path = model_path(cache, name, preset.name)
        model = None
        if not args.retrain:
            try:
                model = KiloOSF.load(path, name)
            except ModelFileError:
                model = None
        if model is None:
            model, _ = train_object(name, preset, cache)
            model = KiloOSF.load(path, name)
        models.append(model)
        reports.append(model.report)

    rig = load_calibration(REPO / "calib" / "sim_default.yaml")
    sim_cams = [SimCamera.from_calibration(c).scaled(128, 128) for c in rig]
    cams = [CameraArrays(c.name, c.intrinsics, c.table_from_camera) for c in sim_cams]
    world = World()
    layout = sample_scene(np.random.default_rng(7), [object_spec(n) for n in OBJECTS])
    world.reset(OBJECTS, layout.poses, None)
    poses = world.object_poses()
    light_dir = (0.3, -0.4, 0.85)
    sim_light = Light(direction=light_dir, shadow=False)
    settings = RenderSettings()
    light = RenderLight(direction=light_dir)

    fig = {}
    bar = tqdm(total=4, desc="kiloosf benchmark")
    times = alternating_times({
        "ours": lambda: render_views(models, poses, cams[1:2], light, settings),
        "pybullet": lambda: world.render(sim_cams[1], sim_light)}, args.repeats)
    fig["render_ms_3obj_128"] = 1e3 * statistics.median(times["ours"])
    fig["pybullet_render_ms_3obj_128"] = 1e3 * statistics.median(times["pybullet"])
    fig["render_ratio_vs_pybullet"] = (fig["render_ms_3obj_128"]
                                       / fig["pybullet_render_ms_3obj_128"])
    fig["render_ratio_vs_pybullet_paired_median"] = statistics.median(
        a / b for a, b in zip(times["ours"], times["pybullet"], strict=True))
    bar.update()
    # Faithfulness of the compositional render against the simulator's labels, every camera.
    ious_rgb, ious_sil = [], []
    ours = render_views(models, poses, cams, light, settings)
    sil = render_silhouettes(models, poses[None], cams)[0]
    for v, cam in enumerate(sim_cams):
        truth = world.render(cam, sim_light).labels
        for k in range(1, len(OBJECTS) + 1):
            ious_rgb.append(iou(ours.labels[v].numpy() == k, truth == k))
            ious_sil.append(iou(sil[v].numpy() == k, truth == k))
    fig["mask_iou_render_vs_sim_mean"] = float(np.mean(ious_rgb))
    fig["mask_iou_silhouette_vs_sim_mean"] = float(np.mean(ious_sil))
    bar.update()

    rng = np.random.default_rng(0)
    candidates = np.repeat(poses[None], args.candidates, axis=0)
    candidates[..., :3] += rng.normal(0, 0.01, size=candidates[..., :3].shape)
    t_sil = median_time(lambda: render_silhouettes(models, candidates, cams), 3)
    fig["silhouettes_per_s"] = args.candidates * len(cams) / t_sil
    fig["silhouette_batch_seconds_500x3"] = t_sil
    bar.update()

    fig["psnr_heldout_db"] = float(np.mean([r["psnr_db"] for r in reports]))
    fig["psnr_heldout_object_pixels_db"] = float(np.mean(
        [r["psnr_object_pixels_db"] for r in reports]))
    fig["train_minutes_per_object"] = float(np.mean([r["seconds_total"] for r in reports]) / 60)
    files = {n: model_path(cache, n, preset.name).stat() for n in OBJECTS}
    fig["model_mb_per_object"] = float(np.mean([f.st_size for f in files.values()]) / 2**20)
    fig["per_object"] = {n: {**{k: r[k] for k in ("psnr_db", "psnr_object_pixels_db",
                                                   "seconds_total", "networks", "model_mb",
                                                   "bbox_min", "bbox_max")},
                             # When the model file was written: its training time is that day's.
                             "trained_utc": datetime.fromtimestamp(
                                 files[n].st_mtime, UTC).strftime("%Y-%m-%dT%H:%M:%SZ")}
                         for n, r in zip(OBJECTS, reports, strict=True)}
    bar.update()
    bar.close()
    world.close()
    targets = {"psnr_heldout_db": ">= 28", "train_minutes_per_object": "<= 30 (paper ~420, GPU)",
               "render_ms_3obj_128": "<= 50 (paper ~100, GPU)", "render_ratio_vs_pybullet": "<= 10",
               "silhouettes_per_s": ">= 300", "model_mb_per_object": "<= 20"}
    write_results("kiloosf", fig, notes={
        "preset": args.preset, "objects": OBJECTS, "targets": targets,
        "psnr": "mean over objects of the full-image PSNR of 128x128 renders against held-out "
                "simulator views (novel cameras and lights, white background); "
                "psnr_heldout_object_pixels_db is the same over object pixels only",
        "render": "compositional RGB render, 3 objects, one 128x128 camera of the sim rig, timed "
                  "in turn with the baseline over the repeats (medians of each; paired: "
                  "the median of the per-round ratios); "
                  "PyBullet baseline: TinyRenderer, same scene and camera, no shadows",
        "silhouettes": f"{args.candidates} candidate scenes (poses jittered by 1 cm) x 3 cameras "
                       "at 128x128 in one batched call",
        "training": "train_minutes_per_object and seconds_total are the model files' own reports "
                    "(train_kiloosf's wall time when each was trained, trained_utc; unless "
                    "--retrain, not timed in this run)",
        "torch_threads": torch.get_num_threads()})


if __name__ == "__main__":
    main()
