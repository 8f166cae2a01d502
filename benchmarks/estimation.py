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
   in every frame (the node's TRACKING_ON_TABLE: the appendix's TRACKING_MASKS, 50 x 2, with
   ours, the rest prior, also in its searches again of strays) and, separately, with masks in
   the first frame only (TRACKING_APPEARANCE, 500 x 2, appearance MSE over the whole image
   against renders composited over an empty-table capture), with the estimated light. Beside
   every tracking error, a tracker that keeps its start (no motion), and the pushed object's
   error alone. The masks label the pusher's silhouette ``robot`` where no object shows, as
   camera_ingest passes them on (the oracle's searches see the same masks).
4. (part unlabeled) the first estimate from masks without names: the first views at the
   cameras' native size with shadows, background-subtracted as camera_ingest does it (the
   pusher left out), blobs named object_k; the Tracker identifies the objects, then searches;
5. (part prior) the first estimate from a detector's poses, each object 3 cm and 20 degrees
   off, by the Tracker's prior search (REAL_FROM_PRIOR, 125 x 15 at sigma 0.05) and refinement;
6. (part other_objects) the labelled-mask figures (1 and 3 with masks) on scenes of three other
   catalogue objects (OTHER_OBJECTS), trained with the same preset.
The oracle runs the same CMA-ES searches, losses and starts (the searches alone) with PyBullet
rendering the true shapes (the same TinyRenderer that made the images) instead of KiloOSF, on the
first --oracle-scenes scenes.
Errors are position (cm) and yaw modulo 180 degrees (a silhouette cannot tell a half turn; the
three objects are box-like), light as the angle between directions.

Every scene's record is saved under the cache, keyed by a digest of the estimation code, the
models and the settings, so an interrupted run resumes; a run of some ``--parts`` adds what the
saved records lack and keeps the other parts' figures from the last JSON (``notes.runs``).
Usage: source tools/env.sh && python benchmarks/estimation.py [--scenes 20] [--oracle-scenes 5]
       [--parts labelled unlabeled prior other_objects]
