"""Simulated calibration shoots: the table under a textured cloth with a printed board on it and
a few objects, seen by the rig cameras and by extra views around it, written as an image folder
the calibrator reads. The true poses are the cameras' own, so calibrations can be checked."""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np

from osf_interfaces.arrays import Intrinsics
from osf_sim_bridge.camera import Light, SimCamera, look_at_pose
from osf_sim_bridge.webcam import WebcamConfig, still_picture
from osf_sim_bridge.world import World

CLOTH_SIZE = (1.2, 1.0)   # metres: the table top


def cloth_image(seed: int, pixels_per_metre: float = 1200.0) -> np.ndarray:
    """A blotchy random print: texture everywhere, so features match between views."""
    rng = np.random.default_rng(seed)
    w, h = (round(s * pixels_per_metre) for s in CLOTH_SIZE)
    coarse = rng.integers(0, 256, (h // 8, w // 8, 3), dtype=np.uint8)
    return cv2.resize(coarse, (w, h), interpolation=cv2.INTER_CUBIC)


def build_scene(world: World, board_image: np.ndarray, board_size: tuple[float, float],
                table_from_board: np.ndarray, seed: int = 0) -> None:
    """Cloth, board and three objects (beside the board) in ``world``, settled."""
    cloth_pose = np.array([-CLOTH_SIZE[0] / 2, CLOTH_SIZE[1] / 2, 0.0002, 1.0, 0.0, 0.0, 0.0])
    world.add_decal(cloth_image(seed), CLOTH_SIZE, cloth_pose)
    world.add_decal(board_image, board_size, table_from_board)
    names = ["003_cracker_box", "006_mustard_bottle", "010_potted_meat_can"]
    poses = np.array([[0.26, 0.12, 0.12, 0, 0, 0, 1], [-0.26, 0.10, 0.10, 0, 0, 0, 1],
                      [0.0, 0.24, 0.06, 0, 0, 0, 1]], dtype=float)
    world.reset(names, poses, settle_steps=240)


def extra_views(count: int, intrinsics: Intrinsics, seed: int = 0) -> list[SimCamera]:
    """Views from a ring in front of and beside the table, as a hand-held camera would take."""
    rng = np.random.default_rng(seed)
    views = []
    for k in range(count):
        azimuth = np.radians(-90 + np.interp(k, [0, max(count - 1, 1)], [-80, 80]))
        radius, height = rng.uniform(0.5, 0.65), rng.uniform(0.35, 0.5)
        eye = [radius * np.cos(azimuth), radius * np.sin(azimuth), height]
        target = [*rng.uniform(-0.05, 0.05, 2), 0.02]
        views.append(SimCamera(f"extra_{k}", intrinsics, look_at_pose(eye, target)))
    return views


def board_views(count: int, intrinsics: Intrinsics, seed: int = 0) -> list[SimCamera]:
    """Close views of the table centre from all around, steep and shallow: the spread of tilts
    an intrinsics calibration needs (a focal length is only seen through perspective)."""
    rng = np.random.default_rng(seed)
    views = []
    for k in range(count):
        azimuth = 2 * np.pi * k / count + rng.uniform(-0.3, 0.3)
        elevation = np.radians(rng.uniform(35, 75))
        distance = rng.uniform(0.35, 0.5)
        eye = distance * np.array([np.cos(azimuth) * np.cos(elevation),
                                   np.sin(azimuth) * np.cos(elevation), np.sin(elevation)])
        target = [*rng.uniform(-0.04, 0.04, 2), 0.0]
        views.append(SimCamera(f"board_{k}", intrinsics, look_at_pose(eye, target)))
    return views


def shoot(world: World, cameras: list[SimCamera], folder: str | Path,
          light: Light | None = None, webcam: WebcamConfig | None = None
          ) -> dict[str, np.ndarray]:
    """Render every camera, in order, into ``folder``/<name>.png, each picture whole when it
    appears (written aside, then renamed), through ``webcam``'s noise and drifts if given (the
    board's corners are then found as noisily as a webcam's); their true table-from-camera
    poses."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    for cam in cameras:
        rgb = world.render(cam, light or Light()).rgb
        if webcam is not None:
            rgb = still_picture(cam.name, webcam, rgb)
        aside = folder / f".{cam.name}.tmp.png"
        cv2.imwrite(str(aside), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
        os.replace(aside, folder / f"{cam.name}.png")
    return {cam.name: np.asarray(cam.table_from_camera, dtype=float) for cam in cameras}


def calibration_shoot(rig: list[SimCamera], folder: str | Path, board_image: np.ndarray,
                      board_size: tuple[float, float], table_from_board, extra: int = 6,
                      seed: int = 0, light: Light | None = None,
                      webcam: WebcamConfig | None = None) -> dict[str, np.ndarray]:
    """What a person calibrating the rig takes: the board on the table, ``extra`` hand-held
    views for COLMAP, then each rig camera's picture (last, so a calibrator waiting for the rig
    cameras' pictures finds the rest there); the true poses."""
    with World() as world:
        build_scene(world, board_image, board_size, np.asarray(table_from_board, dtype=float),
                    seed)
        return shoot(world, extra_views(extra, rig[0].intrinsics, seed) + list(rig), folder,
                     light, webcam)
