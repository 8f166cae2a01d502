"""Conversions between the graph's messages and numpy.

Every node converts through this module, so an image, a label mask or a pose means the same thing
on both ends of a topic, and bad input fails the same way everywhere: with a ``ConversionError``
(a ``ValueError``) that names what was wrong. Library code never sees a message, only these arrays.

Images are row-major ``(height, width, 3)`` uint8 RGB or ``(height, width)`` uint8; the array
types and the pose convention are those of ``osf_interfaces.arrays``, re-exported here.
"""

from __future__ import annotations

import array
import math

import numpy as np
from builtin_interfaces.msg import Duration, Time
from geometry_msgs.msg import Point, PointStamped, Pose, TwistStamped, Vector3
from scipy.spatial.transform import Rotation
from sensor_msgs.msg import CameraInfo, Image, JointState
from std_msgs.msg import Header
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
from visualization_msgs.msg import Marker, MarkerArray

from osf_interfaces.arrays import (  # noqa: F401  (re-exported for nodes)
    TABLE_FRAME,
    CameraArrays,
    ConversionError,
    Intrinsics,
    LightArrays,
    SceneArrays,
    ViewArrays,
    checked_pose,
    matrix_to_pose,
    pose_to_matrix,
)
from osf_interfaces.msg import CalibratedCamera, LightEstimate, ObjectState, SceneState, View

_CHANNELS = {"rgb8": 3, "bgr8": 3, "mono8": 1}


# --- images -----------------------------------------------------------------------------------


def image_to_numpy(msg: Image, encoding: str) -> np.ndarray:
    """Decode ``msg`` as ``encoding`` ("rgb8" or "mono8"); a bgr8 frame is accepted as rgb8."""
    if encoding not in ("rgb8", "mono8"):
        raise ConversionError(f"cannot decode to encoding {encoding!r}: use 'rgb8' or 'mono8'")
    accepted = ("rgb8", "bgr8") if encoding == "rgb8" else ("mono8",)
    if msg.encoding not in accepted:
        raise ConversionError(
            f"image has encoding {msg.encoding!r}, expected {' or '.join(accepted)}")
    channels = _CHANNELS[msg.encoding]
    height, width, step = int(msg.height), int(msg.width), int(msg.step)
    if height == 0 or width == 0:
        raise ConversionError(f"image is empty ({width}x{height})")
    if step < width * channels:
        raise ConversionError(
            f"image step {step} is shorter than a row of {width} {msg.encoding} pixels "
            f"({width * channels} bytes)")
    data = np.frombuffer(msg.data, dtype=np.uint8)
    if data.size != step * height:
        raise ConversionError(
            f"image data holds {data.size} bytes, expected step x height = {step * height}")
    rows = data.reshape(height, step)[:, : width * channels]
    out = rows.reshape(height, width, channels) if channels == 3 else rows.reshape(height, width)
    if msg.encoding == "bgr8":
        out = out[:, :, ::-1]
    return np.ascontiguousarray(out)


def numpy_to_image(pixels: np.ndarray, encoding: str, header: Header | None = None) -> Image:
    """Encode a uint8 array: ``(H, W, 3)`` as rgb8 or bgr8, ``(H, W)`` as mono8."""
    if encoding not in _CHANNELS:
        raise ConversionError(f"cannot encode {encoding!r}: use one of {sorted(_CHANNELS)}")
    pixels = np.asarray(pixels)
    if pixels.dtype != np.uint8:
        raise ConversionError(f"{encoding} pixels must be uint8, got {pixels.dtype}")
    channels = _CHANNELS[encoding]
    expected = "(H, W, 3)" if channels == 3 else "(H, W)"
    if (pixels.ndim != (3 if channels == 3 else 2)
            or (channels == 3 and pixels.shape[2] != 3)):
        raise ConversionError(f"{encoding} pixels must have shape {expected}, got {pixels.shape}")
    if pixels.shape[0] == 0 or pixels.shape[1] == 0:
        raise ConversionError(f"image is empty ({pixels.shape[1]}x{pixels.shape[0]})")
    msg = Image()
    if header is not None:
        msg.header = header
    msg.height, msg.width = int(pixels.shape[0]), int(pixels.shape[1])
    msg.encoding = encoding
    msg.is_bigendian = 0
    msg.step = msg.width * channels
    msg.data = array.array("B", np.ascontiguousarray(pixels).tobytes())
    return msg


