"""What push_demo needs apart from ROS: the models it estimates and plans with, the goal it
pushes to, and the pictures it draws of the episode."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from osf_bringup.weights import install_shipped
from osf_perception.kiloosf.model import KiloOSF, ModelFileError
from osf_perception.kiloosf.model import model_path as kiloosf_path
from osf_perception.kiloosf.training import PRESETS as KILOOSF_PRESETS
from osf_perception.kiloosf.training import train_object
from osf_planner.propnet.model import DynamicsFileError, PropNetDynamics, model_path
from osf_planner.propnet.training import PRESETS, train_dynamics
from osf_sim_bridge.catalogue import object_spec
from osf_sim_bridge.scenes import sample_scene
from osf_sim_bridge.world import World

GOAL_SEED_OFFSET = 10_000   # the goal's scene seed, apart from the start's


def _log(message: str) -> None:
    print(f"push_demo: {message}", flush=True)


def choose_dynamics(cache: Path, weights_dir: Path | None = None) -> Path:
    """The cached full dynamics (the shipped ones installed where the cache has none), else
    the quick ones; trains the quick preset when neither loads (a stale or damaged file is
    reported, not used)."""
    install_shipped(cache, weights_dir, lambda m: m.kind == "dynamics", _log)
    for preset in ("full", "quick"):
        try:
            PropNetDynamics.load(model_path(cache, preset))
            return model_path(cache, preset)
        except DynamicsFileError as err:
            if model_path(cache, preset).is_file():
                _log(str(err))
    print("push_demo: no usable trained dynamics in the cache; training the quick preset "
          "(about 2 minutes)", flush=True)
    train_dynamics(PRESETS["quick"], cache)
    return model_path(cache, "quick")


def choose_kiloosf(cache: Path, names: list[str], weights_dir: Path | None = None) -> str:
    """The preset of KiloOSF models to estimate with: full when every object has one (shipped
    ones installed where the cache has none), else quick, training the quick models that are
    missing or unreadable."""
    install_shipped(cache, weights_dir, lambda m: m.kind == "kiloosf" and m.object in names,
                    _log)

    def usable(name, preset):
        try:
            KiloOSF.load(kiloosf_path(cache, name, preset), name)
            return True
        except ModelFileError as err:
            if kiloosf_path(cache, name, preset).is_file():
                _log(str(err))
            return False

    if all(usable(n, "full") for n in names):
        return "full"
    for name in names:
        if not usable(name, "quick"):
            print(f"push_demo: training the quick KiloOSF model of {name} (about 1.5 "
                  "minutes)", flush=True)
            train_object(name, KILOOSF_PRESETS["quick"], cache)
    return "quick"


def goal_arrangement(seed: int, names: list[str]) -> np.ndarray:
    """Settled goal poses (N, 7), drawn independently of the start scene of ``seed``."""
    with World() as world:
        layout = sample_scene(np.random.default_rng(seed + GOAL_SEED_OFFSET),
                              [object_spec(n) for n in names])
        world.reset(names, layout.poses)
        return world.object_poses()


def footprint(pose, bbox_min, bbox_max) -> np.ndarray:
    """(4, 2) table-frame corners of an object's box seen from above."""
    lo, hi = np.asarray(bbox_min), np.asarray(bbox_max)
    corners = np.array([[lo[0], lo[1], 0], [hi[0], lo[1], 0], [hi[0], hi[1], 0],
                        [lo[0], hi[1], 0]])
    return (Rotation.from_quat(pose[3:]).apply(corners) + pose[:3])[:, :2]


class _TablePicture:
    """A top view of the table, ``extent`` metres each side of its centre, in pixels."""

    def __init__(self, size: int, extent: float):
        self.size, self.extent = size, extent
        self.img = np.full((size, size, 3), 255, np.uint8)
        for k in range(-3, 4):
            c = k * 0.1
            cv2.line(self.img, self.px((c, -extent)), self.px((c, extent)), (235, 235, 235), 1)
            cv2.line(self.img, self.px((-extent, c)), self.px((extent, c)), (235, 235, 235), 1)

    def px(self, xy) -> tuple[int, int]:
        s, e = self.size - 1, self.extent
        return int(round((xy[0] + e) / (2 * e) * s)), int(round((e - xy[1]) / (2 * e) * s))

    def outline(self, pose, lo, hi) -> np.ndarray:
        return np.array([self.px(c) for c in footprint(pose, lo, hi)], np.int32)


COLOURS = [(40, 40, 220), (40, 160, 40), (220, 120, 30), (160, 40, 160)]


def top_view(path: Path, names, start, goal, final, pusher, bbox_min, bbox_max,
             estimate=None, pusher_radius: float = 0.01, size: int = 600,
             extent: float = 0.3) -> None:
    """Top view of the table, poses (N, 7): each object's outline at its goal (thick), start
    (grey) and end (filled; the estimate's end in black over it, when given), and the pusher's
    path and end."""
    pic = _TablePicture(size, extent)
    img = pic.img
    for k, name in enumerate(names):
        colour = COLOURS[k % len(COLOURS)]
        pale = tuple(int(255 - (255 - c) * 0.35) for c in colour)
        lo, hi = bbox_min[k], bbox_max[k]
        cv2.polylines(img, [pic.outline(start[k], lo, hi)], True, (170, 170, 170), 1,
                      cv2.LINE_AA)
        cv2.fillPoly(img, [pic.outline(final[k], lo, hi)], pale, cv2.LINE_AA)
        cv2.polylines(img, [pic.outline(goal[k], lo, hi)], True, colour, 2, cv2.LINE_AA)
        if estimate is not None:
            cv2.polylines(img, [pic.outline(estimate[k], lo, hi)], True, (0, 0, 0), 1,
                          cv2.LINE_AA)
        cv2.line(img, pic.px(start[k][:2]), pic.px(final[k][:2]), (170, 170, 170), 1,
                 cv2.LINE_AA)
        cv2.putText(img, name, (10, 20 + 18 * k), cv2.FONT_HERSHEY_SIMPLEX, 0.5, colour, 1,
                    cv2.LINE_AA)
    path_px = np.array([pic.px(p) for p in pusher], np.int32).reshape(-1, 1, 2)
    cv2.polylines(img, [path_px], False, (90, 90, 90), 1, cv2.LINE_AA)
    if len(pusher):
        r = max(2, int(round(pusher_radius / (2 * extent) * (size - 1))))
        cv2.circle(img, pic.px(pusher[-1]), r, (30, 30, 30), -1, cv2.LINE_AA)
    legend = "grey: start, thick: goal, filled: end, dark dot: pusher" + (
        ", black: estimate" if estimate is not None else "")
    cv2.putText(img, legend, (10, size - 12), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (90, 90, 90), 1,
                cv2.LINE_AA)
    write_png(path, img)


def write_png(path: Path, rgb_or_bgr: np.ndarray) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), rgb_or_bgr):
        raise OSError(f"could not write {path}")
