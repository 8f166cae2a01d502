"""Pose and light estimation over random simulated scenes, against an oracle renderer.

Per scene (seed fixed by its index): 3 objects placed by the appendix's scene sampler, 3 cameras
(calib/sim_default.yaml at 128x128), a random distant light. Then
1. the initial estimate from masks in every view: the appendix's search (INITIAL_MASKS,
   500 x 10, IoU), then ours, a per-object refinement (REFINE_MASKS, 3 x 16 x 8, sigma 0.01);
   the figures are of both stages together, the appendix's stage alone under
   appendix_search_only;
2. the light at the estimated poses (SIM_LIGHT, 3 x 50);
3. a 10-step pushed sequence (the pusher starts behind one object and pushes it at a random
   0.05-0.10 m/s, 1-2 cm per action), tracked with masks in every frame (TRACKING_MASKS, 50 x 2)
   and, separately, with masks in the first frame only (TRACKING_APPEARANCE, 500 x 2, appearance
   MSE over the whole image against renders composited over an empty-table capture).
The oracle runs the same CMA-ES, losses and starts with PyBullet rendering the true shapes (the
same TinyRenderer that made the images) instead of KiloOSF, on the first --oracle-scenes scenes.
Errors are position (cm) and yaw modulo 180 degrees (a silhouette cannot tell a half turn; the
three objects are box-like), light as the angle between directions.

Every scene's record is saved under the cache, so an interrupted run resumes.
Usage: source tools/env.sh && python benchmarks/estimation.py [--scenes 20] [--oracle-scenes 5]
"""

from __future__ import annotations

import argparse
import hashlib
import json
import statistics
import sys
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch
from scipy.spatial.transform import Rotation
from tqdm import tqdm

from osf_common.atomic import atomic_write_json
from osf_common.cache import default_cache_dir
from osf_common.task import TASK_OBJECTS
from osf_interfaces.arrays import CameraArrays
from osf_interfaces.calibration_file import load_calibration
from osf_perception.estimation.light import SIM_LIGHT, estimate_light
from osf_perception.estimation.pose import (
    INITIAL_MASKS,
    REFINE_MASKS,
    TRACKING_APPEARANCE,
    TRACKING_MASKS,
    ObservedViews,
    combine_losses,
    estimate_poses,
    image_error,
    iou_loss,
    refine_estimate,
)
from osf_perception.kiloosf.model import KiloOSF, model_path
from osf_perception.kiloosf.renderer import RenderLight
from osf_sim_bridge.camera import Light, SimCamera
from osf_sim_bridge.catalogue import object_spec
from osf_sim_bridge.scenes import sample_scene
from osf_sim_bridge.world import World

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import write_results  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
OBJECTS = list(TASK_OBJECTS)
SIZE = 128


class OracleScorer:
    """PyBullet rendering the true shapes: the estimator's loss with a perfect renderer."""

    def __init__(self, names: list[str], poses: np.ndarray, light: Light):
        self.world = World()
        self.world.reset(names, poses, settle_steps=0)
        self.light = light
        self._cameras: dict = {}

    def _sim_cameras(self, cams: list[CameraArrays]) -> list[SimCamera]:
        key = tuple((c.name, c.intrinsics.width) for c in cams)
        if key not in self._cameras:
            self._cameras[key] = [SimCamera.from_calibration(c) for c in cams]
        return self._cameras[key]

    def __call__(self, poses: np.ndarray, obs: ObservedViews, loss: str) -> np.ndarray:
        cams = self._sim_cameras(obs.cameras)
        labels, rgb = [], []
        for p in poses:
            self.world.place(p)
            renders = [self.world.render(c, self.light) for c in cams]
            labels.append(np.stack([r.labels for r in renders]))
            rgb.append(np.stack([r.rgb for r in renders]))
        labels_t = torch.as_tensor(np.stack(labels))
        rgb_t = torch.as_tensor(np.stack(rgb), dtype=torch.float32) / 255.0
        return combine_losses(
            loss, lambda: iou_loss(labels_t, torch.as_tensor(obs.labels), poses.shape[1]),
            lambda: image_error(rgb_t, labels_t, obs))

    def close(self) -> None:
        self.world.close()


class TrueShape:
    """What the search bounds need of an object: its bbox (here the catalogue's)."""

    def __init__(self, name: str):
        spec = object_spec(name)
        self.name, self.bbox = name, (spec.bbox_min, spec.bbox_max)


