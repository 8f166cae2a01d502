"""Pose and light estimation over random simulated scenes, against an oracle renderer.

Per scene (seed fixed by its index): 3 objects placed by the appendix's scene sampler, 3 cameras
(calib/sim_default.yaml at 128x128), a random distant light. Then, as the estimator node does it
(its Tracker, default settings):
1. the initial estimate from masks in every view: the triangulated, yaw-swept mask centroids
   (INITIAL_START, no joint search), then ours, a per-object refinement (REFINE_MASKS, 3 x 16 x
   8, sigma 0.01); beside it, from the same start, the appendix's joint search (INITIAL_MASKS,
   500 x 10, IoU) alone and followed by the refinement, with how far it moved each object from
   its start (issue 16: it moved none on the first scenes, for 26.6 s);
2. the light at the estimated poses (SIM_LIGHT, 3 x 50);
3. two pushed sequences from that arrangement, the pusher starting behind one object: slow (10
   actions at a random 0.05-0.10 m/s, 1-2 cm each) and as fast as the planner commands (3
   actions at 0.30-0.45 m/s, 6-9 cm each, aimed at the table's centre), each tracked with masks
   in every frame (TRACKING_MASKS, 50 x 2) and, separately, with masks in the first frame only
   (TRACKING_APPEARANCE, 500 x 2, appearance MSE over the whole image against renders
   composited over an empty-table capture), with the estimated light. Beside every tracking
   error, a tracker that keeps its start (no motion), and the pushed object's error alone.
The oracle runs the same CMA-ES searches, losses and starts (the searches alone) with PyBullet
rendering the true shapes (the same TinyRenderer that made the images) instead of KiloOSF, on the
first --oracle-scenes scenes.
Errors are position (cm) and yaw modulo 180 degrees (a silhouette cannot tell a half turn; the
three objects are box-like), light as the angle between directions.

Every scene's record is saved under the cache, keyed by a digest of the estimation code, the
models and the settings, so an interrupted run resumes.
Usage: source tools/env.sh && python benchmarks/estimation.py [--scenes 20] [--oracle-scenes 5]
"""

from __future__ import annotations

