"""One fully populated sample of every own message, service and action type.

Built deterministically so a publisher process and a test process construct the same values, and
every field, nested ones included, carries something that a lossy transport would change.
"""

from __future__ import annotations

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point

from osf_interfaces import conversions as conv
from osf_interfaces.action import PushToGoal
from osf_interfaces.msg import (
    CalibratedCamera,
    CameraCalibration,
    LightEstimate,
    MaskLabels,
    ObjectState,
    Observation,
    SceneState,
    View,
)
from osf_interfaces.srv import EstimateLight, ResetEpisode, SetGoalFromImage

STAMP = Time(sec=1_700_000_123, nanosec=456_789)


def _header(msg):
    msg.header.stamp = STAMP
    msg.header.frame_id = conv.TABLE_FRAME
    return msg


def view(name: str = "cam0", width: int = 7, height: int = 5) -> View:
    rng = np.random.default_rng(sum(map(ord, name)))
    k = np.array([[400.5, 0.0, width / 2], [0.0, 401.25, height / 2], [0.0, 0.0, 1.0]])
    arrays = conv.ViewArrays(
        camera_name=name,
        rgb=rng.integers(0, 256, (height, width, 3), dtype=np.uint8),
        mask=rng.integers(0, 3, (height, width), dtype=np.uint8),
        labels=["003_cracker_box", "005_tomato_soup_can"],
        intrinsics=conv.Intrinsics(width, height, k, [0.01, -0.02, 0.001, 0.002, 0.003]),
        table_from_camera=np.array([0.4, -0.3, 0.5, 0.1, 0.8, -0.2, 0.3]))
    return conv.arrays_to_view(arrays, _header(Observation()).header)


def object_state(name: str = "003_cracker_box", x: float = 0.05) -> ObjectState:
    return conv.arrays_to_scene(conv.SceneArrays(
        [name], [[x, -0.02, 0.11, 0.0, 0.0, 0.38268343, 0.92387953]],
        [[-0.08, -0.03, -0.107]], [[0.08, 0.03, 0.107]], [0.875])).objects[0]


def scene_state(step: int = 4) -> SceneState:
    msg = _header(SceneState())
    msg.step = step
    msg.objects = [object_state("003_cracker_box", 0.05), object_state("006_mustard_bottle", -0.1)]
    msg.pusher_position.x, msg.pusher_position.y, msg.pusher_position.z = 0.12, -0.07, 0.02
    return msg


def observation() -> Observation:
    msg = _header(Observation())
    msg.step = 3
    msg.views = [view("cam0"), view("cam1", 4, 3)]
    return msg


def calibration() -> CameraCalibration:
    msg = _header(CameraCalibration())
    for name, err in (("cam0", 0.31), ("cam1", -1.0)):
        cam = conv.arrays_to_calibrated_camera(conv.CameraArrays(
            name, conv.Intrinsics(640, 480, [[615.0, 0, 319.5], [0, 615.5, 239.5], [0, 0, 1]]),
            np.array([0.0, -0.6, 0.45, -0.9, 0.0, 0.0, 0.43]), err))
        msg.cameras.append(cam)
    return msg


def light() -> LightEstimate:
    msg = _header(LightEstimate())
    msg.position.x, msg.position.y, msg.position.z = 0.3, -0.7, 0.65
    msg.look_at.x, msg.look_at.y, msg.look_at.z = 0.01, 0.02, 0.0
    msg.intensity = 1.25
    msg.loss = 0.0042
    return msg


def mask_labels() -> MaskLabels:
    return _header(MaskLabels(labels=["003_cracker_box", "024_bowl", "029_plate"]))


# Topic name -> sample message: one topic per own message type.
MESSAGES = {
    "/samples/view": view,
    "/samples/observation": observation,
    "/samples/calibrated_camera": lambda: calibration().cameras[0],
    "/samples/calibration": calibration,
    "/samples/light": light,
    "/samples/object_state": object_state,
    "/samples/scene_state": scene_state,
    "/samples/mask_labels": mask_labels,
}

MESSAGE_TYPES = {
    "/samples/view": View, "/samples/observation": Observation,
    "/samples/calibrated_camera": CalibratedCamera, "/samples/calibration": CameraCalibration,
    "/samples/light": LightEstimate, "/samples/object_state": ObjectState,
    "/samples/scene_state": SceneState, "/samples/mask_labels": MaskLabels,
    "/samples/latched": CameraCalibration,
}
# Published once by the peer, transient local, before its services exist (not in MESSAGES).
LATCHED_TOPIC = "/samples/latched"


def reset_request() -> ResetEpisode.Request:
    return ResetEpisode.Request(seed=1234, object_names=["003_cracker_box", "006_mustard_bottle"],
                                object_poses=[conv.array_to_pose([0.1, -0.05, 0.08, 0, 0, 0, 1]),
                                              conv.array_to_pose([-0.1, 0.0, 0.09, 0, 0, 0.6,
                                                                  0.8])],
                                pusher_position=Point(x=0.2, y=-0.2))


def reset_response() -> ResetEpisode.Response:
    return ResetEpisode.Response(success=True, message="reset", scene=scene_state(0))


def light_request() -> EstimateLight.Request:
    return EstimateLight.Request(observation=observation())


def light_response() -> EstimateLight.Response:
    return EstimateLight.Response(success=True, message="estimated", light=light())


def goal_request() -> SetGoalFromImage.Request:
    return SetGoalFromImage.Request(goal_observation=observation())


def goal_response() -> SetGoalFromImage.Response:
    return SetGoalFromImage.Response(success=True, message="goal set", goal=scene_state(0))


# Service name -> (type, sample request, sample response).
SERVICES = {
    "/samples/reset_episode": (ResetEpisode, reset_request, reset_response),
    "/samples/estimate_light": (EstimateLight, light_request, light_response),
    "/samples/set_goal_from_image": (SetGoalFromImage, goal_request, goal_response),
}

ACTION_NAME = "/samples/push_to_goal"
FEEDBACK_STEPS = 3


def push_goal() -> PushToGoal.Goal:
    return PushToGoal.Goal(goal=scene_state(0), position_tolerance=0.02, max_steps=30)


def push_feedback(step: int) -> PushToGoal.Feedback:
    return PushToGoal.Feedback(step=step, mean_position_error=0.1 / step,
                               state_stamp=Time(sec=40 + step, nanosec=5_000_000),
                               pusher_position=Point(x=0.01 * step, y=-0.02, z=0.015))


def push_result() -> PushToGoal.Result:
    return PushToGoal.Result(success=False, message="max steps", steps=FEEDBACK_STEPS,
                             object_names=["003_cracker_box", "006_mustard_bottle"],
                             final_position_errors=[0.031, 0.0125],
                             final_orientation_errors=[0.2, 3.1])
