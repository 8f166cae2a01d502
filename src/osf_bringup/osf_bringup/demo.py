"""What push_demo needs apart from ROS: the dynamics it plans with, the goal it pushes to, and
the top view it draws of the episode."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from osf_planner.propnet.model import DynamicsFileError, PropNetDynamics, model_path
from osf_planner.propnet.training import PRESETS, train_dynamics
from osf_sim_bridge.catalogue import object_spec
from osf_sim_bridge.scenes import sample_scene
from osf_sim_bridge.world import World

GOAL_SEED_OFFSET = 10_000   # the goal's scene seed, apart from the start's


def choose_dynamics(cache: Path) -> Path:
    """The cached full dynamics, else the quick ones; trains the quick preset when neither
    loads (a stale or damaged file is reported, not used)."""
    for preset in ("full", "quick"):
        try:
            PropNetDynamics.load(model_path(cache, preset))
            return model_path(cache, preset)
        except DynamicsFileError as err:
            if model_path(cache, preset).is_file():
                print(f"push_demo: {err}", flush=True)
    print("push_demo: no usable trained dynamics in the cache; training the quick preset "
          "(about 2 minutes)", flush=True)
    train_dynamics(PRESETS["quick"], cache)
    return model_path(cache, "quick")


def goal_arrangement(seed: int, names: list[str]) -> np.ndarray:
    """Settled goal poses (N, 7), drawn independently of the start scene of ``seed``."""
    with World() as world:
        layout = sample_scene(np.random.default_rng(seed + GOAL_SEED_OFFSET),
                              [object_spec(n) for n in names])
        world.reset(names, layout.poses)
        return world.object_poses()


def top_view(path: Path, names, start, goal, final, pusher, size: int = 600,
             extent: float = 0.3) -> None:
    """Top view of the table: goal (hollow), start (grey), final (filled), pusher path."""
    img = np.full((size, size, 3), 255, np.uint8)

    def px(xy):
        return (int(round((xy[0] + extent) / (2 * extent) * (size - 1))),
                int(round((extent - xy[1]) / (2 * extent) * (size - 1))))

    for k in range(-3, 4):
        c = k * 0.1
        cv2.line(img, px((c, -extent)), px((c, extent)), (235, 235, 235), 1)
        cv2.line(img, px((-extent, c)), px((extent, c)), (235, 235, 235), 1)
    colours = [(40, 40, 220), (40, 160, 40), (220, 120, 30), (160, 40, 160)]
    for i in range(1, len(pusher)):
        cv2.line(img, px(pusher[i - 1]), px(pusher[i]), (120, 120, 120), 1, cv2.LINE_AA)
    for k, name in enumerate(names):
        colour = colours[k % len(colours)]
        cv2.circle(img, px(start[k]), 6, (170, 170, 170), -1, cv2.LINE_AA)
        cv2.circle(img, px(goal[k]), 11, colour, 2, cv2.LINE_AA)
        cv2.circle(img, px(final[k]), 6, colour, -1, cv2.LINE_AA)
        cv2.line(img, px(start[k]), px(final[k]), (170, 170, 170), 1, cv2.LINE_AA)
        cv2.putText(img, name, (10, 20 + 18 * k), cv2.FONT_HERSHEY_SIMPLEX, 0.5, colour, 1,
                    cv2.LINE_AA)
    cv2.putText(img, "grey: start, ring: goal, dot: final, line: pusher", (10, size - 12),
                cv2.FONT_HERSHEY_SIMPLEX, 0.45, (90, 90, 90), 1, cv2.LINE_AA)
    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), img):
        raise OSError(f"could not write {path}")