def mask_to_numpy(msg: Image, labels: list[str]) -> np.ndarray:
    """Decode a mono8 label mask; every non-zero value must name one of ``labels``."""
    mask = image_to_numpy(msg, "mono8")
    highest = int(mask.max())
    if highest > len(labels):
        raise ConversionError(
            f"mask value {highest} has no label: the view names {len(labels)} label(s)")
    return mask


def numpy_to_mask(mask: np.ndarray, labels: list[str], header: Header | None = None) -> Image:
    """Encode a label image (0 = background, k = ``labels[k - 1]``) as mono8."""
    mask = np.asarray(mask)
    if mask.dtype.kind not in "ui":
        raise ConversionError(f"label mask must hold integers, got {mask.dtype}")
    if mask.size and (mask.min() < 0 or mask.max() > len(labels)):
        raise ConversionError(
            f"label mask values must lie in [0, {len(labels)}] for {len(labels)} label(s), "
            f"got [{mask.min()}, {mask.max()}]")
    if len(labels) > 255:
        raise ConversionError(f"a mono8 mask holds at most 255 labels, got {len(labels)}")
    return numpy_to_image(mask.astype(np.uint8), "mono8", header)


# --- poses -------------------------------------------------------------------------------------


def pose_to_array(msg: Pose, what: str = "pose") -> np.ndarray:
    """``[x, y, z, qx, qy, qz, qw]`` with the quaternion normalised."""
    p, q = msg.position, msg.orientation
    return checked_pose([p.x, p.y, p.z, q.x, q.y, q.z, q.w], what)


def array_to_pose(values, what: str = "pose") -> Pose:
    pose = checked_pose(values, what)
    msg = Pose()
    msg.position = Point(x=pose[0], y=pose[1], z=pose[2])
    msg.orientation.x, msg.orientation.y, msg.orientation.z, msg.orientation.w = pose[3:].tolist()
    return msg


def _vector3(values) -> Vector3:
    x, y, z = (float(v) for v in values)
    return Vector3(x=x, y=y, z=z)


def _point(values) -> Point:
    x, y, z = (float(v) for v in values)
    return Point(x=x, y=y, z=z)


# --- camera intrinsics -------------------------------------------------------------------------


def camera_info_to_intrinsics(msg: CameraInfo) -> Intrinsics:
    if msg.distortion_model not in ("", "plumb_bob", "rational_polynomial"):
        raise ConversionError(f"unsupported distortion model {msg.distortion_model!r}")
    return Intrinsics(int(msg.width), int(msg.height), np.reshape(msg.k, (3, 3)),
                      np.asarray(msg.d, dtype=np.float64))


def intrinsics_to_camera_info(intr: Intrinsics, header: Header | None = None) -> CameraInfo:
    msg = CameraInfo()
    if header is not None:
        msg.header = header
    msg.width, msg.height = intr.width, intr.height
    msg.distortion_model = "plumb_bob" if intr.d.size <= 5 else "rational_polynomial"
    msg.d = intr.d.tolist()
    msg.k = intr.k.reshape(-1).tolist()
    msg.r = np.eye(3).reshape(-1).tolist()
    p = np.zeros((3, 4))
    p[:, :3] = intr.k
    msg.p = p.reshape(-1).tolist()
    return msg


# --- views and calibration ---------------------------------------------------------------------


def view_to_arrays(msg: View) -> ViewArrays:
    where = f"view {msg.camera_name!r}"
    try:
        rgb = image_to_numpy(msg.image, "rgb8")
        mask = None
        if msg.mask.width or msg.mask.height:
            mask = mask_to_numpy(msg.mask, list(msg.labels))
            if mask.shape != rgb.shape[:2]:
                raise ConversionError(
                    f"mask is {mask.shape[1]}x{mask.shape[0]} but image is "
                    f"{rgb.shape[1]}x{rgb.shape[0]}")
        intr = camera_info_to_intrinsics(msg.camera_info)
        if (intr.width, intr.height) != (rgb.shape[1], rgb.shape[0]):
            raise ConversionError(
                f"camera_info is {intr.width}x{intr.height} but image is "
                f"{rgb.shape[1]}x{rgb.shape[0]}")
        pose = pose_to_array(msg.table_from_camera, "table_from_camera")
    except ConversionError as err:
        raise ConversionError(f"{where}: {err}") from None
    return ViewArrays(msg.camera_name, rgb, mask, list(msg.labels), intr, pose)


