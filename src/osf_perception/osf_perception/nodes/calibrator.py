"""calibrator node: the rig's calibration from board images, on request.

Service ``/osf/calibrate`` (osf_interfaces/Calibrate): reads an image folder, calibrates
(``osf_perception.calibration.calibrate``), writes ``output_file`` atomically and publishes
``/osf/calibration`` (transient local, so late subscribers get it). At start it publishes the
existing ``output_file``, if any. A failed calibration is logged and answered with its reason;
the file and the last published calibration stay as they were.
"""

from __future__ import annotations

import json
from dataclasses import replace

import rclpy
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import QoSDurabilityPolicy, QoSProfile

from osf_interfaces import conversions as conv
from osf_interfaces.calibration_file import CalibrationFileError, load_calibration
from osf_interfaces.msg import CameraCalibration
from osf_interfaces.srv import Calibrate
from osf_perception.calibration.board import CharucoTarget
from osf_perception.calibration.calibrate import (
    CalibrationError,
    CalibrationSettings,
    calibrate,
    write_calibration,
)


class Calibrator(Node):
    def __init__(self):
        super().__init__("calibrator")
        self._read_parameters()
        latched = QoSProfile(depth=1, durability=QoSDurabilityPolicy.TRANSIENT_LOCAL)
        self.pub = self.create_publisher(CameraCalibration, "/osf/calibration", latched)
        self.create_service(Calibrate, "/osf/calibrate", self._on_calibrate)
        try:
            existing = load_calibration(self.output_file)
            self.pub.publish(self._message(existing))
            self.get_logger().info(f"published the existing calibration {self.output_file}")
        except CalibrationFileError as err:
            self.get_logger().info(f"no calibration published yet ({err})")

    def _read_parameters(self) -> None:
        def declare(name, default, description):
            return self.declare_parameter(
                name, default, ParameterDescriptor(description=description)).value

        self.cameras = list(declare("cameras", ["cam0", "cam1", "cam2"], "rig camera names; "
                                    "each needs <name>.png in the image folder"))
        self.intrinsics_file = declare("intrinsics_file", "", "calibration file whose "
                                       "intrinsics the rig cameras keep; empty = COLMAP's "
                                       "estimate (sfm route)")
        self.output_file = declare("output_file", "calib/rig.yaml", "where the calibration is "
                                   "written (atomically)")
        self.image_folder = declare("image_folder", "", "default folder of board images")
        route = declare("route", "sfm", "sfm (COLMAP + PnP) or pnp (the board alone)")
        pose = [float(v) for v in declare(
            "board.table_from_board", list(CharucoTarget().table_from_board),
            "board's top-left corner pose on the table [x, y, z, qx, qy, qz, qw]")]
        target = CharucoTarget(
            int(declare("board.squares_x", 7, "board squares along its width")),
            int(declare("board.squares_y", 5, "board squares along its height")),
            float(declare("board.square", 0.04, "printed square side, metres")),
            float(declare("board.marker", 0.03, "printed marker side, metres")),
            declare("board.dictionary", "DICT_5X5_100", "ArUco dictionary"), tuple(pose))
        self.settings = CalibrationSettings(
            target, route, threads=int(declare("threads", 2, "COLMAP threads")),
            seed=int(declare("seed", 0, "COLMAP's random seed")))

    def _rig(self):
        if not self.intrinsics_file:
            return [(name, None) for name in self.cameras]
        known = {c.name: c.intrinsics for c in load_calibration(self.intrinsics_file)}
        missing = [n for n in self.cameras if n not in known]
        if missing:
            raise CalibrationError(f"{self.intrinsics_file} has no intrinsics for "
                                   f"{', '.join(missing)}")
        return [(name, known[name]) for name in self.cameras]

    def _message(self, cameras) -> CameraCalibration:
        msg = CameraCalibration()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.header.frame_id = "table"
        msg.cameras = [conv.arrays_to_calibrated_camera(c) for c in cameras]
        return msg

    def _on_calibrate(self, request, response):
        folder = request.image_folder or self.image_folder
        try:
            if not folder:
                raise CalibrationError("no image folder given (request or image_folder)")
            settings = self.settings
            if request.route:
                settings = replace(settings, route=request.route)
            result = calibrate(folder, self._rig(), settings)
            write_calibration(self.output_file, result, folder)
        except (CalibrationError, CalibrationFileError, ValueError, OSError) as err:
            self.get_logger().error(f"calibration failed: {err}")
            response.success, response.message = False, str(err)
            return response
        response.calibration = self._message(result.cameras)
        self.pub.publish(response.calibration)
        summary = json.dumps(result.report["cameras"])
        self.get_logger().info(f"calibrated {len(result.cameras)} cameras into "
                               f"{self.output_file}: {summary}")
        response.success = True
        response.message = f"wrote {self.output_file}; {summary}"
        return response


def main(args=None):
    rclpy.init(args=args)
    node = None
    try:
        node = Calibrator()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (CalibrationFileError, ValueError) as err:
        print(f"calibrator: {err}", flush=True)
        raise SystemExit(2) from None
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
