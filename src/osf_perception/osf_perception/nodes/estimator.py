"""estimator: /osf/observation in, /osf/scene and /osf/light out, by KiloOSF inverse rendering.

Loads the KiloOSF model of every configured object, estimates the poses of the first observation
(and then the light), tracks every later one, and publishes the scene with each object's bbox
from its occupancy and a confidence from the loss. A debug overlay of the estimate drawn over the
first view goes out on request (``/osf/debug/render_overlay``) and, if ``overlay_period`` is
set, streamed while someone listens: rendered after every scene it took three times the CPU of
the tracking (76 % of the estimator's, profiled in ``make demo``). Serves light re-estimation
and goal-from-image. A ``SceneState`` on ``/osf/prior`` (a detector's poses of every configured
object) starts the next estimate from it: the appendix's real-image search (125 x 15 at sigma
0.05, ``prior.*``) and the refinement, in place of the initial search or of tracking. Bad input
is logged and the last good estimate kept. An object no view shows keeps its last pose at
confidence 0, and the scene still goes out. A new episode on the latched ``/osf/episode`` (the
bridge's resets; anyone who rearranges the table) drops an estimate made before it: the next
observation stamped from then on is searched afresh.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from rclpy.node import Node
from rclpy.qos import QoSDurabilityPolicy, QoSProfile
from sensor_msgs.msg import Image
from std_msgs.msg import Header
from std_srvs.srv import Trigger

from osf_common.cache import default_cache_dir
from osf_common.nodes.parameters import declare, declare_settings
from osf_common.nodes.runner import run_node
from osf_common.task import TASK_OBJECTS
from osf_interfaces import conversions as conv
from osf_interfaces.msg import LightEstimate, Observation, SceneState
from osf_interfaces.srv import EstimateLight, SetGoalFromImage
from osf_perception.estimation.light import LIGHT_SEARCHES
from osf_perception.estimation.pose import (
    INITIAL_START,
    REAL_FROM_PRIOR,
    REFINE_MASKS,
    REST_TOLERANCE,
    TRACKING_ON_TABLE,
    PoseSearch,
)
from osf_perception.estimation.tracker import (
    EstimationError,
    Tracker,
    TrackerSettings,
    save_poses,
    saved_poses,
)
from osf_perception.ingest import IngestError, load_backgrounds
from osf_perception.kiloosf.model import MODEL_FOLDER, KiloOSF, ModelFileError, model_file
from osf_perception.kiloosf.renderer import render_views
from osf_perception.nodes.backgrounds import subscribe_backgrounds


@dataclass(frozen=True)
class EstimatorSettings:
    objects: tuple[str, ...] = TASK_OBJECTS
    model_dir: str = ""         # empty: the cache's kiloosf folder
    preset: str = "quick"
    background_dir: str = ""
    background_topic: bool = False
    cameras: tuple[str, ...] = ("cam0", "cam1", "cam2")
    seed: int = 0
    lost_after: float = 0.3
    start_turns: tuple[float, ...] = (-15.0, 15.0)
    still_below: float = 0.002
    still_sigma: float = 0.3
    state_file: str = ""
    warm_start_age: float = 30.0
    torch_threads: int = 0      # 0: torch's default (one per core)
    overlay_period: float = 0.0  # s between streamed overlays; 0: only on request


PARAMETERS = {
    "objects": "catalogue names to track",
    "model_dir": "folder of <name>.<preset>.kiloosf.pt; empty = the cache's kiloosf folder",
    "preset": "which trained models to load: quick or full",
    "background_dir": "folder of <camera>.png empty-table captures the appearance loss renders "
                      "over; empty = none",
    "background_topic": "take the empty-table captures from the latched "
                        "/cameras/<cam>/background (the pybullet bridge's) instead",
    "cameras": "cameras with an empty-table capture in background_dir or on its topic",
    "seed": "CMA-ES seed",
    "lost_after": "(1 - IoU) per object: above half of it after tracking an object is searched "
                  "again narrowly; the track is lost (initial search) when that leaves an "
                  "object above it; 0 = never",
    "start_turns": "degrees: tracking's start also tries each object turned by these about "
                   "the vertical, besides its last pose and that pose moved with its masks' "
                   "centre (ours: a push turns a box further than tracking follows); [0.0] = "
                   "none",
    "still_below": "m: an object whose masks' centre moved less since the last observation is "
                   "tracked at still_sigma of tracking.sigma (ours: its estimate settles at "
                   "rest); 0 = every object at tracking.sigma",
    "still_sigma": "the fraction of tracking.sigma for objects at rest (still_below)",
    "state_file": "where the latest estimate is kept for a restarted estimator's warm start "
                  "(relative: in the cache); empty = nowhere",
    "warm_start_age": "a kept estimate older than this many seconds is not used, s",
    "torch_threads": "torch threads for rendering and the searches; 0 = one per core. Where "
                     "another node keeps a core busy (a continuous world rendering its "
                     "cameras), more threads than free cores wait on each other",
    "overlay_period": "stream the debug overlay at most this often (s) while /osf/debug/overlay "
                      "has a subscriber; 0 = only on /osf/debug/render_overlay (each costs "
                      "more CPU than a tracking step)",
}
SEARCH_PARAMETERS = {
    "sigma": "CMA-ES sigma",
    "population": "population",
    "iterations": "iterations (initial: 0 = the triangulated start, no joint search)",
    "loss": "iou, mse or both",
    "image_size": ("render candidates at this longer side, px; 0 = the observation's size", 0),
    "per_object": "one search per object in turn, the others held (else all jointly)",
    "separable": "ours, iou loss only: one search per object, all at once in the same renders, "
                 "each scored by its own object's (1 - IoU) (else one joint search)",
    "yaw_sweep": "after the search, try each object at this many yaws over half a turn about "
                 "its estimate and search again from a winner; 0 = off",
    "rest_prior": "weight of each object's tilt off its nearest resting pose beyond "
                  f"{math.degrees(REST_TOLERANCE):g} degrees in the loss (ours: objects rest "
                  "on the table; tracking's also holds in its searches again of strays); 0 = "
                  "free 6-DoF (the appendix)",
}
LIGHT_PARAMETERS = {
    "sigma": "light search: CMA-ES sigma (default by light.model: sim 0.8, real 7.5)",
    "population": "light search: population (default by light.model: sim 50, real 15)",
    "iterations": "light search: iterations (default by light.model: sim 3, real 50)",
}


def _checked(s: EstimatorSettings) -> EstimatorSettings:
    if s.torch_threads < 0:
        raise ValueError(f"torch_threads must be 0 (default) or more, got {s.torch_threads}")
    if not s.overlay_period >= 0:
        raise ValueError(f"overlay_period must be 0 (off) or more seconds, got "
                         f"{s.overlay_period}")
    if not (s.still_below >= 0 and 0 < s.still_sigma <= 1):
        raise ValueError(f"still_below must be 0 (off) or more metres and still_sigma in "
                         f"(0, 1], got {s.still_below} and {s.still_sigma}")
    return s


class Estimator(Node):
    def __init__(self):
        super().__init__("estimator")
        self.settings, tracker_settings = self._read_parameters()
        s = self.settings
        model_dir = Path(s.model_dir or default_cache_dir() / MODEL_FOLDER).expanduser()
        models = [KiloOSF.load(model_dir / model_file(name, s.preset), name)
                  for name in s.objects]
        backgrounds = load_backgrounds(s.background_dir, list(s.cameras)) \
            if s.background_dir else None
        self.tracker = Tracker(models, tracker_settings, backgrounds)
        self.latest_views = None
        self._latest_header = None
        self._overlay_time = -float("inf")
        self.state_file = (Path(default_cache_dir()) / s.state_file).expanduser() \
            if s.state_file else None
        self._estimated_at = -math.inf   # stamp (s) of what the estimate was made from
        self._episode = -math.inf        # stamp (s) the latest episode began at
        if self.state_file is not None:
            poses, why, self._estimated_at = saved_poses(
                self.state_file, list(s.objects), s.warm_start_age, time.time())
            if poses is not None:
                self.tracker.warm_start(poses)
            self.get_logger().info(why)
        self._light_published = None
        self._last_scene: SceneState | None = None
        self.scene_pub = self.create_publisher(SceneState, "/osf/scene", 5)
        self.goal_pub = self.create_publisher(SceneState, "/osf/goal", 5)
        self.light_pub = self.create_publisher(LightEstimate, "/osf/light", 5)
        self.overlay_pub = self.create_publisher(Image, "/osf/debug/overlay", 2)
        self.create_subscription(Observation, "/osf/observation", self._on_observation, 2)
        self.create_subscription(SceneState, "/osf/prior", self._on_prior, 2)
        self.create_subscription(Header, "/osf/episode", self._on_episode, QoSProfile(
            depth=1, durability=QoSDurabilityPolicy.TRANSIENT_LOCAL))
        if s.background_topic:
            subscribe_backgrounds(self, s.cameras, self.tracker.backgrounds)
        self.create_service(EstimateLight, "/osf/estimate_light", self._on_estimate_light)
        self.create_service(SetGoalFromImage, "/osf/set_goal_from_image", self._on_goal)
        self.create_service(Trigger, "/osf/debug/render_overlay", self._on_render_overlay)
        self.get_logger().info(f"estimating {', '.join(s.objects)} with {s.preset} models "
                               f"from {model_dir}")

    def _read_parameters(self) -> tuple[EstimatorSettings, TrackerSettings]:
        s = _checked(declare_settings(self, EstimatorSettings(), PARAMETERS))
        if s.torch_threads:
            torch.set_num_threads(s.torch_threads)

        def search(prefix, defaults: PoseSearch) -> PoseSearch:
            try:
                return declare_settings(self, defaults, SEARCH_PARAMETERS, prefix=f"{prefix}.")
            except ValueError as err:
                raise ValueError(f"{prefix}.*: {err}") from err

        light_model = declare(self, "light.model", "sim", "sim (a distant light, appendix 3.2), "
                              "real (a 7-D spotlight, appendix 7) or none (keep the default "
                              "light); the light.* search defaults follow it")
        light = None
        if light_model != "none":
            if light_model not in LIGHT_SEARCHES:
                raise ValueError(f"light.model must be one of {sorted(LIGHT_SEARCHES)} or "
                                 f"none, got {light_model!r}")
            light = declare_settings(self, LIGHT_SEARCHES[light_model], LIGHT_PARAMETERS,
                                     prefix="light.")
            self.get_logger().info(f"light: the {light.model} model, {light.iterations} x "
                                   f"{light.population} at sigma {light.sigma}")
        refine = declare(self, "refine.enabled", True, "after the initial search, a narrow "
                         "per-object one (ours; false = the appendix's search only)")
        return s, TrackerSettings(
            initial=search("initial", INITIAL_START),
            refine=search("refine", REFINE_MASKS) if refine else None,
            tracking=search("tracking", TRACKING_ON_TABLE), prior=search("prior", REAL_FROM_PRIOR),
            light=light, seed=s.seed,
            lost_after=s.lost_after or None, start_turns=s.start_turns,
            still_below=s.still_below or None, still_sigma=s.still_sigma)

    # --- callbacks -------------------------------------------------------------------------
    def _views(self, msg: Observation):
        views = []
        for view in msg.views:
            try:
                views.append(conv.view_to_arrays(view))
            except conv.ConversionError as err:
                self.get_logger().error(f"dropping a view: {err}")
        if not views:
            raise EstimationError("the observation holds no usable views")
        return views

    def _on_prior(self, msg: SceneState) -> None:
        try:
            if msg.header.frame_id not in ("", conv.TABLE_FRAME):
                raise ValueError(f"its poses are in frame {msg.header.frame_id!r}, not "
                                 f"{conv.TABLE_FRAME!r}")
            prior = conv.scene_to_arrays(msg)
            missing = [n for n in self.tracker.names if n not in prior.names]
            if missing:
                raise ValueError(f"it has no pose for {', '.join(missing)} (it names "
                                 f"{', '.join(prior.names) or 'no object'})")
            order = [prior.names.index(n) for n in self.tracker.names]
            self.tracker.set_prior(prior.poses[order])
        except (conv.ConversionError, ValueError) as err:
            self.get_logger().error(f"ignoring the pose prior: {err}")
            return
        self.get_logger().info("pose prior received: the next estimate starts from it")

    def _on_episode(self, msg: Header) -> None:
        self._episode = conv.time_to_seconds(msg.stamp)
        self.get_logger().info(f"a new episode from {self._episode:.3f}")

    def _start_episode(self, stamp: float) -> None:
        """An observation of an episode newer than the estimate: estimate it afresh."""
        if self._estimated_at < self._episode <= stamp + 1e-6:
            if self.tracker.state.poses is not None:
                self.get_logger().info("a new episode: its scene is estimated afresh")
            self.tracker.forget()
            self._estimated_at = stamp

    def _on_observation(self, msg: Observation) -> None:
        if self._last_scene is not None and msg.header.stamp == self._last_scene.header.stamp:
            # A state the world sent again (lock-step's recovery of a lost message) is not
            # estimated again: that took CPU from the planner while it planned. Its scene,
            # which may be what was lost, is sent again.
            self.scene_pub.publish(self._last_scene)
            self.get_logger().info(f"observation {msg.step}: the state of the last estimate "
                                   "(same stamp), its scene sent again",
                                   throttle_duration_sec=30.0)
            return
        self._start_episode(conv.time_to_seconds(msg.header.stamp))
        st = self.tracker.state
        before = (st.reinitialised, st.found_narrowly, st.warm, st.from_prior, st.warm_refused)
        try:
            views = self._views(msg)
            result = self.tracker.update(views)
        except (EstimationError, ValueError) as err:
            self.get_logger().error(f"observation {msg.step}: {err}")
            return
        self._estimated_at = conv.time_to_seconds(msg.header.stamp)
        self.latest_views, self._latest_header = views, msg.header
        self._log_update(msg.step, before, result)
        self.get_logger().info(f"observation {msg.step}: loss {result.loss:.3f} in "
                               f"{result.seconds:.2f} s", throttle_duration_sec=2.0)
        if not self.context.ok():  # shut down while estimating
            return
        scene = self._scene(result, self.tracker.confidences(result, len(views)), msg.step,
                            msg.header.stamp)
        self.scene_pub.publish(scene)
        self._last_scene = scene
        if self.state_file is not None:
            try:
                save_poses(self.state_file, self.tracker.names, result.poses, time.time())
            except OSError as err:
                self.get_logger().error(f"cannot keep the estimate in {self.state_file}: {err}",
                                        throttle_duration_sec=10.0)
        self._update_light(views, msg)
        self._stream_overlay(views[0], msg.header)

    def _log_update(self, step: int, before: tuple, result) -> None:
        """What the update had to do beyond tracking: a prior, a narrow search, a lost track."""
        st, (searched, narrow, warm, priors, refused) = self.tracker.state, before
        if st.hidden:
            self.get_logger().warning(f"observation {step}: no view shows "
                                      f"{', '.join(st.hidden)}: kept at the last pose seen "
                                      "(confidence 0)", throttle_duration_sec=5.0)
        if st.warm_refused > refused:
            self.get_logger().info(f"observation {step}: the warm start does not fit the "
                                   "masks: searched from nothing")
        if st.from_prior > priors:
            prior = self.tracker.settings.prior
            self.get_logger().info(f"observation {step}: estimated from the pose prior "
                                   f"({prior.iterations} x {prior.population}) in "
                                   f"{result.seconds:.2f} s")
        elif st.found_narrowly > narrow:
            self.get_logger().info(f"observation {step}: tracking left "
                                   f"{', '.join(st.strays)} off the masks"
                                   f"{' (warm start)' if warm else ''}; the narrow search "
                                   "found them again")
        elif st.reinitialised > searched:
            self.get_logger().warning(f"observation {step}: the track was lost"
                                      f"{' (warm start)' if warm else ''}; searched again "
                                      "from the start")

    def _stream_overlay(self, view, header) -> None:
        period = self.settings.overlay_period
        if period > 0 and self.overlay_pub.get_subscription_count() > 0 \
                and time.monotonic() - self._overlay_time >= period:
            self._publish_overlay(view, header)

    def _update_light(self, views, msg: Observation) -> None:
        """After the first scene, so the planner need not wait for the light search."""
        st = self.tracker.state
        if self.tracker.light_due:
            try:
                self.tracker.estimate_light(views)
            except (EstimationError, ValueError) as err:
                self.get_logger().error(f"observation {msg.step}: light: {err}")
        if st.light_fit is not None and st.light_fit is not self._light_published:
            self._light_published = st.light_fit
            self.light_pub.publish(self._light_msg(msg.header.stamp))

    def _scene(self, result, confidence, step: int, stamp) -> SceneState:
        boxes = [m.bbox for m in self.tracker.models]
        arrays = conv.SceneArrays(list(self.tracker.names), result.poses,
                                  [b[0] for b in boxes], [b[1] for b in boxes],
                                  confidence, np.zeros(3), step)
        return conv.arrays_to_scene(arrays, stamp)

    def _light_msg(self, stamp) -> LightEstimate:
        st = self.tracker.state
        return conv.arrays_to_light(conv.LightArrays(
            st.light.position or st.light.direction, st.light.look_at or (0.0, 0.0, 0.0),
            st.light.intensity, st.light_fit.loss), stamp)

    def _publish_overlay(self, view, header) -> None:
        self._overlay_time = time.monotonic()
        cam = conv.CameraArrays(view.camera_name, view.intrinsics, view.table_from_camera)
        with torch.no_grad():
            out = render_views(self.tracker.models, self.tracker.state.poses, [cam],
                               self.tracker.state.light)
        rgb = view.rgb.astype(np.float32) / 255.0
        drawn = out.alpha[0].numpy()[..., None]
        blend = rgb * (1 - 0.6 * drawn) + out.rgb[0].numpy() * 0.6 * drawn
        self.overlay_pub.publish(conv.numpy_to_image((blend * 255).astype(np.uint8), "rgb8",
                                                     header))

    def _on_estimate_light(self, request, response):
        try:
            views = self._views(request.observation) if request.observation.views else \
                self.latest_views
            if views is None:
                raise EstimationError("no observation received yet")
            estimate = self.tracker.estimate_light(views)
        except (EstimationError, ValueError) as err:
            response.success, response.message = False, str(err)
            return response
        response.light = self._light_msg(self.get_clock().now().to_msg())
        self.light_pub.publish(response.light)
        response.success, response.message = True, f"light loss {estimate.loss:.4f}"
        return response

    def _on_render_overlay(self, request, response):
        """The latest estimate over the first view of its observation, on /osf/debug/overlay
        with that observation's header (so a caller knows which state it shows)."""
        if self.latest_views is None or self.tracker.state.poses is None:
            response.success, response.message = False, "no estimate yet"
            return response
        self._publish_overlay(self.latest_views[0], self._latest_header)
        response.success = True
        response.message = f"overlay of observation stamped " \
                           f"{conv.time_to_seconds(self._latest_header.stamp):.3f}"
        return response

    def _on_goal(self, request, response):
        try:
            views = self._views(request.goal_observation)
            result = self.tracker.estimate_goal(views)
        except (EstimationError, ValueError) as err:
            response.success, response.message = False, str(err)
            return response
        conf = [self.tracker.confidence(result, len(views))] * len(self.tracker.names)
        response.goal = self._scene(result, conf, 0, self.get_clock().now().to_msg())
        self.goal_pub.publish(response.goal)
        response.success, response.message = True, f"goal loss {result.loss:.3f}"
        return response


def main(args=None):
    run_node("estimator", Estimator, args, startup_errors=(ModelFileError, IngestError,
                                                          ValueError))


if __name__ == "__main__":
    main()
