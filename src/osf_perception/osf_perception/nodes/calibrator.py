"""calibrator node: the rig's calibration from board images, on request.

Service ``/osf/calibrate`` (osf_interfaces/Calibrate): reads an image folder, calibrates
(``osf_perception.calibration.calibrate``), writes ``output_file`` atomically and publishes
``/osf/calibration`` (transient local, so late subscribers get it). At start it publishes the
existing ``output_file``, if any. With ``calibrate_on_start``, it calibrates from
``image_folder`` once every rig camera's picture there is newer than ``output_file`` (pictures
taken since the last calibration; the simulated rig's bridge renders them at its start). A
failed calibration is logged and answered with its reason; the file and the last published
calibration stay as they were.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, replace
from pathlib import Path

from rclpy.node import Node
from rclpy.qos import QoSDurabilityPolicy, QoSProfile

from osf_common.nodes.parameters import declare_settings
from osf_common.nodes.runner import run_node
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


@dataclass(frozen=True)
class CalibratorSettings:
    cameras: tuple[str, ...] = ("cam0", "cam1", "cam2")
    intrinsics_file: str = ""
    output_file: str = "calib/rig.yaml"
    image_folder: str = ""
    calibrate_on_start: bool = False
    start_timeout: float = 120.0


PARAMETERS = {
    "cameras": "rig camera names; each needs <name>.png in the image folder",
    "intrinsics_file": "calibration file whose intrinsics the rig cameras keep; empty = "
                       "COLMAP's estimate (sfm route)",
    "output_file": "where the calibration is written (atomically)",
    "image_folder": "default folder of board images",
    "calibrate_on_start": "calibrate from image_folder as soon as every rig camera's picture "
                          "there is newer than output_file",
    "start_timeout": "s to wait at start for those pictures before giving up (logged)",
}
CALIBRATION_PARAMETERS = {
    "route": "sfm (COLMAP + PnP) or pnp (the board alone)",
    "threads": "COLMAP threads",
    "seed": "COLMAP's random seed",
}
BOARD_PARAMETERS = {
    "squares_x": "board squares along its width",
    "squares_y": "board squares along its height",
    "square": "printed square side, metres",
    "marker": "printed marker side, metres",
    "dictionary": "ArUco dictionary",
    "table_from_board": "board's top-left corner pose on the table [x, y, z, qx, qy, qz, qw]",
}


class Calibrator(Node):
    def __init__(self):
        super().__init__("calibrator")
        s = self.rig_settings = declare_settings(self, CalibratorSettings(), PARAMETERS)
        self.cameras, self.intrinsics_file = list(s.cameras), s.intrinsics_file
        self.output_file, self.image_folder = s.output_file, s.image_folder
        target = declare_settings(self, CharucoTarget(), BOARD_PARAMETERS, prefix="board.")
        self.settings = declare_settings(self, CalibrationSettings(target),
                                         CALIBRATION_PARAMETERS)
        latched = QoSProfile(depth=1, durability=QoSDurabilityPolicy.TRANSIENT_LOCAL)
        self.pub = self.create_publisher(CameraCalibration, "/osf/calibration", latched)
        self.create_service(Calibrate, "/osf/calibrate", self._on_calibrate)
        try:
            existing = load_calibration(self.output_file)
            self.pub.publish(self._message(existing))
            self.get_logger().info(f"published the existing calibration {self.output_file}")
        except CalibrationFileError as err:
            self.get_logger().info(f"no calibration published yet ({err})")
        self._start_wait = None
        if s.calibrate_on_start:
            if not s.image_folder:
                raise ValueError("calibrate_on_start needs an image_folder")
            self._started = time.monotonic()
            self._start_wait = self.create_timer(1.0, self._calibrate_when_pictures_come)

    def _fresh_pictures(self) -> bool:
        folder, out = Path(self.image_folder), Path(self.output_file)
        since = out.stat().st_mtime if out.exists() else -1.0
        pictures = [folder / f"{name}.png" for name in self.cameras]
        return all(p.exists() and p.stat().st_mtime > since for p in pictures)

    def _calibrate_when_pictures_come(self) -> None:
        if self._fresh_pictures():
            self._start_wait.cancel()
            answer = self._on_calibrate(Calibrate.Request(), Calibrate.Response())
            if answer.success:
                self.get_logger().info("calibrated at start")
        elif time.monotonic() - self._started > self.rig_settings.start_timeout:
            self._start_wait.cancel()
            self.get_logger().error(
                f"calibrate_on_start: no picture newer than {self.output_file} for every "
                f"camera ({', '.join(self.cameras)}) in {self.image_folder} after "
                f"{self.rig_settings.start_timeout:.0f} s; calibrate with /osf/calibrate")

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
        msg.header.frame_id = conv.TABLE_FRAME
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
    run_node("calibrator", Calibrator, args, startup_errors=(CalibrationFileError, ValueError))


if __name__ == "__main__":
    main()
