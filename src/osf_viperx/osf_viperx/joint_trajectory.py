"""Time-parametrised joint paths, and a follower with joint_trajectory_controller's semantics.

The driver plans in ``JointPath``s (it must know where it has told the arm to be at any moment,
to start the next path there), and the simulated arm's controller follows the same objects: a new
trajectory replaces the old one, starting from wherever the old one had got to (or, stamped, from
where the new one says to be at that moment, however late it came), positions are interpolated
linearly between points (what ros2_control's joint_trajectory_controller does for position-only
points), and the last point is held.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


class TrajectoryError(ValueError):
    """A trajectory that cannot be followed; the text says what is wrong with it."""


@dataclass(frozen=True)
class JointPath:
    """Positions (K, J) to reach at absolute times (K,), strictly increasing; held after the
    last and before the first."""
    times: np.ndarray
    positions: np.ndarray

    def __post_init__(self):
        t = np.asarray(self.times, dtype=float).reshape(-1)
        q = np.asarray(self.positions, dtype=float)
        if q.ndim != 2 or q.shape[0] != t.size or t.size == 0:
            raise TrajectoryError(f"a joint path needs K times and (K, J) positions, got "
                                  f"{t.shape} and {q.shape}")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(q))):
            raise TrajectoryError("a joint path holds NaN or infinite values")
        if np.any(np.diff(t) <= 0):
            raise TrajectoryError("the times of a joint path must strictly increase")
        object.__setattr__(self, "times", t)
        object.__setattr__(self, "positions", q)

    @classmethod
    def hold(cls, q, now: float) -> JointPath:
        return cls(np.array([now]), np.asarray(q, dtype=float)[None])

    @property
    def start(self) -> float:
        return float(self.times[0])

    @property
    def end(self) -> float:
        return float(self.times[-1])

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Positions and velocities at absolute time ``t``."""
        times, q = self.times, self.positions
        if t <= times[0] or times.size == 1:
            return q[0].copy(), np.zeros(q.shape[1])
        if t >= times[-1]:
            return q[-1].copy(), np.zeros(q.shape[1])
        k = int(np.searchsorted(times, t, side="right")) - 1
        span = times[k + 1] - times[k]
        s = (t - times[k]) / span
        return q[k] + s * (q[k + 1] - q[k]), (q[k + 1] - q[k]) / span

    def max_speeds(self) -> np.ndarray:
        """(J,) the largest speed of each joint over the path."""
        if self.times.size < 2:
            return np.zeros(self.positions.shape[1])
        rates = np.abs(np.diff(self.positions, axis=0)) / np.diff(self.times)[:, None]
        return rates.max(axis=0)

    def points_after(self, now: float, lead: float) -> tuple[np.ndarray, np.ndarray]:
        """(times from ``now``, positions) of the points still ahead, as a JointTrajectory
        carries them; a path already over becomes its last point ``lead`` seconds ahead (a
        controller starts from its current state, so a zero time would be no motion spec)."""
        ahead = self.times > now + 1e-9
        if not ahead.any():
            return np.array([lead]), self.positions[-1:].copy()
        return self.times[ahead] - now, self.positions[ahead].copy()


class TrajectoryFollower:
    """The desired joint state of a joint_trajectory_controller that has been sent paths."""

    def __init__(self, joint_names, initial):
        self.joint_names = tuple(joint_names)
        initial = np.asarray(initial, dtype=float).reshape(-1)
        if initial.size != len(self.joint_names) or not np.all(np.isfinite(initial)):
            raise TrajectoryError(f"the initial positions must be {len(self.joint_names)} "
                                  f"finite values, got {initial.tolist()}")
        self.path = JointPath.hold(initial, 0.0)

    def accept(self, joint_names, times_from_start, positions, now: float,
               start: float | None = None) -> JointPath:
        """Replace the trajectory: ``positions`` (K, J) in the order of ``joint_names``, reached
        ``times_from_start`` (K,) after ``start`` (a stamped trajectory's start, in this clock;
        None, a zero stamp: on receipt, ``now``). What lies before ``now`` is the past: the path
        begins where the trajectory says to be now, or from the current desired position when
        all of it is ahead. A bad trajectory, or a stamped one already over when it arrives, is
        refused whole and the old one kept."""
        names = tuple(joint_names)
        if sorted(names) != sorted(self.joint_names):
            raise TrajectoryError(f"trajectory joints {list(names)} do not match the "
                                  f"controller's {list(self.joint_names)}")
        positions = np.asarray(positions, dtype=float)
        times = np.asarray(times_from_start, dtype=float).reshape(-1)
        if positions.ndim != 2 or positions.shape != (times.size, len(names)) or times.size == 0:
            raise TrajectoryError(f"a trajectory needs one position per joint in each point, "
                                  f"got {positions.shape} for {times.size} points")
        if np.any(times < 0):
            raise TrajectoryError("time_from_start must not be negative")
        positions = positions[:, [names.index(n) for n in self.joint_names]]
        stamped = start is not None
        at = (now if start is None else float(start)) + times
        if stamped and at[-1] < now:
            raise TrajectoryError(f"the trajectory ended {now - at[-1]:.3f} s before it arrived")
        ahead = at > now
        if ahead.all():
            q_now, _ = self.desired(now)
        else:  # a first point at 0 s on receipt, or points a late stamped trajectory has passed
            q_now, _ = JointPath(at, positions).sample(now)
        self.path = JointPath(np.r_[now, at[ahead]], np.vstack([q_now[None], positions[ahead]]))
        return self.path

    def desired(self, now: float) -> tuple[np.ndarray, np.ndarray]:
        return self.path.sample(now)