def yaw_errors_deg(estimate: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Per object, the yaw difference modulo 180 degrees, from the objects' x axes."""
    out = []
    for e, t in zip(estimate, truth, strict=True):
        xe = Rotation.from_quat(e[3:]).apply([1.0, 0.0, 0.0])
        xt = Rotation.from_quat(t[3:]).apply([1.0, 0.0, 0.0])
        d = np.degrees(np.arctan2(xe[1], xe[0]) - np.arctan2(xt[1], xt[0])) % 180.0
        out.append(min(d, 180.0 - d))
    return np.array(out)


def position_errors_cm(estimate: np.ndarray, truth: np.ndarray) -> np.ndarray:
    return np.linalg.norm(estimate[:, :3] - truth[:, :3], axis=1) * 100


def random_light(rng: np.random.Generator) -> tuple[float, float, float]:
    """A distant light above the table, inside the sim light search's box."""
    return (float(rng.uniform(-0.8, 0.8)), float(rng.uniform(-0.8, 0.8)),
            float(rng.uniform(0.5, 1.0)))


def light_error_deg(estimate, truth) -> float:
    a = np.asarray(estimate) / np.linalg.norm(estimate)
    b = np.asarray(truth) / np.linalg.norm(truth)
    return float(np.degrees(np.arccos(np.clip(a @ b, -1.0, 1.0))))


def simulate_scene(seed: int, steps: int):
    """Views of the scene and of each step of its pushed sequence, with the ground truth."""
    rng = np.random.default_rng(seed)
    specs = [object_spec(n) for n in OBJECTS]
    layout = sample_scene(rng, specs)
    light_dir = random_light(rng)
    sim_light = Light(direction=light_dir, shadow=False)
    rig = load_calibration(REPO / "calib" / "sim_default.yaml")
    sims = [SimCamera.from_calibration(c).scaled(SIZE, SIZE) for c in rig]
    cams = [CameraArrays(s.name, s.intrinsics, s.table_from_camera) for s in sims]
    with World() as empty:
        empty.reset([], np.zeros((0, 7)))
        background = np.stack([empty.render(c, sim_light).rgb for c in sims])
    target = int(rng.integers(len(OBJECTS)))
    heading = rng.uniform(0, 2 * np.pi)
    d = np.array([np.cos(heading), np.sin(heading)])
    reach = np.linalg.norm(specs[target].dimensions[:2]) / 2 + 0.02
    pusher = layout.poses[target, :2] - d * reach
    speed = float(rng.uniform(0.05, 0.10))
    frames = []
    with World() as world:
        world.reset(OBJECTS, layout.poses, pusher)
        for step in range(steps + 1):
            if step:
                world.step(d * speed)
            renders = [world.render(c, sim_light) for c in sims]
            frames.append((world.object_poses(), ObservedViews(
                cams, np.stack([r.rgb for r in renders]), np.stack([r.labels for r in renders]),
                RenderLight(direction=light_dir), background)))
    return frames, light_dir, sim_light


def run_scene(seed: int, models, steps: int, with_oracle: bool, searches: dict) -> dict:
    frames, light_dir, sim_light = simulate_scene(seed, steps)
    truth0, obs0 = frames[0]
    record = {"seed": seed, "pushed_cm": float(np.max(position_errors_cm(frames[-1][0],
                                                                          truth0)))}
    renderers = {"ours": (models, None)}
    if with_oracle:
        shapes = [TrueShape(n) for n in OBJECTS]
        renderers["oracle"] = (shapes, OracleScorer(OBJECTS, truth0, sim_light))
    for who, (objects, scorer) in renderers.items():
        appendix = estimate_poses(objects, obs0, searches["initial"], None, seed=seed,
                                  scorer=scorer)
        first = refine_estimate(appendix, objects, obs0, searches["refine"], seed=seed,
                                scorer=scorer)
        rec = {"initial_pos_err_cm": position_errors_cm(first.poses, truth0).tolist(),
               "initial_yaw_err_deg": yaw_errors_deg(first.poses, truth0).tolist(),
               "initial_s": first.seconds,
               "appendix_pos_err_cm": position_errors_cm(appendix.poses, truth0).tolist(),
               "appendix_yaw_err_deg": yaw_errors_deg(appendix.poses, truth0).tolist(),
               "appendix_s": appendix.seconds}
        if who == "ours":
            light = estimate_light(models, first.poses, obs0, SIM_LIGHT, seed=seed)
            rec["light_err_deg"] = light_error_deg(light.light.direction, light_dir)
            rec["light_s"] = light.seconds
        for mode, search, masks in (("tracking", searches["tracking"], True),
                                    ("tracking_mse", searches["tracking_mse"], False)):
            poses, errs, secs = first.poses, [], []
            for i, (truth, obs) in enumerate(frames[1:], start=1):
                view = obs if masks else ObservedViews(obs.cameras, obs.rgb, None, obs.light,
                                                     obs.background)
                result = estimate_poses(objects, view, search, poses, seed=seed * 100 + i,
                                        scorer=scorer)
                poses = result.poses
                errs.append(position_errors_cm(poses, truth).tolist())
                secs.append(result.seconds)
            rec[f"{mode}_pos_err_cm"] = errs
            rec[f"{mode}_s"] = secs
        record[who] = rec
        if scorer is not None:
            scorer.close()
    return record


def summarise(records: list[dict], who: str) -> dict:
    rows = [r[who] for r in records if who in r]
    if not rows:
        return {}
    def flat(key):
        return np.concatenate([np.ravel(r[key]) for r in rows])
    out = {
        "scenes": len(rows),
        "pos_err_cm_mean": float(flat("initial_pos_err_cm").mean()),
        "pos_err_cm_max": float(flat("initial_pos_err_cm").max()),
        "yaw_err_deg_mean": float(flat("initial_yaw_err_deg").mean()),
        "initial_s_median": statistics.median(r["initial_s"] for r in rows),
        "tracking_pos_err_cm_mean": float(flat("tracking_pos_err_cm").mean()),
        "tracking_pos_err_cm_final_mean": float(np.mean([r["tracking_pos_err_cm"][-1]
                                                         for r in rows])),
        "tracking_s_median": float(np.median(flat("tracking_s"))),
        "tracking_mse_pos_err_cm_mean": float(flat("tracking_mse_pos_err_cm").mean()),
        "tracking_mse_pos_err_cm_final_mean": float(np.mean([r["tracking_mse_pos_err_cm"][-1]
                                                             for r in rows])),
        "tracking_mse_s_median": float(np.median(flat("tracking_mse_s"))),
        "appendix_search_only": {
            "pos_err_cm_mean": float(flat("appendix_pos_err_cm").mean()),
            "yaw_err_deg_mean": float(flat("appendix_yaw_err_deg").mean()),
            "initial_s_median": statistics.median(r["appendix_s"] for r in rows)},
    }
    if "light_err_deg" in rows[0]:
        out["light_err_deg_mean"] = float(np.mean([r["light_err_deg"] for r in rows]))
        out["light_s_median"] = statistics.median(r["light_s"] for r in rows)
    return out


def code_digest() -> str:
    """Of the estimation and rendering code: records made by other code are not reused."""
    digest = hashlib.sha1()
    package = REPO / "src" / "osf_perception" / "osf_perception"
    for path in sorted([*package.glob("estimation/*.py"), *package.glob("kiloosf/*.py")]):
        digest.update(path.read_bytes())
    return digest.hexdigest()[:12]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scenes", type=int, default=20)
    parser.add_argument("--oracle-scenes", type=int, default=5)
    parser.add_argument("--steps", type=int, default=10)
    parser.add_argument("--preset", default="full")
    args = parser.parse_args()
    cache = default_cache_dir()
    models = [KiloOSF.load(model_path(cache, n, args.preset), n) for n in OBJECTS]
    searches = {"initial": INITIAL_MASKS, "refine": REFINE_MASKS, "tracking": TRACKING_MASKS,
                "tracking_mse": TRACKING_APPEARANCE}
    settings = {"preset": args.preset, "steps": args.steps, "size": SIZE,
                "searches": {k: asdict(v) for k, v in searches.items()},
                "code": code_digest(),
                "models": [model_path(cache, n, args.preset).stat().st_mtime for n in OBJECTS]}
    key = hashlib.sha1(json.dumps(settings, sort_keys=True).encode()).hexdigest()[:12]
    store = cache / "benchmarks" / "estimation" / key
    store.mkdir(parents=True, exist_ok=True)
    records = []
    for seed in tqdm(range(args.scenes), desc="estimation benchmark", unit="scene"):
        path = store / f"scene_{seed:03d}.json"
        with_oracle = seed < args.oracle_scenes
        record = json.loads(path.read_text()) if path.exists() else None
        if record is None or (with_oracle and "oracle" not in record):
            record = run_scene(seed, models, args.steps, with_oracle, searches)
            atomic_write_json(path, record, indent=None)
        records.append(record)
    figures = summarise(records, "ours")
    oracle = summarise(records, "oracle")
    paired = [r for r in records if "oracle" in r]
    figures["oracle"] = oracle
    if paired:
        ours_paired = summarise(paired, "ours")
        for mode in ("initial", "tracking", "tracking_mse"):
            figures[f"speed_ratio_vs_oracle_{mode}"] = (oracle[f"{mode}_s_median"]
                                                        / ours_paired[f"{mode}_s_median"])
        figures["speed_ratio_vs_oracle"] = figures["speed_ratio_vs_oracle_initial"]
        figures["ours_on_oracle_scenes"] = ours_paired
    write_results("estimation", figures, notes={
        "targets": {"pos_err_cm_mean": "<= 1.0", "yaw_err_deg_mean": "<= 5",
                    "initial_s_median": "<= 60", "tracking_pos_err_cm_mean": "<= 1.0",
                    "tracking_s_median": "<= 2", "tracking_mse_pos_err_cm_mean": "<= 1.5",
                    "tracking_mse_s_median": "<= 30", "light_err_deg_mean": "<= 10"},
        "searches": settings["searches"],
        "scenes": args.scenes, "oracle_scenes": min(args.oracle_scenes, args.scenes),
        "steps": args.steps, "image_size": SIZE,
        "yaw": "modulo 180 degrees (silhouettes cannot tell a half turn)",
        "oracle": "PyBullet TinyRenderer of the true shapes as the renderer, same CMA-ES, "
                  "losses, starts and seeds; the true light; no light search",
        "mse_tracking": "masks in the first frame only; renders composited over an "
                        "empty-table capture, MSE over the whole image",
        "records": str(store)})


if __name__ == "__main__":
    main()
