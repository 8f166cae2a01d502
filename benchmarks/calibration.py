"""Camera calibration on a fixed rendered scene, against the true cameras.

The scene (seed 0): the simulated table under a textured cloth, the ChArUco board face up at the
centre, three objects; the three rig cameras of calib/sim_default.yaml and six extra views. Per
pixel-noise level (0, 0.5, 1 px of Gaussian noise on the detected board corners, DRAWS seeded
draws per level above 0, each figure their mean with the standard deviation under ``*_std``):
- pnp: each rig camera's pose by PnP on its (noisy) board corners;
- sfm: COLMAP's reconstruction of all nine images (its own features; the noise does not reach
  them) made metric by the similarity onto those noisy PnP poses: the paper's route.
Errors are means over the three rig cameras; reproj_err_px is the board's reprojection RMS
under the sfm poses. sfm_colmap_intrinsics: the sfm route given no intrinsics (COLMAP's own
estimate, noise 0). runtime_s times the whole calibrate() call of each route at noise 0 (the
pnp route is the peer: speed_ratio_sfm_vs_pnp).
Usage: source tools/env.sh && python benchmarks/calibration.py
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation
from tqdm import tqdm

from osf_interfaces.calibration_file import load_calibration
from osf_perception.calibration.align import fit_similarity
from osf_perception.calibration.board import CharucoTarget
from osf_perception.calibration.calibrate import (
    CalibrationSettings,
    board_rms_px,
    calibrate,
    read_images,
)
from osf_perception.calibration.pnp import solve_pnp
from osf_perception.calibration.sfm import reconstruct
from osf_sim_bridge.calibration_scene import build_scene, extra_views, shoot
from osf_sim_bridge.camera import SimCamera
from osf_sim_bridge.world import World

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import write_results  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
NOISE_PX = (0.0, 0.5, 1.0)
DRAWS = 20  # per noise level above 0: one draw is one sample, and single ones were not monotonic


def errors(estimate: np.ndarray, truth: np.ndarray) -> tuple[float, float]:
    mm = 1000 * float(np.linalg.norm(estimate[:3] - truth[:3]))
    turn = Rotation.from_quat(estimate[3:]).inv() * Rotation.from_quat(truth[3:])
    return mm, float(np.degrees(turn.magnitude()))


def one_draw(rig, target, detections, recon, images, truth, noise: float, rng) -> dict:
    """Both routes' errors (means over the rig cameras) for one draw of corner noise."""
    pnp = {}
    for cam in rig:
        det = detections[cam.name]
        noisy = det.image_points + rng.normal(0.0, noise, det.image_points.shape)
        pnp[cam.name] = solve_pnp(det.table_points, noisy, cam.intrinsics,
                                  max_rms_px=5.0).table_from_camera
    sim = fit_similarity([recon.world_from_camera[f"{c.name}.png"] for c in rig],
                         [pnp[c.name] for c in rig])
    sfm = {c.name: sim.apply_pose(recon.world_from_camera[f"{c.name}.png"]) for c in rig}
    out = {}
    for route, poses in (("pnp", pnp), ("sfm", sfm)):
        errs = np.array([errors(poses[c.name], truth[c.name]) for c in rig])
        out[f"{route}_pos_err_mm"] = float(errs[:, 0].mean())
        out[f"{route}_rot_err_deg"] = float(errs[:, 1].mean())
    out["reproj_err_px"] = float(np.mean([
        board_rms_px(target, images[f"{c.name}.png"], c.intrinsics, sfm[c.name]) for c in rig]))
    return out


def main() -> None:
    rig = load_calibration(REPO / "calib" / "sim_default.yaml")
    target = CharucoTarget()
    with tempfile.TemporaryDirectory(prefix="osf-calibration-bench-") as tmp:
        folder = Path(tmp)
        with World() as world:
            build_scene(world, target.image(), target.size, np.array(target.table_from_board))
            truth = shoot(world, [SimCamera.from_calibration(c) for c in rig]
                          + extra_views(6, rig[0].intrinsics), folder)
        pairs = [(c.name, c.intrinsics) for c in rig]
        runtime = {}
        for route in tqdm(("pnp", "sfm"), desc="calibrate() per route"):
            t = time.perf_counter()
            calibrate(folder, pairs, CalibrationSettings(route=route))
            runtime[route] = time.perf_counter() - t
        # The sfm route with no intrinsics given: COLMAP's own estimate of the camera.
        own = calibrate(folder, [(c.name, None) for c in rig], CalibrationSettings(route="sfm"))
        own_errs = np.array([errors(c.table_from_camera, truth[c.name]) for c in own.cameras])
        own_focal = float(own.cameras[0].intrinsics.k[0, 0])
        images = read_images(folder)
        recon = reconstruct(folder, rig[0].intrinsics)
        detections = {c.name: target.detect(images[f"{c.name}.png"], c.name) for c in rig}
        names = ("pnp_pos_err_mm", "pnp_rot_err_deg", "sfm_pos_err_mm", "sfm_rot_err_deg",
                 "reproj_err_px")
        figures = {f"{k}{std}": {} for k in names for std in ("", "_std")}
        rng = np.random.default_rng(0)
        for noise in tqdm(NOISE_PX, desc="noise levels"):
            draws = {k: [] for k in names}
            for _ in range(DRAWS if noise > 0 else 1):
                for k, v in one_draw(rig, target, detections, recon, images, truth, noise,
                                     rng).items():
                    draws[k].append(v)
            key = f"{noise:g}"
            for k, values in draws.items():
                figures[k][key] = float(np.mean(values))
                figures[f"{k}_std"][key] = float(np.std(values, ddof=1)) if len(values) > 1 \
                    else 0.0
    figures["runtime_s"] = runtime["sfm"]
    figures["runtime_s_pnp"] = runtime["pnp"]
    figures["speed_ratio_sfm_vs_pnp"] = runtime["sfm"] / runtime["pnp"]
    figures["sfm_colmap_intrinsics"] = {"pos_err_mm": float(own_errs[:, 0].mean()),
                                        "rot_err_deg": float(own_errs[:, 1].mean()),
                                        "focal_px": own_focal,
                                        "true_focal_px": float(rig[0].intrinsics.k[0, 0])}
    figures["sfm_registered"] = len(recon.world_from_camera)
    figures["sfm_points"] = recon.points
    write_results("calibration", figures, notes={
        "targets (tests)": "pnp within 5 mm and 0.5 deg, sfm within 10 mm and 1 deg",
        "scene": "seed 0: cloth, ChArUco 7x5 x 40 mm at the centre, 3 objects; 3 rig cameras "
                 "(calib/sim_default.yaml, 640x480) + 6 extra views",
        "noise": "Gaussian, on the detected board corners (PnP input); COLMAP's own features "
                 "are the images' and see no noise",
        "keys": "per noise level in px; *_std: standard deviation over the draws",
        "draws_per_level": {f"{n:g}": (DRAWS if n > 0 else 1) for n in NOISE_PX}})


if __name__ == "__main__":
    main()
