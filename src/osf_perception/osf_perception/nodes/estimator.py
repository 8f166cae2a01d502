"""estimator: /osf/observation in, /osf/scene and /osf/light out, by KiloOSF inverse rendering.

Loads the KiloOSF model of every configured object, estimates the poses of the first observation
(and then the light), tracks every later one, and publishes the scene with each object's bbox
from its occupancy and a confidence from the loss, plus a debug overlay of the estimate drawn over
the first view. Serves light re-estimation and goal-from-image. Bad input is logged and the last
good estimate kept.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import rclpy
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from sensor_msgs.msg import Image

from osf_interfaces import conversions as conv
from osf_interfaces.msg import LightEstimate, Observation, SceneState
from osf_interfaces.srv import EstimateLight, SetGoalFromImage
from osf_perception.estimation.light import LightSearch
from osf_perception.estimation.pose import PoseSearch
from osf_perception.estimation.tracker import EstimationError, Tracker, TrackerSettings
from osf_perception.ingest import IngestError, load_backgrounds
from osf_perception.kiloosf.model import KiloOSF, ModelFileError
from osf_perception.kiloosf.renderer import render_views


@dataclass(frozen=True)
class EstimatorSettings:
    objects: tuple[str, ...]
    model_dir: str
    preset: str
    tracker: TrackerSettings
    background_dir: str
    cameras: list[str]


class Estimator(Node):
    def __init__(self):
        super().__init__("estimator")
        self.settings = s = self._read_parameters()
        models = []
        for name in s.objects:
            path = Path(s.model_dir).expanduser() / f"{name}.{s.preset}.kiloosf.pt"
            models.append(KiloOSF.load(path, name))
        backgrounds = load_backgrounds(s.background_dir, s.cameras) if s.background_dir else None
        self.tracker = Tracker(models, s.tracker, backgrounds)
        self.latest_views = None
        self.scene_pub = self.create_publisher(SceneState, "/osf/scene", 5)
        self.goal_pub = self.create_publisher(SceneState, "/osf/goal", 5)
        self.light_pub = self.create_publisher(LightEstimate, "/osf/light", 5)
        self.overlay_pub = self.create_publisher(Image, "/osf/debug/overlay", 2)
        self.create_subscription(Observation, "/osf/observation", self._on_observation, 2)
        self.create_service(EstimateLight, "/osf/estimate_light", self._on_estimate_light)
        self.create_service(SetGoalFromImage, "/osf/set_goal_from_image", self._on_goal)
        self.get_logger().info(f"estimating {', '.join(s.objects)} with {s.preset} models "
                               f"from {s.model_dir}")

    def _read_parameters(self) -> EstimatorSettings:
        def declare(name, default, description):
            return self.declare_parameter(
                name, default, ParameterDescriptor(description=description)).value

        def search(prefix, sigma, population, iterations, loss, per_object=False, yaw_sweep=0):
            size = int(declare(f"{prefix}.image_size", 0, f"{prefix}: render candidates at "
                               "this longer side, px; 0 = the observation's size"))
            return PoseSearch(
                float(declare(f"{prefix}.sigma", sigma, f"{prefix} search: CMA-ES sigma")),
                int(declare(f"{prefix}.population", population, f"{prefix}: population")),
                int(declare(f"{prefix}.iterations", iterations, f"{prefix}: iterations")),
                declare(f"{prefix}.loss", loss, f"{prefix}: iou, mse or both"), size or None,
                bool(declare(f"{prefix}.per_object", per_object, f"{prefix}: one search per "
                             "object in turn, the others held (else all jointly)")),
                int(declare(f"{prefix}.yaw_sweep", yaw_sweep, f"{prefix}: after the search, "
                            "try each object at this many yaws over half a turn about its "
                            "estimate and search again from a winner; 0 = off")))

        from osf_sim_bridge.shards import default_cache_dir

        objects = tuple(declare("objects", ["003_cracker_box", "006_mustard_bottle",
                                            "010_potted_meat_can"], "catalogue names to track"))
        model_dir = declare("model_dir", "", "folder of <name>.<preset>.kiloosf.pt; empty = "
                            "the cache's kiloosf folder")
        preset = declare("preset", "quick", "which trained models to load: quick or full")
        background_dir = declare("background_dir", "", "folder of <camera>.png empty-table "
                                 "captures the appearance loss renders over; empty = none")
        cameras = list(declare("cameras", ["cam0", "cam1", "cam2"], "cameras with an "
                               "empty-table capture in background_dir"))
        light_model = declare("light.model", "sim", "sim, real or none (keep the default "
                              "light)")
        light = None
        if light_model != "none":
            light = LightSearch(light_model,
                                float(declare("light.sigma", 0.8, "light search: sigma")),
                                int(declare("light.population", 50, "light: population")),
                                int(declare("light.iterations", 3, "light: iterations")))
        tracker = TrackerSettings(
            initial=search("initial", 0.2, 500, 10, "iou"),
            refine=(search("refine", 0.01, 16, 8, "iou", per_object=True, yaw_sweep=24)
                    if declare("refine.enabled", True, "after the initial search, a narrow "
                               "per-object one (ours; false = the appendix's search only)")
                    else None),
            tracking=search("tracking", 0.01, 50, 2, "iou"),
            light=light, seed=int(declare("seed", 0, "CMA-ES seed")))
        return EstimatorSettings(objects, model_dir or str(default_cache_dir() / "kiloosf"),
                                 preset, tracker, background_dir, cameras)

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

    def _on_observation(self, msg: Observation) -> None:
        try:
            views = self._views(msg)
            first = self.tracker.state.poses is None
            result = self.tracker.update(views)
        except (EstimationError, ValueError) as err:
            self.get_logger().error(f"observation {msg.step}: {err}")
            return
        self.latest_views = views
        self.get_logger().info(f"observation {msg.step}: loss {result.loss:.3f} in "
                               f"{result.seconds:.2f} s", throttle_duration_sec=2.0)
        if not self.context.ok():  # shut down while estimating
            return
        if first and self.tracker.state.light_estimate is not None:
            self.light_pub.publish(self._light_msg(msg.header.stamp))
        scene = self._scene(result, len(views), msg.step, msg.header.stamp)
        self.scene_pub.publish(scene)
        self._publish_overlay(views[0], msg.header)

    def _scene(self, result, views: int, step: int, stamp) -> SceneState:
        boxes = [m.bbox for m in self.tracker.models]
        conf = self.tracker.confidence(result, views)
        arrays = conv.SceneArrays(list(self.tracker.names), result.poses,
                                  [b[0] for b in boxes], [b[1] for b in boxes],
                                  [conf] * len(boxes), np.zeros(3), step)
        return conv.arrays_to_scene(arrays, stamp)

    def _light_msg(self, stamp) -> LightEstimate:
        st = self.tracker.state
        msg = LightEstimate()
        msg.header.stamp, msg.header.frame_id = stamp, conv.TABLE_FRAME
        p = st.light.position or st.light.direction
        msg.position.x, msg.position.y, msg.position.z = (float(v) for v in p)
        look = st.light.look_at or (0.0, 0.0, 0.0)
        msg.look_at.x, msg.look_at.y, msg.look_at.z = (float(v) for v in look)
        msg.intensity = float(st.light.intensity)
        msg.loss = float(st.light_estimate.loss)
        return msg

    def _publish_overlay(self, view, header) -> None:
        cam = conv.CameraArrays(view.camera_name, view.intrinsics, view.table_from_camera)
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

    def _on_goal(self, request, response):
        try:
            views = self._views(request.goal_observation)
            result = self.tracker.estimate_goal(views)
        except (EstimationError, ValueError) as err:
            response.success, response.message = False, str(err)
            return response
        response.goal = self._scene(result, len(views), 0, self.get_clock().now().to_msg())
        self.goal_pub.publish(response.goal)
        response.success, response.message = True, f"goal loss {result.loss:.3f}"
        return response


def main(args=None):
    rclpy.init(args=args)
    node = None
    try:
        node = Estimator()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (ModelFileError, IngestError, ValueError) as err:
        print(f"estimator: {err}", flush=True)
        raise SystemExit(2) from None
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