"""

from __future__ import annotations

import argparse
import copy
import json
import statistics
import sys
import time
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
    BY_OBJECT,
    INITIAL_MASKS,
    INITIAL_START,
    REAL_FROM_PRIOR,
    REFINE_MASKS,
    TRACKING_APPEARANCE,
    TRACKING_ON_TABLE,
    UNSEEN,
    ObservedViews,
    combine_losses,
    estimate_poses,
    image_error,
    iou_loss,
    object_iou_losses,
    refine_estimate,
)
from osf_perception.estimation.tracker import Tracker, TrackerSettings
from osf_perception.ingest import (
    PUSHER_LENGTH,
    PUSHER_RADIUS,
    ROBOT_LABEL,
    background_labels,
    pusher_silhouette,
    resize_view,
)
from osf_perception.kiloosf.model import KiloOSF, ModelFileError, model_path
from osf_perception.kiloosf.renderer import RenderLight
from osf_sim_bridge.camera import Light, SimCamera
from osf_sim_bridge.catalogue import object_spec
from osf_sim_bridge.scenes import sample_scene
from osf_sim_bridge.world import World

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import (  # noqa: E402
    REPO,
    RESULTS,
    code_digest,
    file_digest,
    settings_key,
    write_results,
)

RESULTS_FILE = RESULTS / "estimation.json"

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
        if loss == BY_OBJECT:
            return object_iou_losses(labels_t, torch.as_tensor(obs.labels), poses.shape[1]) \
                .numpy().astype(np.float64)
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


def simulate_scene(seed: int, steps: int, objects: list[str] = OBJECTS, unlabeled: bool = False):
    """The scene's first views, and for each of the slow and the fast push a sequence of views
    from that same arrangement, with the ground truth and the pushed object's index; with
    ``unlabeled``, also the first views as camera_ingest makes them from background
    subtraction (``unlabeled_views``)."""
    rng = np.random.default_rng(seed)
    specs = [object_spec(n) for n in objects]
    layout = sample_scene(rng, specs)
    light_dir = random_light(rng)
    sim_light = Light(direction=light_dir, shadow=False)
    rig = load_calibration(REPO / "calib" / "sim_default.yaml")
    sims = [SimCamera.from_calibration(c).scaled(SIZE, SIZE) for c in rig]
    cams = [CameraArrays(s.name, s.intrinsics, s.table_from_camera) for s in sims]
    with World() as empty:
        empty.reset([], np.zeros((0, 7)))
        background = np.stack([empty.render(c, sim_light).rgb for c in sims])
    target = int(rng.integers(len(objects)))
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
            world.reset(objects, poses, poses[target, :2] - d * reach,
                        settle_steps=None if settled is None else 0)
            if settled is None and unlabeled:
                sequences["unlabeled_views"] = background_views(world, rig, light_dir)
            settled = world.object_poses() if settled is None else settled
            frames = []
            for step in range(push.get("steps", steps) + 1):
                if step:
                    world.step(d * speed)
                renders = [world.render(c, sim_light) for c in sims]
                labels = robot_hidden(np.stack([r.labels for r in renders]), cams,
                                      world.pusher_position())
                frames.append((world.object_poses(), ObservedViews(
                    cams, np.stack([r.rgb for r in renders]), labels,
                    RenderLight(direction=light_dir), background)))
            sequences[name] = {"frames": frames, "speed": speed}
    return sequences, target, light_dir, sim_light


def robot_hidden(labels: np.ndarray, cams: list[CameraArrays], pusher: np.ndarray
                 ) -> np.ndarray:
    """The simulator's labels (V, H, W) with the pusher's silhouette UNSEEN where no object
    shows, as camera_ingest labels the robot in the masks it passes on."""
    out = labels.copy()
    for i, cam in enumerate(cams):
        h, w = labels.shape[1:]
        robot = pusher_silhouette(cam, w, h, pusher, PUSHER_RADIUS, PUSHER_LENGTH)
        out[i][robot & (labels[i] == 0)] = UNSEEN
    return out


def background_views(world: World, rig, light_dir) -> list[ViewArrays]:
    """The world's views as the simulated graph's camera_ingest makes them with
    ``mask_source: background``: each calibrated camera at its native size with shadows,
    subtracted from its empty-table capture under the same light (the pusher's silhouette left
    out and labelled robot, at the ingest's default 1.5 cm x 12 cm), then resized to SIZE;
    blobs named object_k."""
    light = Light(direction=light_dir)
    with World() as empty:
        empty.reset([], np.zeros((0, 7)))
        captures = [empty.render(SimCamera.from_calibration(c), light).rgb for c in rig]
    views = []
    for c, capture in zip(rig, captures, strict=True):
        rgb = world.render(SimCamera.from_calibration(c), light).rgb
        h, w = rgb.shape[:2]
        pusher = pusher_silhouette(c, w, h, world.pusher_position(), PUSHER_RADIUS,
                                   PUSHER_LENGTH)
        blobs, labels = background_labels(rgb, capture, pusher)
        small, mask, intr = resize_view(rgb, blobs, c.intrinsics, SIZE, SIZE)
        views.append(ViewArrays(c.name, small, mask, labels, intr, c.table_from_camera))
    return views


def views_of(obs: ObservedViews, masks: bool, objects: list[str] = OBJECTS
             ) -> list[ViewArrays]:
    """The observation as the estimator node receives it (labelled masks with the robot's
    label, or none)."""
    robot = len(objects) + 1
    return [ViewArrays(c.name, obs.rgb[i],
                       np.where(obs.labels[i] == UNSEEN, robot, obs.labels[i]).astype(np.uint8)
                       if masks else None,
                       [*objects, ROBOT_LABEL] if masks else [], c.intrinsics,
                       c.table_from_camera)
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


def ours(models, sequences, seed: int, light_dir, objects: list[str] = OBJECTS,
         whole: bool = True) -> dict:
    """KiloOSF through the node's Tracker: the default initial estimate, the light, then each
    sequence tracked with masks and, apart, by appearance, with the estimated light. Not
    ``whole`` (other objects): the labelled-mask figures alone, the initial estimate and the
    tracking with masks."""
    truth0, obs0 = sequences["slow"]["frames"][0]
    backgrounds = {c.name: obs0.background[i] for i, c in enumerate(obs0.cameras)}
    tracker = Tracker(models, TrackerSettings(seed=seed), backgrounds)
    first = tracker.update(views_of(obs0, True, objects))
    rec = {"initial_pos_err_cm": position_errors_cm(first.poses, truth0).tolist(),
           "initial_yaw_err_deg": yaw_errors_deg(first.poses, truth0).tolist(),
           "initial_s": first.seconds}
    if whole:
        light = tracker.estimate_light(views_of(obs0, True, objects))
        rec.update({"light_err_deg": light_error_deg(light.light.direction, light_dir),
                    "light_s": light.seconds})
        rec.update(appendix_stage(models, obs0, truth0, seed, None))
    after_light = tracker.state
    modes = (("tracking", TRACKING_ON_TABLE, True),
             ("tracking_mse", TRACKING_APPEARANCE, False))
    for name, seq in sequences.items():
        truths = [t for t, _ in seq["frames"][1:]]
        for mode, search, masks in modes if whole else modes[:1]:
            t = Tracker(models, TrackerSettings(tracking=search, seed=seed), backgrounds)
            t.state = copy.deepcopy(after_light)

            def step(i, t=t, seq=seq, masks=masks):
                result = t.update(views_of(seq["frames"][i][1], masks, objects))
                return result.poses, result.seconds
            key = mode if name == "slow" else f"fast_{mode}"
            rec[key] = tracked(position_errors_cm, truths, first.poses, step)
            rec[key]["searched_again"] = t.state.reinitialised
    return rec


def named_right(estimate: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Per object, whether its estimate lies nearer its own true position than any other's:
    an estimate with two objects swapped is wrong for both."""
    d = np.linalg.norm(estimate[:, None, :2] - truth[None, :, :2], axis=2)
    return np.argmin(d, axis=1) == np.arange(len(truth))


def unlabeled(models, views: list[ViewArrays], truth: np.ndarray, seed: int) -> dict:
    """The first estimate from background masks without names, as the node makes it (the
    Tracker's identification, then its initial search and refinement), timed whole."""
    tracker = Tracker(models, TrackerSettings(seed=seed))
    t0 = time.perf_counter()
    first = tracker.update(views)
    return {"pos_err_cm": position_errors_cm(first.poses, truth).tolist(),
            "yaw_err_deg": yaw_errors_deg(first.poses, truth).tolist(),
            "named_right": named_right(first.poses, truth).tolist(),
            "s": time.perf_counter() - t0,
            "blobs_per_view": [sum(name != ROBOT_LABEL for name in v.labels) for v in views]}


# A detector's poses: each object this far off, in a direction drawn per object, and turned
# this much either way, as the issue asks of the prior search (17).
PRIOR_OFF_M, PRIOR_OFF_DEG = 0.03, 20.0


def from_prior(models, obs: ObservedViews, truth: np.ndarray, seed: int) -> dict:
    """The estimate started from a detector's poses (the Tracker's prior search, 125 x 15 at
    sigma 0.05, then its refinement) instead of the initial search, with labelled masks."""
    rng = np.random.default_rng(1_000 + seed)
    prior = truth.copy()
    for k in range(len(prior)):
        heading = rng.uniform(0, 2 * np.pi)
        prior[k, :2] += PRIOR_OFF_M * np.array([np.cos(heading), np.sin(heading)])
        turn = Rotation.from_euler("z", float(rng.choice([-1, 1])) * PRIOR_OFF_DEG,
                                   degrees=True)
        prior[k, 3:] = (turn * Rotation.from_quat(truth[k, 3:])).as_quat()
    tracker = Tracker(models, TrackerSettings(seed=seed))
    tracker.set_prior(prior)
    t0 = time.perf_counter()
    result = tracker.update(views_of(obs, True, [m.name for m in models]))
    return {"pos_err_cm": position_errors_cm(result.poses, truth).tolist(),
            "yaw_err_deg": yaw_errors_deg(result.poses, truth).tolist(),
            "prior_pos_err_cm": position_errors_cm(prior, truth).tolist(),
            "prior_yaw_err_deg": yaw_errors_deg(prior, truth).tolist(),
            "s": time.perf_counter() - t0}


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
            for mode, search, masks in (("tracking", TRACKING_ON_TABLE, True),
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


def run_scene(seed: int, models, steps: int, wanted: set[str], objects: list[str] = OBJECTS,
              record: dict | None = None) -> dict:
    """The scene's record with the parts in ``wanted`` (ours, oracle, unlabeled, prior) that
    ``record``, the one saved, lacks."""
    record = dict(record or {})
    missing = wanted - set(record)
    sequences, target, light_dir, sim_light = simulate_scene(seed, steps, objects,
                                                             "unlabeled" in missing)
    first_views = sequences.pop("unlabeled_views", None)
    truth0, obs0 = sequences["slow"]["frames"][0]
    record.update({"seed": seed, "objects": list(objects), "pushed": target,
                   "pushed_cm": {name: float(position_errors_cm(seq["frames"][-1][0],
                                                                truth0)[target])
                                 for name, seq in sequences.items()},
                   "speed": {name: seq["speed"] for name, seq in sequences.items()}})
    if "ours" in missing:
        record["ours"] = ours(models, sequences, seed, light_dir, objects, objects == OBJECTS)
    if "oracle" in missing:
        record["oracle"] = oracle(sequences, sim_light, seed)
    if "unlabeled" in missing:
        record["unlabeled"] = unlabeled(models, first_views, truth0, seed)
    if "prior" in missing:
        record["prior"] = from_prior(models, obs0, truth0, seed)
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
    out = {
        "scenes": len(rows),
        "pos_err_cm_mean": float(flat("initial_pos_err_cm").mean()),
        "pos_err_cm_max": float(flat("initial_pos_err_cm").max()),
        "yaw_err_deg_mean": float(flat("initial_yaw_err_deg").mean()),
        "initial_s_median": statistics.median(r["initial_s"] for r in rows)}
    if "appendix_moved_cm" in rows[0]:
        moved = flat("appendix_moved_cm")
        out["appendix_search_only"] = {
            "pos_err_cm_mean": float(flat("appendix_pos_err_cm").mean()),
            "yaw_err_deg_mean": float(flat("appendix_yaw_err_deg").mean()),
            "initial_s_median": statistics.median(r["appendix_s"] for r in rows),
            "objects_moved_from_start": int((moved > 1e-6).sum()),
            "objects": int(moved.size),
            "moved_from_start_cm_max": float(moved.max()),
            "turned_from_start_deg_max": float(flat("appendix_turned_deg").max())}
        out["appendix_then_refine"] = {
            "pos_err_cm_mean": float(flat("appendix_refined_pos_err_cm").mean()),
            "yaw_err_deg_mean": float(flat("appendix_refined_yaw_err_deg").mean()),
            "initial_s_median": statistics.median(r["appendix_refined_s"] for r in rows)}
    for key in ("tracking", "tracking_mse", "fast_tracking", "fast_tracking_mse"):
        figures = tracking_figures(records, who, key)
        if figures:
            out[key] = figures
    if "light_err_deg" in rows[0]:
        out["light_err_deg_mean"] = float(np.mean([r["light_err_deg"] for r in rows]))
        out["light_s_median"] = statistics.median(r["light_s"] for r in rows)
    return out


def labelled_figures(records: list[dict]) -> dict:
    """Ours from labelled masks, the oracle on its scenes and the speed ratios to it."""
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
    if "tracking_mse" in figures:   # the names for masks in the first frame only
        figures["first_mask_only"] = {
            "tracking_pos_err_cm_mean": figures["tracking_mse"]["pos_err_cm_mean"],
            "tracking_pushed_pos_err_cm_mean": figures["tracking_mse"]["pushed_pos_err_cm_mean"],
            "fast_tracking_pos_err_cm_mean":
                figures.get("fast_tracking_mse", {}).get("pos_err_cm_mean"),
            "light": "estimated"}
    return figures


PARTS = ("labelled", "unlabeled", "prior", "other_objects")
# Three catalogue objects besides the task's three, to show nothing is tuned to those: a box
# of other proportions, a tall bottle, and the bowl (round, concave).
OTHER_OBJECTS = ["004_sugar_box", "021_bleach_cleanser", "024_bowl"]
NEW_PART_KEYS = ("unlabeled", "prior", "other_objects")


def load_models(cache: Path, objects: list[str], preset: str) -> list[KiloOSF]:
    """The objects' models; a clear error naming the training command when one is missing."""
    try:
        return [KiloOSF.load(model_path(cache, n, preset), n) for n in objects]
    except ModelFileError as err:
        sys.exit(f"estimation: {err}\n  train them: train_kiloosf --preset {preset} "
                 f"--object <name> for each of {' '.join(objects)}")


def scene_records(store: Path, scenes: int, models, steps: int, wanted_of, objects, desc: str
                  ) -> list[dict]:
    """Every scene's record, the parts ``wanted_of(seed)`` it lacks run and saved."""
    store.mkdir(parents=True, exist_ok=True)
    records = []
    for seed in tqdm(range(scenes), desc=desc, unit="scene"):
        path = store / f"scene_{seed:03d}.json"
        record = json.loads(path.read_text()) if path.exists() else None
        if record is None or not wanted_of(seed) <= set(record):
            record = run_scene(seed, models, steps, wanted_of(seed), objects, record)
            atomic_write_json(path, record, indent=None)
        records.append(record)
    return records


def unlabeled_figures(records: list[dict]) -> dict:
    rows = [r["unlabeled"] for r in records if "unlabeled" in r]
    if not rows:
        return {}
    err = np.concatenate([r["pos_err_cm"] for r in rows])
    named = np.concatenate([r["named_right"] for r in rows])
    return {"scenes": len(rows), "pos_err_cm_mean": float(err.mean()),
            "pos_err_cm_max": float(err.max()),
            "yaw_err_deg_mean": float(np.mean(np.concatenate([r["yaw_err_deg"]
                                                              for r in rows]))),
            "identity_accuracy": float(named.mean()),
            "initial_s_median": statistics.median(r["s"] for r in rows),
            "initial_s_max": max(r["s"] for r in rows),
            "scenes_with_merged_blobs": sum(min(r["blobs_per_view"]) < len(r["named_right"])
                                            for r in rows)}


def prior_figures(records: list[dict]) -> dict:
    rows = [r["prior"] for r in records if "prior" in r]
    if not rows:
        return {}

    def mean(key):
        return float(np.mean(np.concatenate([r[key] for r in rows])))
    return {"scenes": len(rows), "pos_err_cm_mean": mean("pos_err_cm"),
            "pos_err_cm_max": float(np.max(np.concatenate([r["pos_err_cm"] for r in rows]))),
            "yaw_err_deg_mean": mean("yaw_err_deg"),
            "prior_pos_err_cm_mean": mean("prior_pos_err_cm"),
            "prior_yaw_err_deg_mean": mean("prior_yaw_err_deg"),
            "s_median": statistics.median(r["s"] for r in rows)}


def with_earlier_parts(figures: dict, notes: dict, parts: list[str], path: Path) -> dict:
    """A run of some ``--parts`` keeps the other parts' figures from the last JSON, each with
    the command and date of the run that measured it (``notes.runs``)."""
    try:
        earlier = json.loads(path.read_text())
    except (OSError, ValueError):
        return figures
    runs = earlier.get("notes", {}).get("runs", {})
    for part in PARTS:
        if part in parts:
            continue
        keys = [part] if part in NEW_PART_KEYS else [k for k in earlier.get("figures", {})
                                                      if k not in NEW_PART_KEYS]
        for k in keys:
            if k in earlier.get("figures", {}):
                figures[k] = earlier["figures"][k]
        if any(k in earlier.get("figures", {}) for k in keys):
            notes["runs"][part] = runs.get(part, {"command": earlier.get("command"),
                                                  "date": earlier.get("date")})
    return figures


def task_figures(args, models, store: Path, parts: list[str]) -> dict:
    """The parts run on the task's objects, their scenes shared (one record per scene)."""
    def wanted(seed):
        out = set()
        if "labelled" in parts:
            out |= {"ours", "oracle"} if seed < args.oracle_scenes else {"ours"}
        return out | {p for p in ("unlabeled", "prior") if p in parts}
    records = scene_records(store, args.scenes, models, args.steps, wanted, OBJECTS,
                            "estimation benchmark")
    figures = labelled_figures(records) if "labelled" in parts else {}
    if "unlabeled" in parts:
        figures["unlabeled"] = unlabeled_figures(records)
    if "prior" in parts:
        figures["prior"] = prior_figures(records)
    return figures


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scenes", type=int, default=20)
    parser.add_argument("--oracle-scenes", type=int, default=5)
    parser.add_argument("--steps", type=int, default=10)
    parser.add_argument("--preset", default="full")
    parser.add_argument("--parts", nargs="+", choices=PARTS, default=list(PARTS),
                        help="labelled: the labelled-mask figures with the oracle beside them; "
                             "unlabeled: from background masks without names; prior: from a "
                             "detector's poses; other_objects: the labelled-mask figures on "
                             f"{', '.join(OTHER_OBJECTS)}")
    args = parser.parse_args()
    cache = default_cache_dir()
    searches = {"initial": INITIAL_START, "appendix_initial": INITIAL_MASKS,
                "refine": REFINE_MASKS, "tracking": TRACKING_ON_TABLE,
                "tracking_mse": TRACKING_APPEARANCE, "prior": REAL_FROM_PRIOR}

    def settings_of(objects):
        return {"preset": args.preset, "steps": args.steps, "size": SIZE, "objects": objects,
                "searches": {k: asdict(v) for k, v in searches.items()},
                "code": code_digest(CODE),
                "models": [file_digest(model_path(cache, n, args.preset)) for n in objects]}

    figures: dict = {}
    run = {"command": " ".join([Path(sys.executable).name, *sys.argv]),
           "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
    notes_runs = {part: run for part in args.parts}
    stores = {}
    task_parts = [p for p in args.parts if p != "other_objects"]
    if task_parts:
        store = cache / "benchmarks" / "estimation" / settings_key(settings_of(OBJECTS))
        stores["task_objects"] = str(store)
        figures.update(task_figures(args, load_models(cache, OBJECTS, args.preset), store,
                                    task_parts))
    if "other_objects" in args.parts:
        others = load_models(cache, OTHER_OBJECTS, args.preset)
        store = (cache / "benchmarks" / "estimation"
                 / settings_key(settings_of(OTHER_OBJECTS)))
        stores["other_objects"] = str(store)
        records = scene_records(store, args.scenes, others, args.steps, lambda seed: {"ours"},
                                OTHER_OBJECTS, "estimation benchmark, other objects")
        figures["other_objects"] = {"objects": OTHER_OBJECTS, **summarise(records, "ours")}
    notes = {"runs": notes_runs}
    figures = with_earlier_parts(figures, notes, args.parts, RESULTS_FILE)
    write_results("estimation", figures, notes={
        **notes, "stores": stores,
        "prior_off": f"{PRIOR_OFF_M * 100:.0f} cm in a direction drawn per object and "
                     f"{PRIOR_OFF_DEG:.0f} degrees either way",
        "targets": {"pos_err_cm_mean": "<= 1.0", "yaw_err_deg_mean": "<= 5",
                    "initial_s_median": "<= 60 (issue 18: <= 10 at <= 0.35 cm, 4.5 deg)",
                    "tracking.pos_err_cm_mean": "<= 1.0", "tracking.s_median": "<= 2",
                    "tracking_mse.pos_err_cm_mean": "<= 1.5", "tracking_mse.s_median": "<= 30",
                    "light_err_deg_mean": "<= 10",
                    "unlabeled.pos_err_cm_mean": "<= 1.0",
                    "unlabeled.identity_accuracy": "1.0",
                    "unlabeled.initial_s_median": "<= 30",
                    "first_mask_only.tracking_pos_err_cm_mean": "<= 1.5",
                    "prior.pos_err_cm_mean": "<= 0.5"},
        "searches": {k: asdict(v) for k, v in searches.items()},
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
                        "empty-table capture, MSE over the whole image; first_mask_only "
                        "repeats its figures under the issue's names",
        "unlabeled": "the first estimate from background masks at the cameras' native size "
                     "with shadows, the pusher's silhouette left out, blobs without names "
                     "(the node's identification, initial search and refinement, timed "
                     "whole); identity_accuracy: objects whose estimate lies nearest their own "
                     "true position",
        "prior": "the Tracker's prior search (REAL_FROM_PRIOR) then its refinement, from a "
                 "detector's poses this far off (prior_off), labelled masks",
        "other_objects": "the labelled-mask figures (initial estimate, tracking with masks) on "
                         "scenes of other catalogue objects; no light search, no appendix "
                         "stage, no appearance tracking"})


if __name__ == "__main__":
    main()
