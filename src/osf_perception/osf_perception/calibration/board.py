"""The calibration target: a ChArUco board lying at a known place on the table.

A ChArUco board is a chessboard whose white squares hold ArUco markers: the markers say which
corner is which even when the board is partly hidden, the chessboard corners give sub-pixel
points. The board frame is OpenCV's: origin at the board's top-left corner, x along its columns,
y down its rows, z into the board; ``table_from_board`` places it on the table (face up, that
frame is turned half a turn about x from the table's).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from osf_interfaces.arrays import pose_to_matrix


class TargetError(ValueError):
    """The board is not seen well enough in an image; the text says what was found."""


def face_up(corner_xy: tuple[float, float], yaw: float = 0.0, z: float = 0.0) -> np.ndarray:
    """table_from_board of a board lying face up with its top-left corner at ``corner_xy``,
    its columns along the table's x axis turned by ``yaw``."""
    rot = Rotation.from_euler("z", yaw) * Rotation.from_euler("x", np.pi)
    return np.array([*corner_xy, z, *rot.as_quat()])


@dataclass(frozen=True)
class CharucoTarget:
    squares_x: int = 7
    squares_y: int = 5
    square: float = 0.04                  # metres, as printed
    marker: float = 0.03
    dictionary: str = "DICT_5X5_100"
    # face up at the table centre, printed on a sheet 0.5 mm thick
    table_from_board: tuple[float, ...] = tuple(face_up((-0.14, 0.10), z=0.0005))
    min_corners: int = 6                  # fewer seen corners than this: not a usable view
    _cache: dict = field(default_factory=dict, compare=False, repr=False)

    def __post_init__(self):
        if not hasattr(cv2.aruco, self.dictionary):
            raise ValueError(f"unknown ArUco dictionary {self.dictionary!r}")
        if not 0 < self.marker < self.square:
            raise ValueError(f"the marker ({self.marker} m) must be smaller than the square "
                             f"({self.square} m)")
        if len(self.table_from_board) != 7:
            raise ValueError("table_from_board must be [x, y, z, qx, qy, qz, qw]")

    @property
    def size(self) -> tuple[float, float]:
        return self.squares_x * self.square, self.squares_y * self.square

    @property
    def board(self) -> cv2.aruco.CharucoBoard:
        if "board" not in self._cache:
            d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
            self._cache["board"] = cv2.aruco.CharucoBoard(
                (self.squares_x, self.squares_y), self.square, self.marker, d)
        return self._cache["board"]

    def image(self, pixels_per_metre: float = 2000.0) -> np.ndarray:
        """(H, W, 3) RGB picture of the board, edge to edge, for printing or a simulated decal."""
        w, h = self.size
        gray = self.board.generateImage((round(w * pixels_per_metre),
                                         round(h * pixels_per_metre)), marginSize=0)
        return np.repeat(gray[..., None], 3, axis=-1)

    def board_to_table(self, points: np.ndarray) -> np.ndarray:
        m = pose_to_matrix(np.asarray(self.table_from_board, dtype=float))
        return np.asarray(points, dtype=float) @ m[:3, :3].T + m[:3, 3]

    def detect(self, rgb: np.ndarray, where: str = "image") -> Detection:
        """The board's chessboard corners seen in ``rgb``; TargetError if too few."""
        if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
            raise TargetError(f"{where}: expected an (H, W, 3) uint8 RGB image, got "
                              f"{rgb.dtype} {rgb.shape}")
        if "detector" not in self._cache:
            self._cache["detector"] = cv2.aruco.CharucoDetector(self.board)
        gray = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
        corners, ids, _, marker_ids = self._cache["detector"].detectBoard(gray)
        found = 0 if ids is None else len(ids)
        if found < self.min_corners:
            markers = 0 if marker_ids is None else len(marker_ids)
            raise TargetError(f"{where}: the calibration board is not visible enough "
                              f"({markers} markers and {found} corners found, at least "
                              f"{self.min_corners} corners needed)")
        ids = ids.reshape(-1)
        board_points = self.board.getChessboardCorners()[ids].astype(np.float64)
        return Detection(ids, corners.reshape(-1, 2).astype(np.float64), board_points,
                         self.board_to_table(board_points))


@dataclass
class Detection:
    ids: np.ndarray            # (K,) chessboard corner ids
    image_points: np.ndarray   # (K, 2) pixels
    board_points: np.ndarray   # (K, 3) board frame, metres
    table_points: np.ndarray   # (K, 3) table frame, metres

    def __len__(self) -> int:
        return len(self.ids)
