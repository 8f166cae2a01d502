"""camera_ingest: camera frames in, synchronised /osf/observation out.

Frames come from ROS image topics (any camera driver, or the pybullet bridge) or from OpenCV
(V4L2 devices, video files, image folders). Each view is resized to the estimation resolution with
its intrinsics scaled to match, gets its mask (from a mask topic, or by background subtraction
against an empty-table capture) and its table-from-camera pose from the calibration, and views
are bundled by stamp. Empty-table captures come from ``background_dir`` or, left empty, from
``/cameras/<cam>/background`` (latched; the pybullet bridge publishes them); the pusher, where
``/pusher/state`` puts it, and the arm's body, as ``/pusher/body`` gives its capsules (the
ViperX driver's), are kept out of background masks, so they never become objects. Ours: where
they show and no object does, masks of either source label them ``robot`` (``robot_in_masks``),
so the estimator does not take what they hide for the table.
With ``mask_frames: first`` masks go out only until the estimator's first /osf/scene (the
appendix's masks in the first frame; it then tracks by appearance), and again after each new
episode on /osf/episode until its first scene.
A camera missing past the timeout is reported; the observation goes out without it only if
the minimum of views is met.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from geometry_msgs.msg import PointStamped
from rclpy.node import Node
from rclpy.qos import QoSDurabilityPolicy, QoSProfile
from sensor_msgs.msg import Image
from std_msgs.msg import Header
from visualization_msgs.msg import MarkerArray

from osf_common.nodes.parameters import declare_settings
from osf_common.nodes.runner import run_node
from osf_interfaces import conversions as conv
from osf_interfaces.calibration_file import CalibrationFileError, load_calibration
from osf_interfaces.msg import CameraCalibration, MaskLabels, Observation, SceneState
from osf_perception.ingest import (
    PUSHER_LENGTH,
    PUSHER_RADIUS,
    Frame,
    FrameSource,
    IngestError,
    ViewBundler,
    background_labels,
    capsule_silhouette,
    label_robot,
    load_backgrounds,
    pusher_silhouette,
    resize_view,
)
from osf_perception.nodes.backgrounds import subscribe_backgrounds

SOURCES = ("topics", "opencv")
MASKS = ("topic", "background", "none")
MASK_FRAMES = ("all", "first")


@dataclass(frozen=True)
class IngestSettings:
    cameras: tuple[str, ...] = ("cam0", "cam1", "cam2")
    calibration_file: str = ""      # empty: wait for /osf/calibration
    source: str = "topics"
    opencv_sources: tuple[str, ...] = ("",)
    opencv_rate: float = 5.0
    mask_source: str = "topic"
    mask_frames: str = "all"
    background_dir: str = ""        # empty: /cameras/<cam>/background
    robot_in_masks: bool = True     # the robot's silhouette labelled ROBOT_LABEL in masks
    pusher_radius: float = PUSHER_RADIUS    # the pusher's silhouette (with a margin)
    pusher_length: float = PUSHER_LENGTH
    body_margin: float = 0.01       # added to the radii of the arm's body on /pusher/body
    width: int = 128                # the appendix's estimation resolution
    height: int = 128
    stamp_tolerance: float = 0.05
    timeout: float = 1.0
    min_views: int = 0              # 0: all cameras

    def __post_init__(self):
        if not self.cameras:
            raise ValueError("cameras must name at least one camera")
        if self.source not in SOURCES:
            raise ValueError(f"source must be one of {SOURCES}, got {self.source!r}")
        if self.mask_source not in MASKS:
            raise ValueError(f"mask_source must be one of {MASKS}, got {self.mask_source!r}")
        if self.mask_frames not in MASK_FRAMES:
            raise ValueError(f"mask_frames must be one of {MASK_FRAMES}, got "
                             f"{self.mask_frames!r}")
        if self.source == "opencv" and len(self.opencv_sources) != len(self.cameras):
            raise ValueError("opencv_sources needs one entry (device, video or folder) per camera")
        if not (self.pusher_radius >= 0 and self.pusher_length >= 0 and self.body_margin >= 0):
            raise ValueError("pusher_radius, pusher_length and body_margin must be >= 0 (a zero "
                             "radius: the pusher is not kept out of background masks)")
        if self.width < 8 or self.height < 8:
            raise ValueError(
                f"estimation size must be at least 8x8, got {self.width}x{self.height}")


PARAMETERS = {
    "cameras": "camera names, as in the calibration",
    "calibration_file": "calib/*.yaml; empty = wait for /osf/calibration",
    "source": "topics (/cameras/<cam>/image_raw) or opencv",
    "opencv_sources": "opencv: one V4L2 device (index or /dev/videoN), video file or image "
                      "folder per camera",
    "opencv_rate": "opencv: capture rate, Hz",
    "mask_source": "topic (/cameras/<cam>/mask and mask_labels), background or none",
    "mask_frames": "all, or first: masks only until the first /osf/scene is out (the "
                   "appendix's masks in the first frame, then tracking by appearance alone)",
    "background_dir": "background masks: folder of <camera>.png empty-table captures; empty "
                      "= the latched /cameras/<cam>/background images",
    "robot_in_masks": "label the robot's silhouette (the pusher's cylinder, the arm's "
                      "capsules) 'robot' in the masks where no object shows, so the estimator "
                      "counts what it hides for no object; false = the masks as they come",
    "pusher_radius": "radius of the cylinder about /pusher/state that is the pusher's "
                     "silhouette (the pusher and a margin), kept out of background masks and "
                     "labelled robot, m; 0 = none",
    "pusher_length": "height of that cylinder above the pusher's tip, m",
    "body_margin": "margin added to the capsules of the arm's body on /pusher/body (the ViperX "
                   "driver's), kept out of background masks and labelled robot, m",
    "width": "estimation image width, px",
    "height": "estimation image height, px",
    "stamp_tolerance": "views within this many seconds of each other are one observation",
    "timeout": "seconds to wait for a missing view",
    "min_views": "fewest views an observation may have; 0 = all cameras",
}


class CameraIngest(Node):
    def __init__(self):
        super().__init__("camera_ingest")
        s = self.settings = declare_settings(self, IngestSettings(), PARAMETERS)
        self.calibration: dict[str, conv.CameraArrays] = {}
        if s.calibration_file:
            self._set_calibration(load_calibration(s.calibration_file), s.calibration_file)
        latched = QoSProfile(depth=1, durability=QoSDurabilityPolicy.TRANSIENT_LOCAL)
        self.create_subscription(CameraCalibration, "/osf/calibration", self._on_calibration,
                                 latched)
        self.bundler = ViewBundler(list(s.cameras), s.stamp_tolerance, s.timeout,
                                   s.min_views or len(s.cameras))
        self.images: dict[str, dict[tuple[int, int], tuple]] = {c: {} for c in s.cameras}
        self.pub = self.create_publisher(Observation, "/osf/observation", 5)
        self.step = 0
        self._subscribe_masks()
        if s.source == "topics":
            for cam in s.cameras:
                self.create_subscription(Image, f"/cameras/{cam}/image_raw",
                                         self._image_callback(cam), 5)
        else:
            self.sources = {cam: FrameSource(spec) for cam, spec in
                            zip(s.cameras, s.opencv_sources, strict=True)}
            self.create_timer(1.0 / s.opencv_rate, self._capture)
        self.create_timer(0.02, self._publish_ready)
        self.get_logger().info(f"ingesting {', '.join(s.cameras)} from {s.source} at "
                               f"{s.width}x{s.height}, masks: {s.mask_source}"
                               f"{' (first frame only)' if s.mask_frames == 'first' else ''}")

    def _subscribe_masks(self) -> None:
        """What the masks need: the mask topics, or the empty-table captures; the robot."""
        s = self.settings
        self.masks: dict[str, dict[tuple[int, int], Image]] = {c: {} for c in s.cameras}
        self.mask_labels: dict[str, dict[tuple[int, int], list[str]]] = {c: {} for c in s.cameras}
        self.backgrounds: dict[str, np.ndarray] = {}
        self.pusher: dict[tuple[int, int], np.ndarray] = {}
        self.body: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = {}
        self._estimated = False     # mask_frames first: a scene came, masks are no more sent
        self._episode = -math.inf   # stamp (s) the latest episode began at
        if s.mask_frames == "first":
            self.create_subscription(SceneState, "/osf/scene", self._on_scene, 2)
            self.create_subscription(Header, "/osf/episode", self._on_episode, QoSProfile(
                depth=1, durability=QoSDurabilityPolicy.TRANSIENT_LOCAL))
        if s.mask_source == "topic" and s.source == "topics":
            for cam in s.cameras:
                self.create_subscription(Image, f"/cameras/{cam}/mask",
                                         self._mask_callback(cam), 5)
                self.create_subscription(MaskLabels, f"/cameras/{cam}/mask_labels",
                                         self._labels_callback(cam), 5)
        elif s.mask_source == "background":
            if s.background_dir:
                self.backgrounds = load_backgrounds(s.background_dir, list(s.cameras))
            else:
                subscribe_backgrounds(self, s.cameras, self.backgrounds)
        if s.mask_source == "background" or (s.mask_source == "topic" and s.robot_in_masks):
            self.create_subscription(PointStamped, "/pusher/state", self._on_pusher, 10)
            self.create_subscription(MarkerArray, "/pusher/body", self._on_body, 10)

    # --- calibration -----------------------------------------------------------------------
    def _set_calibration(self, cameras: list[conv.CameraArrays], where: str) -> None:
        found = {c.name: c for c in cameras}
        missing = [c for c in self.settings.cameras if c not in found]
        if missing:
            raise CalibrationFileError(f"{where} has no calibration for {', '.join(missing)}")
        self.calibration = found

    def _on_calibration(self, msg: CameraCalibration) -> None:
        try:
            self._set_calibration([conv.calibrated_camera_to_arrays(c) for c in msg.cameras],
                                  "/osf/calibration")
            self.get_logger().info("calibration received on /osf/calibration")
        except (conv.ConversionError, CalibrationFileError) as err:
            self.get_logger().error(f"ignoring calibration: {err}")

    def _on_scene(self, msg: SceneState) -> None:
        if conv.time_to_seconds(msg.header.stamp) < self._episode - 1e-6:
            return                  # a scene of the episode before
        if not self._estimated:
            self.get_logger().info("the first scene is out: no more masks (mask_frames first)")
        self._estimated = True

    def _on_episode(self, msg: Header) -> None:
        """A new scene on the table: masks again until the estimator's first scene of it."""
        self._episode = conv.time_to_seconds(msg.stamp)
        if self._estimated:
            self.get_logger().info("a new episode: masks until its first scene")
        self._estimated = False

    # --- frames ----------------------------------------------------------------------------
    def _image_callback(self, cam: str):
        def callback(msg: Image) -> None:
            try:
                rgb = conv.image_to_numpy(msg, "rgb8")
            except conv.ConversionError as err:
                self.get_logger().error(f"{cam}: {err}", throttle_duration_sec=5.0)
                return
            key = (msg.header.stamp.sec, msg.header.stamp.nanosec)
            self._keep(self.images[cam], key, (rgb, msg.header))
            self._offer(cam, key)
        return callback

    def _on_pusher(self, msg: PointStamped) -> None:
        try:
            tip = conv.pusher_state_to_array(msg)
        except conv.ConversionError as err:
            self.get_logger().warning(f"pusher state refused: {err}", throttle_duration_sec=5.0)
            return
        self._keep(self.pusher, (msg.header.stamp.sec, msg.header.stamp.nanosec), tip, 50)

    def _on_body(self, msg: MarkerArray) -> None:
        try:
            body = conv.markers_to_capsules(msg)
        except conv.ConversionError as err:
            self.get_logger().warning(f"arm body refused: {err}", throttle_duration_sec=5.0)
            return
        if msg.markers:
            stamp = msg.markers[0].header.stamp
            self._keep(self.body, (stamp.sec, stamp.nanosec), body, 50)

    @staticmethod
    def _at(store: dict, key):
        """A store's entry at a frame's stamp: that stamp's (lock-step publishes them
        together), else the nearest in time (a continuous rig's); None if empty."""
        if key in store:
            return store[key]
        if not store:
            return None
        t = key[0] + key[1] * 1e-9
        return store[min(store, key=lambda k: abs(k[0] + k[1] * 1e-9 - t))]

    def _mask_callback(self, cam: str):
        def callback(msg: Image) -> None:
            key = (msg.header.stamp.sec, msg.header.stamp.nanosec)
            self._keep(self.masks[cam], key, msg)
            self._offer(cam, key)
        return callback

    def _labels_callback(self, cam: str):
        def callback(msg: MaskLabels) -> None:
            key = (msg.header.stamp.sec, msg.header.stamp.nanosec)
            self._keep(self.mask_labels[cam], key, list(msg.labels))
            self._offer(cam, key)
        return callback

    def _offer(self, cam: str, key) -> None:
        """Hand a frame to the bundler once everything of its stamp is here."""
        if key not in self.images[cam]:
            return
        if self.settings.mask_source == "topic" and (
                key not in self.masks[cam] or key not in self.mask_labels[cam]):
            return
        rgb, header = self.images[cam].pop(key)
        self.bundler.add(Frame(cam, key[0] + key[1] * 1e-9, (rgb, key, header)),
                         now=self.get_clock().now().nanoseconds * 1e-9)

    @staticmethod
    def _keep(store: dict, key, value, depth: int = 20) -> None:
        store[key] = value
        while len(store) > depth:
            store.pop(next(iter(store)))

    def _capture(self) -> None:
        now = self.get_clock().now()
        stamp = now.to_msg()
        for cam, source in self.sources.items():
            try:
                rgb = source.read()
            except IngestError as err:
                self.get_logger().error(str(err), throttle_duration_sec=5.0)
                continue
            if rgb is not None:
                self.bundler.add(Frame(cam, now.nanoseconds * 1e-9,
                                       (rgb, (stamp.sec, stamp.nanosec), Header(stamp=stamp))))

    # --- observations ----------------------------------------------------------------------
    def _publish_ready(self) -> None:
        bundle = self.bundler.poll(self.get_clock().now().nanoseconds * 1e-9)
        if bundle is None:
            return
        if bundle.missing:
            self.get_logger().warning(
                f"no frame from {', '.join(bundle.missing)} within {self.settings.timeout} s"
                + ("" if bundle.frames else
                   f"; fewer than {self.bundler.min_views} views, observation dropped"))
        if not bundle.frames:
            return
        if not self.calibration:
            self.get_logger().warning("no calibration yet (calibration_file or "
                                      "/osf/calibration): observation dropped",
                                      throttle_duration_sec=5.0)
            return
        views = []
        for cam, frame in bundle.frames.items():
            try:
                views.append(self._view(cam, *frame.payload))
            except (IngestError, conv.ConversionError) as err:
                self.get_logger().error(f"{cam}: {err}")
        if len(views) < self.bundler.min_views:
            return
        msg = Observation(views=views, step=self.step)
        first = min(bundle.frames.values(), key=lambda f: f.stamp).payload[2]
        msg.header.stamp, msg.header.frame_id = first.stamp, conv.TABLE_FRAME
        self.pub.publish(msg)
        self.step += 1

    def _robot(self, calib, rgb: np.ndarray, key) -> np.ndarray:
        """The robot's silhouette: the pusher and the arm's body, where they were at the
        frame's stamp (none where that is not known)."""
        s, (h, w) = self.settings, rgb.shape[:2]
        out = np.zeros((h, w), bool)
        tip = self._at(self.pusher, key)
        if tip is not None and s.pusher_radius > 0:
            out |= pusher_silhouette(calib, w, h, tip, s.pusher_radius, s.pusher_length)
        body = self._at(self.body, key)
        if body is not None:
            out |= capsule_silhouette(calib, w, h, body[0], body[1] + s.body_margin)
        return out

    def _view(self, cam: str, rgb: np.ndarray, key, header: Header):
        s, calib = self.settings, self.calibration[cam]
        mask, labels = None, []
        if s.mask_frames == "first" and self._estimated:
            pass  # the estimator tracks by appearance alone
        elif s.mask_source == "topic":
            if key not in self.masks[cam] or key not in self.mask_labels[cam]:
                raise IngestError("no mask with the frame's stamp (is the mask topic "
                                  "published?)")
            labels = self.mask_labels[cam][key]
            mask = conv.mask_to_numpy(self.masks[cam][key], labels)
            if s.robot_in_masks:
                mask, labels = label_robot(mask, labels, self._robot(calib, rgb, key))
        elif s.mask_source == "background":
            if cam not in self.backgrounds:
                raise IngestError(f"no empty-table capture for {cam} yet (background_dir or "
                                  f"/cameras/{cam}/background)")
            mask, labels = background_labels(rgb, self.backgrounds[cam],
                                             self._robot(calib, rgb, key), s.robot_in_masks)
        small, small_mask, intr = resize_view(rgb, mask, calib.intrinsics, s.width, s.height)
        view = conv.ViewArrays(cam, small, small_mask, labels, intr, calib.table_from_camera)
        return conv.arrays_to_view(view, Header(stamp=header.stamp, frame_id=cam))


def main(args=None):
    run_node("camera_ingest", CameraIngest, args,
             startup_errors=(CalibrationFileError, IngestError, ValueError))


if __name__ == "__main__":
    main()
