"""The whole calibration: images of the board in -> every camera's intrinsics and metric
table-from-camera pose out (appendix section 6), written atomically.

A folder holds one image per rig camera, named after it (``cam0.png``, ...), taken with the
board on the table, plus any extra views (any other name) that help COLMAP. Two routes:
- ``pnp``: each rig camera's pose by PnP on the board alone;
- ``sfm`` (the paper's): COLMAP's relative poses over every image, made metric by the
  similarity that carries the PnP-solved cameras onto their PnP poses; a camera that sees too
  little of the board still gets its pose from the reconstruction.
Everything is computed before anything is written, so a failure leaves the old file untouched.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from osf_interfaces.arrays import CameraArrays, Intrinsics
from osf_interfaces.calibration_file import (
    CalibrationFileError,
    load_calibration,
    save_calibration,
)
from osf_perception.calibration.align import AlignmentError, fit_similarity
from osf_perception.calibration.board import CharucoTarget, TargetError
from osf_perception.calibration.intrinsics import IntrinsicsError, calibrate_intrinsics
from osf_perception.calibration.pnp import (
    PnPError,
    extrinsics_from_camera_pose,
    reprojection_rms_px,
    solve_pnp,
)
from osf_perception.calibration.sfm import SfMError, image_files, reconstruct

ROUTES = ("pnp", "sfm")


class CalibrationError(RuntimeError):
    """The calibration cannot be made from these images; the text says which and why."""


@dataclass
class CalibrationSettings:
    target: CharucoTarget = field(default_factory=CharucoTarget)
    route: str = "sfm"
    min_registered: int = 3
    min_pnp_inliers: int = 6
    max_pnp_rms_px: float = 2.0
    threads: int = 2
    seed: int = 0

    def __post_init__(self):
        if self.route not in ROUTES:
            raise ValueError(f"route must be one of {ROUTES}, got {self.route!r}")


@dataclass
class CalibrationResult:
    cameras: list[CameraArrays]
    report: dict     # per camera: how its pose was found, PnP inliers, reprojection RMS; SfM


def read_images(folder: Path) -> dict[str, np.ndarray]:
    """Every image of ``folder`` as RGB by file name; a file that does not decode is an error."""
    folder = Path(folder)
    if not folder.is_dir():
        raise CalibrationError(f"image folder {folder} does not exist")
    images = {}
    for path in image_files(folder):
        bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if bgr is None:
            raise CalibrationError(f"image {path} is corrupt or not an image")
        images[path.name] = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
    if not images:
        raise CalibrationError(f"image folder {folder} holds no images")
    return images


def _rig_image(images: dict[str, np.ndarray], name: str, folder: Path) -> str:
    for file in images:
        if Path(file).stem == name:
            return file
    raise CalibrationError(f"no image of camera {name!r} in {folder} (expected {name}.png)")


def board_rms_px(target: CharucoTarget, image: np.ndarray, intrinsics: Intrinsics,
                 table_from_camera: np.ndarray) -> float:
    """Reprojection RMS of the board's corners under a pose (-1 when the board is not seen)."""
    try:
        det = target.detect(image)
    except TargetError:
        return -1.0
    return reprojection_rms_px(det.table_points, det.image_points, intrinsics,
                               *extrinsics_from_camera_pose(table_from_camera))


def _check_sizes(rig, images, files) -> None:
    for name, intr in rig:
        shape = images[files[name]].shape[:2]
        if intr is not None and shape != (intr.height, intr.width):
            raise CalibrationError(f"camera {name}: image {files[name]} is {shape[1]}x"
                                   f"{shape[0]}, its intrinsics are for "
                                   f"{intr.width}x{intr.height}")


def _sfm(folder: Path, intrinsics: dict, s: CalibrationSettings, report: dict):
    """COLMAP's reconstruction, and every camera's intrinsics (COLMAP's where none given)."""
    known = [i for i in intrinsics.values() if i is not None]
    shared = known[0] if known and all(np.allclose(i.k, known[0].k) and
                                       np.allclose(i.d, 0) for i in known) else None
    try:
        recon = reconstruct(folder, shared, s.min_registered, s.threads, s.seed)
    except SfMError as err:
        raise CalibrationError(str(err)) from None
    report["sfm"] = {"registered": len(recon.world_from_camera), "images": recon.images,
                     "points": recon.points, "reprojection_px": recon.reprojection_px}
    return recon, {n: i if i is not None else recon.intrinsics for n, i in intrinsics.items()}


def _board_poses(rig, images, files, intrinsics, s: CalibrationSettings):
    """PnP on the board in each camera: (solved results, failure reasons) by camera."""
    solved, failures = {}, {}
    for name, _ in rig:
        try:
            det = s.target.detect(images[files[name]], f"camera {name} ({files[name]})")
            solved[name] = solve_pnp(det.table_points, det.image_points, intrinsics[name],
                                     s.min_pnp_inliers, s.max_pnp_rms_px, where=f"camera {name}")
        except (TargetError, PnPError) as err:
            failures[name] = str(err)
    return solved, failures


def _aligned_sfm_poses(rig, files, recon, solved, failures, report) -> dict:
    """COLMAP's cameras moved onto the table by the similarity that fits the PnP poses."""
    both = [n for n in solved if files[n] in recon.world_from_camera]
    try:
        sim = fit_similarity([recon.world_from_camera[files[n]] for n in both],
                             [solved[n].table_from_camera for n in both])
    except AlignmentError as err:
        raise CalibrationError(f"{err} ({'; '.join(failures.values())})") from None
    report["sfm"]["scale"] = sim.scale
    return {name: sim.apply_pose(recon.world_from_camera[files[name]])
            for name, _ in rig if files[name] in recon.world_from_camera}


