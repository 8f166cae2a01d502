"""The project's camera calibration file: read, check, and write atomically.

One YAML file describes a camera rig: per camera the intrinsics in the fields of ROS's
camera_calibration_parsers (so a file from the ROS camera calibrator pastes in), plus the
table-from-camera pose of its OpenCV optical frame. ``calib/README.md`` documents the format.
Writing goes to a temporary file that is then renamed over the old one, so a failed calibration
never destroys the previous file.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from osf_common.atomic import atomic_write_text
from osf_interfaces.arrays import (
    TABLE_FRAME,
    CameraArrays,
    ConversionError,
    Intrinsics,
    checked_pose,
)

FORMAT_VERSION = 1


class CalibrationFileError(ValueError):
    """A calibration file that is missing or malformed; the text names the file and the field."""


def _matrix(entry: dict, key: str, rows: int, cols: int | None, where: str) -> np.ndarray:
    try:
        block = entry[key]
        data = np.asarray(block["data"], dtype=np.float64)
        if cols is None:
            cols = int(block["cols"])
        if int(block["rows"]) != rows or int(block["cols"]) != cols or data.size != rows * cols:
            raise ValueError(f"expected {rows}x{cols} with {rows * cols} values")
    except KeyError as err:
        raise CalibrationFileError(f"{where}: missing field {err}") from None
    except (TypeError, ValueError) as err:
        raise CalibrationFileError(f"{where}: bad {key}: {err}") from None
    if not np.all(np.isfinite(data)):
        raise CalibrationFileError(f"{where}: {key} holds NaN or infinite values")
    return data.reshape(rows, cols)


def _camera(entry: dict, where: str) -> CameraArrays:
    if not isinstance(entry, dict):
        raise CalibrationFileError(f"{where}: each camera must be a mapping")
    try:
        name = str(entry["camera_name"])
        width, height = int(entry["image_width"]), int(entry["image_height"])
        pose = entry["table_from_camera"]
    except KeyError as err:
        raise CalibrationFileError(f"{where}: missing field {err}") from None
    except (TypeError, ValueError) as err:
        raise CalibrationFileError(f"{where}: bad value: {err}") from None
    where = f"{where} ({name!r})"
    k = _matrix(entry, "camera_matrix", 3, 3, where)
    d = _matrix(entry, "distortion_coefficients", 1, None, where).reshape(-1)
    model = entry.get("distortion_model", "plumb_bob")
    if model not in ("plumb_bob", "rational_polynomial"):
        raise CalibrationFileError(f"{where}: unsupported distortion_model {model!r}")
    table_from_camera = _pose(pose, f"{where}: table_from_camera")
    try:
        intrinsics = Intrinsics(width, height, k, d)
    except ConversionError as err:
        raise CalibrationFileError(f"{where}: {err}") from None
    return CameraArrays(name, intrinsics, table_from_camera,
                        float(entry.get("reprojection_error_px", -1.0)))


def _read(path: Path, key: str) -> dict:
    """The YAML mapping of a calibration file that must hold ``key``, version checked."""
    if not path.is_file():
        raise CalibrationFileError(f"calibration file {path} does not exist")
    try:
        doc = yaml.safe_load(path.read_text())
    except yaml.YAMLError as err:
        raise CalibrationFileError(f"calibration file {path} is not valid YAML: {err}") from None
    if not isinstance(doc, dict) or key not in doc:
        raise CalibrationFileError(f"calibration file {path} has no {key!r} entry")
    if doc.get("format_version", FORMAT_VERSION) != FORMAT_VERSION:
        raise CalibrationFileError(
            f"calibration file {path} has format_version {doc['format_version']}, "
            f"this code reads {FORMAT_VERSION}")
    return doc


def _pose(entry, where: str) -> np.ndarray:
    try:
        position = np.asarray(entry["position"], dtype=np.float64).reshape(3)
        orientation = np.asarray(entry["orientation"], dtype=np.float64).reshape(4)
        return checked_pose(np.concatenate([position, orientation]), where)
    except KeyError as err:
        raise CalibrationFileError(f"{where}: missing field {err}") from None
    except (TypeError, ValueError, ConversionError) as err:
        raise CalibrationFileError(f"{where}: bad value: {err}") from None


@dataclass(frozen=True)
class RobotMount:
    """Where a robot arm's base frame sits on the table."""
    robot_model: str
    table_from_base: np.ndarray  # [x, y, z, qx, qy, qz, qw]


def load_robot_mount(path: str | os.PathLike) -> RobotMount:
    """The arm's mount file (``calib/README.md``): robot model and table-from-base pose."""
    path = Path(path)
    doc = _read(path, "table_from_base")
    model = doc.get("robot_model")
    if not isinstance(model, str) or not model:
        raise CalibrationFileError(f"calibration file {path}: missing field 'robot_model'")
    return RobotMount(model, _pose(doc["table_from_base"], f"{path}: table_from_base"))


def load_calibration(path: str | os.PathLike) -> list[CameraArrays]:
    """Every camera of the file at ``path``, in file order."""
    path = Path(path)
    doc = _read(path, "cameras")
    cameras = [_camera(entry, f"{path}: camera {i}") for i, entry in enumerate(doc["cameras"])]
    names = [c.name for c in cameras]
    if not cameras or len(set(names)) != len(names):
        raise CalibrationFileError(
            f"calibration file {path} needs unique camera names, got {names}")
    return cameras


def _block(matrix: np.ndarray) -> dict:
    matrix = np.atleast_2d(matrix)
    return {"rows": int(matrix.shape[0]), "cols": int(matrix.shape[1]),
            "data": [float(v) for v in matrix.reshape(-1)]}


def calibration_to_dict(cameras: list[CameraArrays]) -> dict:
    entries = []
    for cam in cameras:
        intr = cam.intrinsics
        p = np.zeros((3, 4))
        p[:, :3] = intr.k
        entries.append({
            "camera_name": cam.name,
            "image_width": intr.width,
            "image_height": intr.height,
            "camera_matrix": _block(intr.k),
            "distortion_model": "plumb_bob" if intr.d.size <= 5 else "rational_polynomial",
            "distortion_coefficients": _block(intr.d.reshape(1, -1)),
            "rectification_matrix": _block(np.eye(3)),
            "projection_matrix": _block(p),
            "table_from_camera": {
                "position": [float(v) for v in cam.table_from_camera[:3]],
                "orientation": [float(v) for v in cam.table_from_camera[3:]],
            },
            "reprojection_error_px": float(cam.reprojection_error_px),
        })
    return {"format_version": FORMAT_VERSION, "frame_id": TABLE_FRAME, "cameras": entries}


def save_calibration(path: str | os.PathLike, cameras: list[CameraArrays],
                     comment: str = "") -> None:
    """Write atomically: the old file stays whole until the new one is complete."""
    path = Path(path)
    text = yaml.safe_dump(calibration_to_dict(cameras), sort_keys=False, default_flow_style=None)
    header = "".join(f"# {line}\n" for line in comment.splitlines())
    atomic_write_text(path, header + text)