def arrays_to_view(view: ViewArrays, header: Header | None = None) -> View:
    msg = View()
    msg.camera_name = view.camera_name
    msg.image = numpy_to_image(view.rgb, "rgb8", header)
    if view.mask is not None:
        msg.mask = numpy_to_mask(view.mask, view.labels, header)
    msg.labels = list(view.labels)
    msg.camera_info = intrinsics_to_camera_info(view.intrinsics, header)
    msg.table_from_camera = array_to_pose(view.table_from_camera, "table_from_camera")
    return msg


def calibrated_camera_to_arrays(msg: CalibratedCamera) -> CameraArrays:
    return CameraArrays(msg.name, camera_info_to_intrinsics(msg.camera_info),
                        pose_to_array(msg.table_from_camera, f"camera {msg.name!r} pose"),
                        float(msg.reprojection_error_px))


def arrays_to_calibrated_camera(cam: CameraArrays) -> CalibratedCamera:
    return CalibratedCamera(
        name=cam.name, camera_info=intrinsics_to_camera_info(cam.intrinsics),
        table_from_camera=array_to_pose(cam.table_from_camera, f"camera {cam.name!r} pose"),
        reprojection_error_px=float(cam.reprojection_error_px))


# --- joints ------------------------------------------------------------------------------------


def joint_trajectory_to_arrays(msg: JointTrajectory) -> tuple[list[str], np.ndarray, np.ndarray]:
    """(joint names, times from start (K,) in s, positions (K, J)) of a position trajectory."""
    names = list(msg.joint_names)
    if any(len(p.positions) != len(names) for p in msg.points):
        raise ConversionError(f"every trajectory point needs one position per joint "
                              f"({len(names)} joints)")
    times = np.array([p.time_from_start.sec + 1e-9 * p.time_from_start.nanosec
                      for p in msg.points], dtype=np.float64)
    positions = np.array([list(p.positions) for p in msg.points],
                         dtype=np.float64).reshape(len(msg.points), len(names))
    return names, times, positions


def arrays_to_joint_trajectory(names, times, positions,
                               stamp: Time | None = None) -> JointTrajectory:
    """Positions (K, J) reached ``times`` (K,) seconds after ``stamp``; no stamp (zero) is what a
    joint_trajectory_controller reads as: start on receipt."""
    msg = JointTrajectory(joint_names=list(names))
    if stamp is not None:
        msg.header.stamp = stamp
    for t, q in zip(times, positions, strict=True):
        sec, nanosec = divmod(int(round(float(t) * 1e9)), 1_000_000_000)
        msg.points.append(JointTrajectoryPoint(positions=[float(v) for v in q],
                                               time_from_start=Duration(sec=sec,
                                                                        nanosec=nanosec)))
    return msg


def stamp_age(header: Header, now: Time) -> float | None:
    """How long before ``now`` a message's stamp was, s; None for a zero stamp (a trajectory's
    "start on receipt", a joint state from a driver that stamps nothing)."""
    if header.stamp.sec == 0 and header.stamp.nanosec == 0:
        return None
    return time_to_seconds(now) - time_to_seconds(header.stamp)


def joint_state_to_array(msg: JointState, names) -> np.ndarray:
    """Positions of ``names``, in that order (a joint state may hold other joints too, in any
    order)."""
    if len(msg.position) != len(msg.name):
        raise ConversionError(f"joint state has {len(msg.name)} names but {len(msg.position)} "
                              "positions")
    index = {n: i for i, n in enumerate(msg.name)}
    missing = [n for n in names if n not in index]
    if missing:
        raise ConversionError(f"joint state lacks the joints {missing}")
    return np.array([msg.position[index[n]] for n in names], dtype=np.float64)


