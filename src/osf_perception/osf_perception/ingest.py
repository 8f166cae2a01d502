"""Camera ingest without ROS: frame sources, resizing with intrinsics, masks, view bundling.

The estimator works at 128x128 (appendix section 3); cameras deliver 640x480. Resizing scales
the intrinsics with the image so a table point projects onto the same relative pixel. Views from
several cameras are bundled by stamp: a bundle is complete when every camera has a frame within
the tolerance of the earliest, or, after the timeout, when at least the minimum of views has.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from osf_interfaces.arrays import CameraArrays, Intrinsics, pose_to_matrix, scale_intrinsics

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")
# The mask label of the pixels where the robot (the pusher, the arm's body) shows and no object
# does: what it hides there is unknown, so the estimator counts those pixels for no object.
ROBOT_LABEL = "robot"
# The pusher's silhouette: a cylinder about its reported tip, the simulated one's 1 cm x 10 cm
# with a margin.
PUSHER_RADIUS, PUSHER_LENGTH = 0.015, 0.12


class IngestError(RuntimeError):
    """A source that cannot deliver frames, or a frame that does not fit its camera."""


def resize_view(rgb: np.ndarray, mask: np.ndarray | None, intrinsics: Intrinsics, width: int,
                height: int) -> tuple[np.ndarray, np.ndarray | None, Intrinsics]:
    """Resize a frame (area filter) and its label mask (nearest) and scale K to match.

    A frame at another size than the calibration's, with the same aspect ratio (a driver set to
    a lower resolution), is taken as the same camera at that size."""
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise IngestError(f"frames must be (H, W, 3) uint8 RGB, got {rgb.shape} {rgb.dtype}")
    h, w = rgb.shape[:2]
    if (w, h) != (intrinsics.width, intrinsics.height):
        if abs(w / h - intrinsics.width / intrinsics.height) > 0.01:
            raise IngestError(f"frame is {w}x{h} but its camera is calibrated at "
                              f"{intrinsics.width}x{intrinsics.height} (another aspect ratio)")
        intrinsics = scale_intrinsics(intrinsics, w, h)
    out = cv2.resize(rgb, (width, height), interpolation=cv2.INTER_AREA)
    small_mask = None
    if mask is not None:
        if mask.shape != rgb.shape[:2]:
            raise IngestError(f"mask is {mask.shape[1]}x{mask.shape[0]}, frame "
                              f"{rgb.shape[1]}x{rgb.shape[0]}")
        small_mask = cv2.resize(mask, (width, height), interpolation=cv2.INTER_NEAREST)
    return out, small_mask, scale_intrinsics(intrinsics, width, height)


def background_mask(frame: np.ndarray, empty: np.ndarray, threshold: float = 30.0,
                    min_area: int = 30, exclude: np.ndarray | None = None,
                    shadow: tuple[float, float] = (0.3, 0.97)) -> np.ndarray:
    """Label image of what differs from an empty-table capture: one label per blob, largest
    first (0 = table). For when no segmenter or simulator provides masks.

    A pixel that is the capture uniformly darkened (every channel's ratio to the capture within
    ``shadow`` and within 12 % of the others) is the table in an object's shadow, not an
    object: a shadow cast on the table differed by 30-40 in the simulator and joined its
    object's blob. Holes inside a blob (a label the colour of the table) are filled.
    ``exclude`` (H, W) bool: pixels never foreground (the pusher, seen where it is known)."""
    if frame.shape != empty.shape:
        raise IngestError(f"background capture is {empty.shape}, frame {frame.shape}")
    f, e = frame.astype(np.float32), empty.astype(np.float32)
    diff = np.linalg.norm(f - e, axis=2)
    ratio = (f + 1.0) / (e + 1.0)
    darker = np.all((ratio >= shadow[0]) & (ratio <= shadow[1]), axis=2)
    uniform = ratio.max(axis=2) - ratio.min(axis=2) <= 0.12 * ratio.mean(axis=2)
    fg = ((diff > threshold) & ~(darker & uniform)).astype(np.uint8)
    if exclude is not None:
        if exclude.shape != fg.shape:
            raise IngestError(f"exclusion mask is {exclude.shape}, frame {fg.shape}")
        fg[exclude] = 0
    fg = cv2.morphologyEx(fg, cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
    count, labels, stats, _ = cv2.connectedComponentsWithStats(fg)
    order = [i for i in np.argsort(-stats[1:, cv2.CC_STAT_AREA]) + 1
             if stats[i, cv2.CC_STAT_AREA] >= min_area][:255]
    out = np.zeros(fg.shape, np.uint8)
    for rank, blob in enumerate(order, start=1):
        out[_filled(labels == blob)] = rank
    return out


def label_robot(mask: np.ndarray, labels: list[str], robot: np.ndarray
                ) -> tuple[np.ndarray, list[str]]:
    """The mask and its labels with ROBOT_LABEL on the pixels of ``robot`` (H, W) bool (the
    robot's silhouette, where it is known) that show no object; an object seen in front of the
    robot keeps its pixels, and a segmenter's own robot label is kept and added to."""
    if robot.shape != mask.shape:
        raise IngestError(f"robot silhouette is {robot.shape}, mask {mask.shape}")
    hidden = robot & (mask == 0)
    if not hidden.any():
        return mask, labels
    if ROBOT_LABEL in labels:
        value, labels = labels.index(ROBOT_LABEL) + 1, list(labels)
    elif len(labels) >= 255:
        raise IngestError("a mask holds at most 255 labels; no room for the robot's")
    else:
        value, labels = len(labels) + 1, [*labels, ROBOT_LABEL]
    out = mask.copy()
    out[hidden] = value
    return out, labels


def background_labels(frame: np.ndarray, empty: np.ndarray, robot: np.ndarray,
                      robot_label: bool = True) -> tuple[np.ndarray, list[str]]:
    """A background mask and its labels as camera_ingest passes them on: blobs named object_k
    (largest first), the robot's silhouette ``robot`` (H, W) bool kept out of them and, with
    ``robot_label``, labelled ROBOT_LABEL where no object shows."""
    mask = background_mask(frame, empty, exclude=robot)
    labels = [f"object_{i}" for i in range(1, int(mask.max()) + 1)]
    return label_robot(mask, labels, robot) if robot_label else (mask, labels)


def _filled(blob: np.ndarray) -> np.ndarray:
    """The blob with every hole it encloses (what the border cannot reach) filled."""
    outside = np.pad(~blob, 1, constant_values=True).astype(np.uint8)
    cv2.floodFill(outside, None, (0, 0), 2)
    return (outside[1:-1, 1:-1] != 2)


def _hulls(camera: CameraArrays, width: int, height: int, clouds) -> np.ndarray:
    """(height, width) bool: the union of the projected convex hulls of table-frame point
    ``clouds`` (each (M, 3)); a cloud reaching behind the camera is left out."""
    intr = scale_intrinsics(camera.intrinsics, width, height)
    camera_from_table = np.linalg.inv(pose_to_matrix(camera.table_from_camera))
    rvec, _ = cv2.Rodrigues(camera_from_table[:3, :3])
    out = np.zeros((height, width), np.uint8)
    for points in clouds:
        if np.any(points @ camera_from_table[2, :3] + camera_from_table[2, 3] <= 1e-3):
            continue
        pixels, _ = cv2.projectPoints(points, rvec, camera_from_table[:3, 3], intr.k, intr.d)
        hull = cv2.convexHull(np.round(pixels.reshape(-1, 2)).astype(np.int32))
        cv2.fillConvexPoly(out, hull, 1)
    return out.astype(bool)


def pusher_silhouette(camera: CameraArrays, width: int, height: int, tip: np.ndarray,
                      radius: float, length: float) -> np.ndarray:
    """(height, width) bool: where an upright cylinder of ``radius`` and ``length`` standing
    on the table-frame point ``tip`` (the pusher, at its reported position) shows in a frame
    of that size from ``camera``; all False when it lies behind the camera."""
    angles = np.linspace(0.0, 2 * np.pi, 24, endpoint=False)
    ring = np.stack([np.cos(angles), np.sin(angles), np.zeros_like(angles)], axis=1) * radius
    tip = np.asarray(tip, dtype=np.float64).reshape(3)
    return _hulls(camera, width, height,
                  [np.concatenate([tip + ring, tip + ring + [0.0, 0.0, length]])])


# A capsule's outline is the hull of its two end spheres' outlines. Each sphere is sampled in
# 26 directions (the cube's faces, edges and corners), whose hull seen from any side reaches at
# least 0.886 of the radius: at 1 / 0.88 of it, the samples' hull covers the sphere.
_SPHERE = np.array([(x, y, z) for x in (-1, 0, 1) for y in (-1, 0, 1) for z in (-1, 0, 1)
                    if (x, y, z) != (0, 0, 0)], dtype=np.float64)
_SPHERE /= 0.88 * np.linalg.norm(_SPHERE, axis=1, keepdims=True)


def capsule_silhouette(camera: CameraArrays, width: int, height: int, segments,
                       radii) -> np.ndarray:
    """(height, width) bool: where capsules (table-frame end points (K, 2, 3), radii (K,)),
    a robot arm's body, show in a frame of that size from ``camera`` (a little more: up to
    14 % of a radius); a capsule reaching behind the camera is left out."""
    segments = np.asarray(segments, dtype=np.float64).reshape(-1, 2, 3)
    radii = np.asarray(radii, dtype=np.float64).reshape(-1)
    clouds = [(ends[:, None, :] + r * _SPHERE[None]).reshape(-1, 3)
              for ends, r in zip(segments, radii, strict=True)]
    return _hulls(camera, width, height, clouds)


def load_backgrounds(folder: str | Path, cameras: list[str]) -> dict[str, np.ndarray]:
    """RGB empty-table captures ``<folder>/<camera>.png``, one per camera."""
    out = {}
    for cam in cameras:
        path = Path(folder) / f"{cam}.png"
        bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if bgr is None:
            raise IngestError(f"no empty-table capture {path} for camera {cam!r}")
        out[cam] = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
    return out


class FrameSource:
    """Frames from OpenCV: a V4L2 device (an int or /dev/videoN), a video file, or a folder of
    images (sorted by name). ``read()`` returns RGB or None at the end of a file or folder."""

    def __init__(self, spec: str | int, width: int | None = None, height: int | None = None):
        self.spec = spec
        self._files: list[Path] | None = None
        self._cap = None
        path = Path(str(spec))
        if isinstance(spec, str) and path.is_dir():
            self._files = sorted(p for p in path.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
            if not self._files:
                raise IngestError(f"image folder {path} holds no images ({IMAGE_SUFFIXES})")
            self._next = 0
            return
        device = int(spec) if isinstance(spec, int) or str(spec).isdigit() else str(spec)
        if isinstance(device, str) and not device.startswith("/dev/") and not path.is_file():
            raise IngestError(f"camera source {spec!r} is neither a device, a video file nor "
                              f"an image folder")
        self._cap = cv2.VideoCapture(device)
        if not self._cap.isOpened():
            raise IngestError(f"OpenCV cannot open camera source {spec!r}")
        if width and height:
            self._cap.set(cv2.CAP_PROP_FRAME_WIDTH, width)
            self._cap.set(cv2.CAP_PROP_FRAME_HEIGHT, height)

    def read(self) -> np.ndarray | None:
        if self._files is not None:
            if self._next >= len(self._files):
                return None
            path = self._files[self._next]
            self._next += 1
            bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
            if bgr is None:
                raise IngestError(f"cannot read image {path} (corrupt or not an image)")
            return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
        ok, bgr = self._cap.read()
        return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB) if ok else None

    def close(self) -> None:
        if self._cap is not None:
            self._cap.release()


@dataclass
class Frame:
    camera: str
    stamp: float          # seconds
    payload: object       # whatever the caller bundles (arrays, messages)


@dataclass
class Bundle:
    stamp: float                  # the earliest frame's stamp
    frames: dict[str, Frame]
    missing: list[str] = field(default_factory=list)


class ViewBundler:
    """Pairs frames of several cameras by stamp.

    A bundle waits ``timeout`` for its missing views from when its first frame *arrived*, not
    from its stamp: frames that come late all together (a busy machine, large images over DDS)
    still make a whole bundle instead of timing out one by one."""

    def __init__(self, cameras: list[str], tolerance: float = 0.05, timeout: float = 1.0,
                 min_views: int | None = None):
        if not cameras:
            raise ValueError("the bundler needs at least one camera")
        self.cameras = list(cameras)
        self.tolerance, self.timeout = tolerance, timeout
        self.min_views = len(cameras) if min_views is None else min_views
        if not 1 <= self.min_views <= len(cameras):
            raise ValueError(f"min_views must lie in [1, {len(cameras)}], got {min_views}")
        self._pending: dict[str, list[Frame]] = {c: [] for c in cameras}
        self._arrived: dict[int, float] = {}   # id(frame) -> when it was added

    def add(self, frame: Frame, now: float | None = None) -> None:
        """``now``: when the frame arrived, on the clock ``poll`` is given (default: its
        stamp, for sources that stamp frames as they capture them)."""
        if frame.camera not in self._pending:
            raise ValueError(f"unknown camera {frame.camera!r}; configured: {self.cameras}")
        self._pending[frame.camera].append(frame)
        self._arrived[id(frame)] = frame.stamp if now is None else now

    def poll(self, now: float) -> Bundle | None:
        """A bundle when one is complete, or timed out with enough views; else None."""
        firsts = [f[0].stamp for f in self._pending.values() if f]
        if not firsts:
            return None
        ref = min(firsts)
        first_arrival = min(self._arrived[id(f)] for frames in self._pending.values()
                            for f in frames if f.stamp == ref)
        chosen = {}
        for cam, frames in self._pending.items():
            near = [f for f in frames if abs(f.stamp - ref) <= self.tolerance]
            if near:
                chosen[cam] = min(near, key=lambda f: abs(f.stamp - ref))
        complete = len(chosen) == len(self.cameras)
        timed_out = now - first_arrival > self.timeout
        if not complete and not timed_out:
            return None
        # Frames at or before the bundle's time are used or stale either way.
        for cam in self._pending:
            self._pending[cam] = [f for f in self._pending[cam] if f.stamp > ref + self.tolerance]
        kept = {id(f) for frames in self._pending.values() for f in frames}
        self._arrived = {k: t for k, t in self._arrived.items() if k in kept}
        missing = [c for c in self.cameras if c not in chosen]
        if len(chosen) < self.min_views:
            return Bundle(ref, {}, missing)  # too few: reported, not used
        return Bundle(ref, chosen, missing)