def calibrate(folder: str | Path, rig: list[tuple[str, Intrinsics | None]],
              settings: CalibrationSettings | None = None) -> CalibrationResult:
    """Calibrate the rig cameras ``rig`` [(name, intrinsics or None)] from ``folder``. A
    camera without intrinsics takes COLMAP's estimate (the sfm route only)."""
    s = settings or CalibrationSettings()
    folder = Path(folder)
    t0 = time.perf_counter()
    images = read_images(folder)
    files = {name: _rig_image(images, name, folder) for name, _ in rig}
    _check_sizes(rig, images, files)
    intrinsics = dict(rig)
    report: dict = {"route": s.route, "cameras": {}}
    recon = None
    if s.route == "sfm":
        recon, intrinsics = _sfm(folder, intrinsics, s, report)
    elif any(i is None for i in intrinsics.values()):
        missing = [n for n, i in intrinsics.items() if i is None]
        raise CalibrationError(f"the pnp route needs intrinsics for {', '.join(missing)}")
    solved, failures = _board_poses(rig, images, files, intrinsics, s)
    if recon is None:
        poses = {name: r.table_from_camera for name, r in solved.items()}
    else:
        poses = _aligned_sfm_poses(rig, files, recon, solved, failures, report)
    missing = [name for name, _ in rig if name not in poses]
    if missing:
        reasons = [failures.get(n, f"camera {n}: not registered by COLMAP") for n in missing]
        raise CalibrationError("no pose for " + ", ".join(missing) + ": " + "; ".join(reasons))
    cameras = []
    for name, _ in rig:
        rms = board_rms_px(s.target, images[files[name]], intrinsics[name], poses[name])
        cameras.append(CameraArrays(name, intrinsics[name], poses[name], rms))
        report["cameras"][name] = {
            "pose_from": "pnp" if recon is None else "sfm+pnp",
            "pnp_inliers": solved[name].inliers if name in solved else 0,
            "pnp_error": failures.get(name, ""), "reprojection_px": rms}
    report["seconds"] = time.perf_counter() - t0
    return CalibrationResult(cameras, report)


def write_calibration(path: str | Path, result: CalibrationResult, source: str) -> None:
    """Save atomically (a failed write leaves the previous file whole)."""
    lines = [f"Written by the osf-push calibrator from {source}, route {result.report['route']}."]
    for name, cam in result.report["cameras"].items():
        lines.append(f"{name}: pose from {cam['pose_from']}, board reprojection "
                     f"{cam['reprojection_px']:.2f} px")
    save_calibration(path, result.cameras, "\n".join(lines))


def main(argv=None) -> int:
    """Console script ``calibrate_cameras``."""
    p = argparse.ArgumentParser(description="Calibrate the camera rig from board images: "
                                "intrinsics, then every camera's pose on the table.")
    p.add_argument("--images", required=True, help="folder with <camera>.png per rig camera "
                   "(board on the table) and any extra views")
    p.add_argument("--output", required=True, help="calibration file to write (atomically)")
    p.add_argument("--cameras", nargs="+", default=["cam0", "cam1", "cam2"])
    p.add_argument("--route", choices=ROUTES, default="sfm")
    p.add_argument("--intrinsics", help="calibration file whose intrinsics the cameras keep")
    p.add_argument("--intrinsics-series", help="folder of board views from one camera model: "
                   "intrinsics by cv2.calibrateCamera, shared by every rig camera")
    p.add_argument("--board-pose", nargs=7, type=float, metavar="V",
                   help="table_from_board x y z qx qy qz qw (default: face up at the centre)")
    p.add_argument("--squares", nargs=2, type=int, default=[7, 5], metavar=("X", "Y"))
    p.add_argument("--square", type=float, default=0.04, help="square side, metres")
    p.add_argument("--marker", type=float, default=0.03, help="marker side, metres")
    p.add_argument("--dictionary", default="DICT_5X5_100")
    p.add_argument("--threads", type=int, default=2)
    args = p.parse_args(argv)
    try:
        target = CharucoTarget(*args.squares, args.square, args.marker, args.dictionary,
                               tuple(args.board_pose or CharucoTarget().table_from_board))
        rig: list[tuple[str, Intrinsics | None]] = [(n, None) for n in args.cameras]
        if args.intrinsics:
            known = {c.name: c.intrinsics for c in load_calibration(args.intrinsics)}
            missing = [n for n in args.cameras if n not in known]
            if missing:
                raise CalibrationError(f"{args.intrinsics} has no intrinsics for "
                                       f"{', '.join(missing)}")
            rig = [(n, known[n]) for n in args.cameras]
        elif args.intrinsics_series:
            views = list(read_images(Path(args.intrinsics_series)).values())
            intr, rms = calibrate_intrinsics(views, target)
            print(f"calibrate_cameras: intrinsics from {len(views)} views, {rms:.3f} px RMS")
            rig = [(n, intr) for n in args.cameras]
        result = calibrate(args.images, rig, CalibrationSettings(target, args.route,
                                                                 threads=args.threads))
        write_calibration(args.output, result, args.images)
    except (CalibrationError, CalibrationFileError, IntrinsicsError, ValueError) as err:
        print(f"calibrate_cameras: {err}", file=sys.stderr)
        return 2
    print(f"calibrate_cameras: wrote {args.output}")
    print(json.dumps(result.report, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