import argparse
import copy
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
from osf_interfaces.arrays import CameraArrays, ViewArrays
from osf_interfaces.calibration_file import load_calibration
from osf_perception.estimation.pose import (
    INITIAL_MASKS,
    INITIAL_START,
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
from osf_perception.estimation.tracker import Tracker, TrackerSettings
from osf_perception.kiloosf.model import KiloOSF, model_path
from osf_perception.kiloosf.renderer import RenderLight
from osf_sim_bridge.camera import Light, SimCamera
from osf_sim_bridge.catalogue import object_spec
from osf_sim_bridge.scenes import sample_scene
from osf_sim_bridge.world import World

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import REPO, code_digest, file_digest, settings_key, write_results  # noqa: E402

# What the scenes run: the estimation and rendering code, and this script.
_PERCEPTION = REPO / "src" / "osf_perception" / "osf_perception"
CODE = [*_PERCEPTION.glob("estimation/*.py"), *_PERCEPTION.glob("kiloosf/*.py"), Path(__file__)]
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


# Pushes: slow ones, 1-2 cm per action, and as fast as the planner commands (its sigma 0.2 m/s
# about its mean reaches 0.45 m/s: 6-9 cm per 0.21 s action), fewer steps so the pushed object
# stays on the table, aimed within 45 degrees of the table's centre.
SLOW = {"speed": (0.05, 0.10), "aim_centre": False}
FAST = {"speed": (0.30, 0.45), "aim_centre": True, "steps": 3}


def simulate_scene(seed: int, steps: int):
    """The scene's first views, and for each of the slow and the fast push a sequence of views
    from that same arrangement, with the ground truth and the pushed object's index."""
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
    sequences, settled = {}, None
    with World() as world:
        for name, push in (("slow", SLOW), ("fast", FAST)):
            heading = rng.uniform(0, 2 * np.pi)
            if push["aim_centre"]:
                to_centre = -layout.poses[target, :2]
                heading = np.arctan2(to_centre[1], to_centre[0]) + rng.uniform(-1, 1) * np.pi / 4
            d = np.array([np.cos(heading), np.sin(heading)])
            reach = np.linalg.norm(specs[target].dimensions[:2]) / 2 + 0.02
            speed = float(rng.uniform(*push["speed"]))
            # Both pushes start from the one settled arrangement the first views show.
            poses = layout.poses if settled is None else settled
            world.reset(OBJECTS, poses, poses[target, :2] - d * reach,
                        settle_steps=None if settled is None else 0)
            settled = world.object_poses() if settled is None else settled
            frames = []
            for step in range(push.get("steps", steps) + 1):
                if step:
                    world.step(d * speed)
                renders = [world.render(c, sim_light) for c in sims]
                frames.append((world.object_poses(), ObservedViews(
                    cams, np.stack([r.rgb for r in renders]),
                    np.stack([r.labels for r in renders]), RenderLight(direction=light_dir),
                    background)))
            sequences[name] = {"frames": frames, "speed": speed}
    return sequences, target, light_dir, sim_light


def views_of(obs: ObservedViews, masks: bool) -> list[ViewArrays]:
    """The observation as the estimator node receives it (labelled masks, or none)."""
    return [ViewArrays(c.name, obs.rgb[i], obs.labels[i] if masks else None,
                       list(OBJECTS) if masks else [], c.intrinsics, c.table_from_camera)
            for i, c in enumerate(obs.cameras)]


def tracked(errors_of, truths, start: np.ndarray, step) -> dict:
    """Per step: the tracked poses' errors, a tracker that kept its start (no motion)."""
    out = {"pos_err_cm": [], "no_motion_cm": [], "s": []}
    for i, truth in enumerate(truths, start=1):
        poses, seconds = step(i)
        out["pos_err_cm"].append(errors_of(poses, truth).tolist())
        out["no_motion_cm"].append(errors_of(start, truth).tolist())
        out["s"].append(seconds)
    return out


def ours(models, sequences, seed: int, light_dir) -> dict:
    """KiloOSF through the node's Tracker: the default initial estimate, the light, then each
    sequence tracked with masks and, apart, by appearance, with the estimated light."""
    truth0, obs0 = sequences["slow"]["frames"][0]
    backgrounds = {c.name: obs0.background[i] for i, c in enumerate(obs0.cameras)}
    tracker = Tracker(models, TrackerSettings(seed=seed), backgrounds)
    first = tracker.update(views_of(obs0, True))
    light = tracker.estimate_light(views_of(obs0, True))
    rec = {"initial_pos_err_cm": position_errors_cm(first.poses, truth0).tolist(),
           "initial_yaw_err_deg": yaw_errors_deg(first.poses, truth0).tolist(),
           "initial_s": first.seconds,
           "light_err_deg": light_error_deg(light.light.direction, light_dir),
           "light_s": light.seconds}
    rec.update(appendix_stage(models, obs0, truth0, seed, None))
    after_light = tracker.state
    for name, seq in sequences.items():
        truths = [t for t, _ in seq["frames"][1:]]
        for mode, search, masks in (("tracking", TRACKING_MASKS, True),
                                    ("tracking_mse", TRACKING_APPEARANCE, False)):
            t = Tracker(models, TrackerSettings(tracking=search, seed=seed), backgrounds)
            t.state = copy.deepcopy(after_light)

            def step(i, t=t, seq=seq, masks=masks):
                result = t.update(views_of(seq["frames"][i][1], masks))
                return result.poses, result.seconds
            key = mode if name == "slow" else f"fast_{mode}"
            rec[key] = tracked(position_errors_cm, truths, first.poses, step)
            rec[key]["searched_again"] = t.state.reinitialised
    return rec


def appendix_stage(objects, obs, truth, seed: int, scorer) -> dict:
    """The appendix's 500 x 10 joint search from the same start, how far it moved each object
    from that start, and the refinement after it (the default before this one)."""
    start = estimate_poses(objects, obs, INITIAL_START, None, seed=seed, scorer=scorer)
    appendix = estimate_poses(objects, obs, INITIAL_MASKS, None, seed=seed, scorer=scorer)
    refined = refine_estimate(appendix, objects, obs, REFINE_MASKS, seed=seed, scorer=scorer)
    return {"appendix_pos_err_cm": position_errors_cm(appendix.poses, truth).tolist(),
            "appendix_yaw_err_deg": yaw_errors_deg(appendix.poses, truth).tolist(),
            "appendix_s": appendix.seconds,
            "appendix_moved_cm": position_errors_cm(appendix.poses, start.poses).tolist(),
            "appendix_turned_deg": yaw_errors_deg(appendix.poses, start.poses).tolist(),
            "appendix_refined_pos_err_cm": position_errors_cm(refined.poses, truth).tolist(),
            "appendix_refined_yaw_err_deg": yaw_errors_deg(refined.poses, truth).tolist(),
            "appendix_refined_s": refined.seconds}


def oracle(sequences, sim_light, seed: int) -> dict:
    """The same searches from the same starts with PyBullet rendering the true shapes and the
    true light: the searches alone (no Tracker, which renders KiloOSF)."""
    truth0, obs0 = sequences["slow"]["frames"][0]
    shapes = [TrueShape(n) for n in OBJECTS]
    scorer = OracleScorer(OBJECTS, truth0, sim_light)
    try:
        start = estimate_poses(shapes, obs0, INITIAL_START, None, seed=seed, scorer=scorer)
        first = refine_estimate(start, shapes, obs0, REFINE_MASKS, seed=seed, scorer=scorer)
        rec = {"initial_pos_err_cm": position_errors_cm(first.poses, truth0).tolist(),
               "initial_yaw_err_deg": yaw_errors_deg(first.poses, truth0).tolist(),
               "initial_s": first.seconds}
        rec.update(appendix_stage(shapes, obs0, truth0, seed, scorer))
        for name, seq in sequences.items():
            frames = seq["frames"]
            for mode, search, masks in (("tracking", TRACKING_MASKS, True),
                                        ("tracking_mse", TRACKING_APPEARANCE, False)):
                poses = [first.poses]

                def step(i, search=search, masks=masks, poses=poses, frames=frames):
                    obs = frames[i][1]
                    view = obs if masks else ObservedViews(obs.cameras, obs.rgb, None,
                                                         obs.light, obs.background)
                    result = estimate_poses(shapes, view, search, poses[-1],
                                            seed=seed * 100 + i, scorer=scorer)
                    poses.append(result.poses)
                    return result.poses, result.seconds
                key = mode if name == "slow" else f"fast_{mode}"
                rec[key] = tracked(position_errors_cm, [t for t, _ in frames[1:]],
                                   first.poses, step)
    finally:
        scorer.close()
    return rec


def run_scene(seed: int, models, steps: int, with_oracle: bool) -> dict:
    sequences, target, light_dir, sim_light = simulate_scene(seed, steps)
    truth0 = sequences["slow"]["frames"][0][0]
    record = {"seed": seed, "pushed": target,
              "pushed_cm": {name: float(position_errors_cm(seq["frames"][-1][0],
                                                           truth0)[target])
                            for name, seq in sequences.items()},
              "speed": {name: seq["speed"] for name, seq in sequences.items()},
              "ours": ours(models, sequences, seed, light_dir)}
    if with_oracle:
        record["oracle"] = oracle(sequences, sim_light, seed)
    return record


def tracking_figures(records: list[dict], who: str, key: str) -> dict:
    rows = [(r[who][key], r["pushed"]) for r in records if key in r.get(who, {})]
    if not rows:
        return {}
    err = np.concatenate([np.ravel(t["pos_err_cm"]) for t, _ in rows])
    still = np.concatenate([np.ravel(t["no_motion_cm"]) for t, _ in rows])
    pushed = np.concatenate([np.asarray(t["pos_err_cm"])[:, k] for t, k in rows])
    pushed_still = np.concatenate([np.asarray(t["no_motion_cm"])[:, k] for t, k in rows])
    out = {"pos_err_cm_mean": float(err.mean()),
           "no_motion_pos_err_cm_mean": float(still.mean()),
           "pushed_pos_err_cm_mean": float(pushed.mean()),
           "pushed_no_motion_pos_err_cm_mean": float(pushed_still.mean()),
           "pushed_over_no_motion": float(pushed.mean() / pushed_still.mean()),
           "final_pos_err_cm_mean": float(np.mean([t["pos_err_cm"][-1] for t, _ in rows])),
           "s_median": float(np.median(np.concatenate([t["s"] for t, _ in rows])))}
    if "searched_again" in rows[0][0]:
        out["observations_searched_again"] = int(sum(t["searched_again"] for t, _ in rows))
        out["observations"] = int(sum(len(t["s"]) for t, _ in rows))
    return out


def summarise(records: list[dict], who: str) -> dict:
    rows = [r[who] for r in records if who in r]
    if not rows:
        return {}

    def flat(key):
        return np.concatenate([np.ravel(r[key]) for r in rows])
    moved = flat("appendix_moved_cm")
    out = {
        "scenes": len(rows),
        "pos_err_cm_mean": float(flat("initial_pos_err_cm").mean()),
        "pos_err_cm_max": float(flat("initial_pos_err_cm").max()),
        "yaw_err_deg_mean": float(flat("initial_yaw_err_deg").mean()),
        "initial_s_median": statistics.median(r["initial_s"] for r in rows),
        "appendix_search_only": {
            "pos_err_cm_mean": float(flat("appendix_pos_err_cm").mean()),
            "yaw_err_deg_mean": float(flat("appendix_yaw_err_deg").mean()),
            "initial_s_median": statistics.median(r["appendix_s"] for r in rows),
            "objects_moved_from_start": int((moved > 1e-6).sum()),
            "objects": int(moved.size),
            "moved_from_start_cm_max": float(moved.max()),
            "turned_from_start_deg_max": float(flat("appendix_turned_deg").max())},
        "appendix_then_refine": {
            "pos_err_cm_mean": float(flat("appendix_refined_pos_err_cm").mean()),
            "yaw_err_deg_mean": float(flat("appendix_refined_yaw_err_deg").mean()),
            "initial_s_median": statistics.median(r["appendix_refined_s"] for r in rows)},
    }
    for key in ("tracking", "tracking_mse", "fast_tracking", "fast_tracking_mse"):
        figures = tracking_figures(records, who, key)
        if figures:
            out[key] = figures
    if "light_err_deg" in rows[0]:
        out["light_err_deg_mean"] = float(np.mean([r["light_err_deg"] for r in rows]))
        out["light_s_median"] = statistics.median(r["light_s"] for r in rows)
    return out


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
    searches = {"initial": INITIAL_START, "appendix_initial": INITIAL_MASKS,
                "refine": REFINE_MASKS, "tracking": TRACKING_MASKS,
                "tracking_mse": TRACKING_APPEARANCE}
    settings = {"preset": args.preset, "steps": args.steps, "size": SIZE,
                "searches": {k: asdict(v) for k, v in searches.items()},
                "code": code_digest(CODE),
                "models": [file_digest(model_path(cache, n, args.preset)) for n in OBJECTS]}
    key = settings_key(settings)
    store = cache / "benchmarks" / "estimation" / key
    store.mkdir(parents=True, exist_ok=True)
    records = []
    for seed in tqdm(range(args.scenes), desc="estimation benchmark", unit="scene"):
        path = store / f"scene_{seed:03d}.json"
        with_oracle = seed < args.oracle_scenes
        record = json.loads(path.read_text()) if path.exists() else None
        if record is None or (with_oracle and "oracle" not in record):
            record = run_scene(seed, models, args.steps, with_oracle)
            atomic_write_json(path, record, indent=None)
        records.append(record)
    figures = summarise(records, "ours")
    oracle_figures = summarise(records, "oracle")
    paired = [r for r in records if "oracle" in r]
    figures["oracle"] = oracle_figures
    if paired:
        ours_paired = summarise(paired, "ours")
        figures["speed_ratio_vs_oracle_initial"] = (oracle_figures["initial_s_median"]
                                                    / ours_paired["initial_s_median"])
        for mode in ("tracking", "tracking_mse"):
            figures[f"speed_ratio_vs_oracle_{mode}"] = (oracle_figures[mode]["s_median"]
                                                        / ours_paired[mode]["s_median"])
        figures["speed_ratio_vs_oracle"] = figures["speed_ratio_vs_oracle_initial"]
        figures["ours_on_oracle_scenes"] = ours_paired
    write_results("estimation", figures, notes={
        "targets": {"pos_err_cm_mean": "<= 1.0", "yaw_err_deg_mean": "<= 5",
                    "initial_s_median": "<= 60 (issue 18: <= 10 at <= 0.35 cm, 4.5 deg)",
                    "tracking.pos_err_cm_mean": "<= 1.0", "tracking.s_median": "<= 2",
                    "tracking_mse.pos_err_cm_mean": "<= 1.5", "tracking_mse.s_median": "<= 30",
                    "light_err_deg_mean": "<= 10"},
        "searches": settings["searches"],
        "scenes": args.scenes, "oracle_scenes": min(args.oracle_scenes, args.scenes),
        "steps": args.steps, "fast_steps": FAST["steps"], "image_size": SIZE,
        "pushes": {"slow": SLOW, "fast": FAST},
        "initial": "the default: the triangulated, yaw-swept start (INITIAL_START, no joint "
                   "search), then REFINE_MASKS; appendix_search_only is the appendix's 500 x 10 "
                   "from the same start, with how many objects it moved from that start; "
                   "appendix_then_refine the two together (the default before)",
        "tracking": "ours through the estimator node's Tracker (its tracking start from the "
                    "masks' motion, its narrow search again of strays), with the light it "
                    "estimated; no_motion: the error of a tracker that keeps its start; "
                    "pushed: the pushed object alone",
        "yaw": "modulo 180 degrees (silhouettes cannot tell a half turn)",
        "oracle": "PyBullet TinyRenderer of the true shapes as the renderer, same CMA-ES, "
                  "losses and starts, the searches alone (no Tracker: no tracking start from "
                  "the masks' motion, no search again of strays); "
                  "the true light; no light search",
        "mse_tracking": "masks in the first frame only; renders composited over an "
                        "empty-table capture, MSE over the whole image",
        "records": str(store)})

if __name__ == "__main__":
    main()