def arrays_to_joint_state(names, positions, velocities, stamp: Time | None = None) -> JointState:
    msg = JointState(name=list(names), position=[float(v) for v in positions],
                     velocity=[float(v) for v in velocities])
    if stamp is not None:
        msg.header.stamp = stamp
    return msg


# --- scenes ------------------------------------------------------------------------------------


def scene_to_arrays(msg: SceneState) -> SceneArrays:
    objs = msg.objects
    return SceneArrays(
        names=[o.name for o in objs],
        poses=np.array([pose_to_array(o.pose, f"pose of {o.name!r}") for o in objs]),
        bbox_min=np.array([[o.bbox_min.x, o.bbox_min.y, o.bbox_min.z] for o in objs]),
        bbox_max=np.array([[o.bbox_max.x, o.bbox_max.y, o.bbox_max.z] for o in objs]),
        confidence=np.array([o.confidence for o in objs]),
        pusher_position=[msg.pusher_position.x, msg.pusher_position.y, msg.pusher_position.z],
        step=int(msg.step))


def arrays_to_scene(scene: SceneArrays, stamp: Time | None = None) -> SceneState:
    msg = SceneState()
    msg.header.frame_id = TABLE_FRAME
    if stamp is not None:
        msg.header.stamp = stamp
    msg.step = int(scene.step)
    msg.objects = [
        ObjectState(name=name, pose=array_to_pose(pose, f"pose of {name!r}"),
                    bbox_min=_vector3(lo), bbox_max=_vector3(hi), confidence=float(conf))
        for name, pose, lo, hi, conf in zip(scene.names, scene.poses, scene.bbox_min,
                                            scene.bbox_max, scene.confidence, strict=True)]
    msg.pusher_position = _point(scene.pusher_position)
    return msg


# --- the pusher ---------------------------------------------------------------------------------


def time_to_seconds(t: Time) -> float:
    """A stamp as float seconds (what the episode logic and the benchmarks compare)."""
    return t.sec + t.nanosec * 1e-9


def seconds_to_time(seconds: float) -> Time:
    sec = math.floor(seconds)
    return Time(sec=sec, nanosec=min(999_999_999, round((seconds - sec) * 1e9)))


def _check_frame(header: Header, what: str) -> None:
    if header.frame_id not in ("", TABLE_FRAME):
        raise ConversionError(f"{what} must be in the {TABLE_FRAME!r} frame (or leave frame_id "
                              f"empty), this one is in {header.frame_id!r}")


def twist_to_planar_velocity(msg: TwistStamped) -> tuple[np.ndarray, bool]:
    """A pusher command as (vx, vy) in m/s, table frame, and whether it also held non-zero
    linear.z or angular parts (a planar pusher ignores them; the caller may warn)."""
    _check_frame(msg.header, "a pusher command")
    t = msg.twist
    v = np.array([t.linear.x, t.linear.y], dtype=np.float64)
    rest = np.array([t.linear.z, t.angular.x, t.angular.y, t.angular.z], dtype=np.float64)
    if not (np.all(np.isfinite(v)) and np.all(np.isfinite(rest))):
        raise ConversionError(f"pusher command holds NaN or inf: linear "
                              f"{[t.linear.x, t.linear.y, t.linear.z]}, angular "
                              f"{[t.angular.x, t.angular.y, t.angular.z]}")
    return v, bool(np.any(np.abs(rest) > 1e-9))


def planar_velocity_to_twist(v, stamp: Time | None = None) -> TwistStamped:
    v = np.asarray(v, dtype=np.float64).reshape(-1)
    if v.shape != (2,) or not np.all(np.isfinite(v)):
        raise ConversionError(f"a pusher velocity is a finite (vx, vy), got {v.tolist()}")
    msg = TwistStamped()
    msg.header.frame_id = TABLE_FRAME
    if stamp is not None:
        msg.header.stamp = stamp
    msg.twist.linear.x, msg.twist.linear.y = float(v[0]), float(v[1])
    return msg


def pusher_state_to_array(msg: PointStamped) -> np.ndarray:
    """The pusher tip (x, y, z) in metres, table frame."""
    _check_frame(msg.header, "the pusher state")
    p = np.array([msg.point.x, msg.point.y, msg.point.z], dtype=np.float64)
    if not np.all(np.isfinite(p)):
        raise ConversionError(f"pusher state holds NaN or inf: {p.tolist()}")
    return p


def array_to_pusher_state(position, stamp: Time | None = None) -> PointStamped:
    msg = PointStamped()
    msg.header.frame_id = TABLE_FRAME
    if stamp is not None:
        msg.header.stamp = stamp
    msg.point = _point(position)
    return msg


def capsules_to_markers(segments, radii, stamp: Time | None = None,
                        namespace: str = "body") -> MarkerArray:
    """A robot's body as capsules, end points (K, 2, 3) and radii (K,) in the table frame, as
    one CYLINDER marker each (RViz draws them; camera_ingest keeps them out of masks)."""
    segments = np.asarray(segments, dtype=np.float64).reshape(-1, 2, 3)
    radii = np.asarray(radii, dtype=np.float64).reshape(-1)
    if len(radii) != len(segments) or not (np.all(np.isfinite(segments))
                                           and np.all(np.isfinite(radii)) and np.all(radii > 0)):
        raise ConversionError("a body is finite segments (K, 2, 3) with one positive radius "
                              f"each, got {segments.shape} and radii {radii.tolist()}")
    out = MarkerArray()
    for k, ((a, b), r) in enumerate(zip(segments, radii, strict=True)):
        m = Marker(ns=namespace, id=k, type=Marker.CYLINDER, action=Marker.ADD)
        m.header.frame_id = TABLE_FRAME
        if stamp is not None:
            m.header.stamp = stamp
        length = float(np.linalg.norm(b - a))
        turn = Rotation.identity() if length < 1e-9 else Rotation.align_vectors(
            [(b - a) / length], [[0.0, 0.0, 1.0]])[0]
        m.pose = array_to_pose(np.r_[(a + b) / 2, turn.as_quat()], "a body segment")
        m.scale = _vector3([2 * r, 2 * r, length])
        m.color.r = m.color.g = m.color.b = 0.5
        m.color.a = 0.6
        out.markers.append(m)
    return out


def markers_to_capsules(msg: MarkerArray) -> tuple[np.ndarray, np.ndarray]:
    """Capsules (end points (K, 2, 3), radii (K,)) from CYLINDER markers in the table frame."""
    segments, radii = [], []
    for m in msg.markers:
        _check_frame(m.header, "a body marker")
        if m.type != Marker.CYLINDER:
            raise ConversionError(f"body markers must be CYLINDERs (type {Marker.CYLINDER}), "
                                  f"marker {m.ns}/{m.id} is of type {m.type}")
        pose = pose_to_array(m.pose, f"body marker {m.ns}/{m.id}")
        scale = np.array([m.scale.x, m.scale.y, m.scale.z], dtype=np.float64)
        if not (np.all(np.isfinite(scale)) and np.all(scale >= 0)):
            raise ConversionError(f"body marker {m.ns}/{m.id} has scale {scale.tolist()}")
        half = Rotation.from_quat(pose[3:]).apply([0.0, 0.0, scale[2] / 2])
        segments.append([pose[:3] - half, pose[:3] + half])
        radii.append(max(scale[0], scale[1]) / 2)
    return np.array(segments, dtype=np.float64).reshape(-1, 2, 3), np.array(radii)


# --- the light ----------------------------------------------------------------------------------


def arrays_to_light(light: LightArrays, stamp: Time | None = None) -> LightEstimate:
    msg = LightEstimate()
    msg.header.frame_id = TABLE_FRAME
    if stamp is not None:
        msg.header.stamp = stamp
    msg.position, msg.look_at = _point(light.position), _point(light.look_at)
    msg.intensity, msg.loss = float(light.intensity), float(light.loss)
    return msg


def light_to_arrays(msg: LightEstimate) -> LightArrays:
    _check_frame(msg.header, "a light estimate")
    return LightArrays([msg.position.x, msg.position.y, msg.position.z],
                       [msg.look_at.x, msg.look_at.y, msg.look_at.z], msg.intensity, msg.loss)
