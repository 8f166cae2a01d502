"""Planar pusher velocities to joint paths for the ViperX 300, inside hard safety limits.

The driver keeps the path it last sent (a ``JointPath`` in its own clock), so every new path
starts exactly where the arm has been told to be, and it knows at any time where the tip should
be. A push is a straight line of tip waypoints at the push height, clipped to the workspace box,
each solved by IK from the one before; where a segment would need a joint faster than its limit,
the segment is slowed down (the tip keeps its line and arrives late), never sped through.

Modes: ``action``, each command is one action (the appendix's 50/240 s), after which the arm
holds; ``continuous``, the arm follows the latest command, and every path ends at the command's
expiry (``command_timeout`` after it was sent, by its stamp), so stale commands stop the arm even
if the driver itself stops running, or works through a backlog of them. Moves to and from the
sleep pose go slowly through an approach height. Anything that would break a limit is refused
with a reason (``CommandRefused``) or clipped, and every path is checked against the joint
limits before it is handed out.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from osf_viperx.joint_trajectory import JointPath
from osf_viperx.vx300s import (
    MAX_JOINT_SPEED,
    SLEEP_POSE,
    IKError,
    PusherKinematics,
    within_limits,
)

MODES = ("action", "continuous")
# Driver states: no joint state yet; on a transit move; taking commands; halted (stop service,
# fault or lost joint states) until resumed; parked in the sleep pose.
WAITING, MOVING, READY, STOPPED, ASLEEP = "waiting", "moving", "ready", "stopped", "asleep"


class CommandRefused(ValueError):
    """A command the driver will not execute; the text is the reason, for the log."""


class CommandExpired(ValueError):
    """A continuous-mode command that arrived after its lifetime (a backlog, or clocks apart):
    dropped, not refused, since a fresher one is behind it."""


class DriverError(RuntimeError):
    """A move the driver cannot make safely (unreachable, or through the table)."""


@dataclass(frozen=True)
class DriverConfig:
    mode: str = "action"
    action_duration: float = 50.0 / 240.0   # s; one action of the appendix (section 8)
    command_timeout: float = 0.2            # s; continuous mode: a command's lifetime
    horizon: float = 0.2                    # s; continuous mode: how far ahead each path reaches
    waypoint_dt: float = 0.02               # s between trajectory points
    plan_lead: float = 0.05                 # s; a push begins this long after its command
    max_speed: float = 0.5                  # m/s; faster tip commands are refused
    max_joint_speed: float = 2.5            # rad/s; below the vx300s's pi
    workspace: tuple[float, float, float, float] = (-0.2, 0.2, -0.2, 0.2)  # tip x/y, table
    push_height: float = 0.005              # m; tip above the table while pushing
    approach_height: float = 0.08           # m; tip height of moves to and from pushing
    transit_speed: float = 0.6              # rad/s; fastest joint on sleep and ready moves
    ready_xy: tuple[float, float] = (0.0, 0.15)  # m; where pushing starts, table frame
    max_tracking_error: float = 0.05        # m; measured tip this far from the plan: halt
    joint_state_timeout: float = 0.5        # s; no joint state for this long: halt

    def __post_init__(self):
        if self.mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {self.mode!r}")
        self._check_positive()
        if not 0 <= self.plan_lead < 1:
            raise ValueError(f"plan_lead must be in [0, 1) s, got {self.plan_lead}")
        if self.max_joint_speed > MAX_JOINT_SPEED or self.transit_speed > self.max_joint_speed:
            raise ValueError(f"need transit_speed <= max_joint_speed <= {MAX_JOINT_SPEED:.4f} "
                             f"rad/s (the vx300s's limit), got {self.transit_speed} and "
                             f"{self.max_joint_speed}")
        self._check_box()

    def _check_positive(self):
        for name in ("action_duration", "command_timeout", "horizon", "waypoint_dt",
                     "max_speed", "max_joint_speed", "transit_speed", "max_tracking_error",
                     "joint_state_timeout"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number, got {value}")

    def _check_box(self):
        x0, x1, y0, y1 = self.workspace
        if not (x0 < x1 and y0 < y1):
            raise ValueError(f"workspace must be (x_min, x_max, y_min, y_max), got "
                             f"{self.workspace}")
        if not (0 < self.push_height < self.approach_height):
            raise ValueError(f"need 0 < push_height < approach_height, got "
                             f"{self.push_height} and {self.approach_height}")
        rx, ry = self.ready_xy
        if not (x0 <= rx <= x1 and y0 <= ry <= y1):
            raise ValueError(f"ready_xy {self.ready_xy} lies outside the workspace")


def _no_log(level: str, text: str) -> None:
    pass


def _then(first: tuple[np.ndarray, np.ndarray], second: tuple[np.ndarray, np.ndarray]):
    """Two (times, positions) pieces as one, the second starting where the first ends."""
    return np.r_[first[0], second[0][1:]], np.vstack([first[1], second[1][1:]])


class PusherDriver:
    """The driver's state and planning; time ``now`` (seconds, one clock) is always passed in."""

    def __init__(self, kinematics: PusherKinematics, config: DriverConfig | None = None,
                 log: Callable[[str, str], None] = _no_log):
        self.kin = kinematics
        self.config = config or DriverConfig()
        self.log = log
        self.state = WAITING
        self.reason = "no joint state from the arm yet"   # why it is in that state
        self._plans: list[JointPath] = []  # the plan, and those in force shortly before it
        self.measured: np.ndarray | None = None
        self.measured_time = -math.inf
        self._after_move = READY
        self._command = np.zeros(2)
        self._command_time = -math.inf
        self._motion_start = -math.inf  # when the plan's own motion begins (see on_time)
        self._halted_for_staleness = False
        self._last_tick = -math.inf

    # --- checks ----------------------------------------------------------------------------
    def check_workspace(self, points_per_side: int = 5) -> None:
        """Every point of the workspace box, at both working heights, must be reachable with
        the pusher vertical: checked once at start-up rather than found mid-push."""
        cfg = self.config
        x0, x1, y0, y1 = cfg.workspace
        seed = self._guess(np.array([(x0 + x1) / 2, (y0 + y1) / 2, cfg.approach_height]))
        for z in (cfg.approach_height, cfg.push_height):
            for x in np.linspace(x0, x1, points_per_side):
                for y in np.linspace(y0, y1, points_per_side):
                    try:
                        self.kin.solve([x, y, z], self._guess(np.array([x, y, z]), seed))
                    except IKError as err:
                        raise DriverError(f"the workspace {cfg.workspace} is not all "
                                          f"reachable from this mount: {err}") from None

    def _guess(self, target: np.ndarray, posture=None) -> np.ndarray:
        """An IK seed facing ``target``: the waist turned toward it, the rest of a reaching
        posture."""
        base = self.kin.base_from_table[:3, :3] @ target + self.kin.base_from_table[:3, 3]
        q = np.array([0.0, 0.0, 0.5, 0.0, 1.0, 0.0]) if posture is None else posture.copy()
        q[0] = math.atan2(base[1], base[0])
        return q

    def _checked(self, path: JointPath) -> JointPath:
        """The last gate: no path leaves here breaking a joint limit."""
        if not within_limits(path.positions):
            raise DriverError("a planned path breaks a joint limit; not sent")
        speeds = path.max_speeds()
        if np.any(speeds > self.config.max_joint_speed * (1 + 1e-6)):
            raise DriverError(f"a planned path needs joint speeds {np.round(speeds, 2)} rad/s; "
                              "not sent")
        return path

    # --- state in --------------------------------------------------------------------------
    def joint_state(self, q, now: float, age: float | None = None) -> JointPath | None:
        """A measured joint state, measured ``age`` s before ``now`` (its stamp; None: now);
        returns a halting path when the arm has strayed from the plan (a collision, a blocked
        joint). The plan is compared where it was at the measurement: a state that waited in a
        queue behind a busy core is late, not astray."""
        q = np.asarray(q, dtype=float).reshape(-1)
        if q.shape != (6,) or not np.all(np.isfinite(q)):
            raise CommandRefused(f"joint state must be 6 finite positions, got {q.tolist()}")
        self.measured, self.measured_time = q, now
        if self._halted_for_staleness and self.state == STOPPED:
            self.log("info", "joint states are back; resume to take commands again")
            self._halted_for_staleness = False
        if self.plan is not None and self.state in (MOVING, READY):
            # Clipped: a clock skewed between machines must neither look ahead of now nor
            # excuse a state older than the staleness bound.
            lag = min(max(age or 0.0, 0.0), self.config.joint_state_timeout)
            planned, _ = self._plan_at(now - lag).sample(now - lag)
            err = float(np.linalg.norm(self.kin.tip(q) - self.kin.tip(planned)))
            if err > self.config.max_tracking_error:
                why = f"the pusher is {err * 1000:.0f} mm from where it was sent (blocked?)"
                self.log("error", f"{why}: halting the arm")
                return self._halt(now, why, measured=True)
        return None

    @property
    def plan(self) -> JointPath | None:
        """The path last handed out: where the arm has been told to be, now and ahead."""
        return self._plans[-1] if self._plans else None

    @plan.setter
    def plan(self, path: JointPath | None) -> None:
        if path is None:
            self._plans = []
            return
        # Each path is in force from its start until the next one's; those that ended in force
        # more than joint_state_timeout ago cannot be what a joint state still counts against.
        horizon = path.start - self.config.joint_state_timeout
        kept = [p for p in self._plans if p.start < path.start]
        while len(kept) > 1 and kept[1].start <= horizon:
            kept.pop(0)
        self._plans = kept + [path]

    def _plan_at(self, t: float) -> JointPath:
        """The plan that was in force at time ``t``."""
        for path in reversed(self._plans):
            if path.start <= t:
                return path
        return self._plans[0]

    def tip(self) -> np.ndarray | None:
        """Measured tip position (table frame), if a joint state has come."""
        return None if self.measured is None else self.kin.tip(self.measured)

    def _planned_q(self, now: float) -> np.ndarray:
        if self.plan is not None:
            return self.plan.sample(now)[0]
        if self.measured is None:
            raise DriverError("no joint state has been received from the arm yet")
        return self.measured

    # --- moves -----------------------------------------------------------------------------
    def start(self, now: float) -> JointPath:
        """From wherever the arm is, slowly to the sleep pose, then to the ready pose."""
        to_sleep = self._to_sleep(now, self._planned_q(now))
        path = _then(to_sleep, self._sleep_to_ready(to_sleep[0][-1], to_sleep[1][-1]))
        return self._begin(JointPath(*path), READY,
                           "moving to the sleep pose, then to the ready pose")

    def resume(self, now: float) -> JointPath | None:
        """Take commands again: at once if the pusher is at the push height in the workspace,
        else after a move to the ready pose."""
        if self.state in (READY, MOVING):
            return None
        if self.measured is None:
            raise DriverError("no joint state has been received from the arm yet")
        if now - self.measured_time > self.config.joint_state_timeout:
            raise DriverError("joint states are stale; cannot resume")
        q0 = self._planned_q(now)
        tip = self.kin.tip(q0)
        x0, x1, y0, y1 = self.config.workspace
        if (abs(tip[2] - self.config.push_height) < 0.002 and self.kin.tilt(q0) < 0.01
                and x0 <= tip[0] <= x1 and y0 <= tip[1] <= y1):
            self.plan = JointPath.hold(q0, now)
            self.state, self.reason = READY, "resumed"
            self.log("info", "resumed: taking commands")
            return self.plan
        if self.state == ASLEEP:
            times, qs = self._sleep_to_ready(now, q0)
        else:
            times, qs = self._via_approach_to_ready(now, q0)
        return self._begin(JointPath(times, qs), READY, "resuming: moving to the ready pose")

    def sleep(self, now: float) -> JointPath:
        """Lift the pusher clear of the table and park in the sleep pose, slowly."""
        times, qs = self._to_sleep(now, self._planned_q(now))
        return self._begin(JointPath(times, qs), ASLEEP, "moving to the sleep pose")

    def stop(self, now: float, reason: str = "stop requested") -> JointPath:
        """Halt where the arm is told to be now, and refuse commands until resumed."""
        self.log("warning", f"{reason}: holding the arm")
        return self._halt(now, reason)

    def _begin(self, path: JointPath, after: str, what: str) -> JointPath:
        self.plan = self._checked(path)
        self._motion_start = path.start
        self.state, self._after_move, self.reason = MOVING, after, what
        self._command_time = -math.inf
        self.log("info", f"{what} ({path.end - path.start:.1f} s)")
        return self.plan

    def _halt(self, now: float, reason: str, measured: bool = False) -> JointPath:
        q = self.measured if measured and self.measured is not None else self._planned_q(now)
        self.plan = JointPath.hold(q, now)
        self.state, self.reason = STOPPED, reason
        self._command_time = -math.inf
        return self.plan

    def _joint_move(self, t0: float, q0, q1, speed: float) -> tuple[np.ndarray, np.ndarray]:
        """A straight joint-space move at ``speed`` rad/s for the fastest joint, checked to keep
        the tip above the table all the way."""
        q0, q1 = np.asarray(q0, dtype=float), np.asarray(q1, dtype=float)
        distance = float(np.max(np.abs(q1 - q0)))
        if distance < 1e-9:
            return np.array([t0]), q0[None]
        for s in np.linspace(0, 1, 21):
            if self.kin.tip(q0 + s * (q1 - q0))[2] < 0.0:
                raise DriverError("the move would take the pusher below the table surface; "
                                  "move the arm clear by hand")
        return np.array([t0, t0 + distance / speed]), np.vstack([q0, q1])

    def _line(self, t0: float, q0, points: np.ndarray, dt: float,
              speed_limit: float) -> tuple[np.ndarray, np.ndarray, bool]:
        """IK through tip ``points`` (K, 3) meant ``dt`` apart, starting from ``q0``; segments
        needing a joint over ``speed_limit`` are slowed. Stops early at an unreachable point."""
        times, qs, q, t, slowed = [t0], [np.asarray(q0, dtype=float)], q0, t0, False
        for p in points:
            try:
                q_next = self.kin.solve(p, q)
            except IKError as err:
                self.log("error", f"stopping the line early: {err}")
                break
            need = float(np.max(np.abs(q_next - q))) / speed_limit
            slowed |= need > dt * (1 + 1e-9)
            t += max(dt, need)
            times.append(t)
            qs.append(q_next)
            q = q_next
        return np.array(times), np.vstack(qs), slowed

    def _vertical(self, t0: float, q0, xy, z0: float, z1: float):
        cfg = self.config
        n = max(2, int(math.ceil(abs(z1 - z0) / 0.01)))
        zs = np.linspace(z0, z1, n + 1)[1:]
        points = np.column_stack([np.full(n, xy[0]), np.full(n, xy[1]), zs])
        # Vertical moves at a tenth of the push speed limit, and slow joints.
        dt = abs(z1 - z0) / n / (0.1 * cfg.max_speed)
        times, qs, _ = self._line(t0, q0, points, dt, cfg.transit_speed)
        if len(times) != n + 1:
            raise DriverError(f"cannot move the pusher vertically at {np.round(xy, 3)}")
        return times, qs

    def _lift(self, t0: float, q0, only_if_vertical: bool) -> tuple[np.ndarray, np.ndarray]:
        """Straight up to the approach height, when the pusher is below it (and, with
        ``only_if_vertical``, held within 5 degrees of vertical)."""
        tip = self.kin.tip(q0)
        if tip[2] < self.config.approach_height - 1e-3 and (
                not only_if_vertical or self.kin.tilt(q0) < np.radians(5)):
            return self._vertical(t0, q0, tip[:2], tip[2], self.config.approach_height)
        return np.array([t0]), np.asarray(q0, dtype=float)[None]

    def _to_sleep(self, t0: float, q0) -> tuple[np.ndarray, np.ndarray]:
        lift = self._lift(t0, q0, only_if_vertical=True)
        return _then(lift, self._joint_move(lift[0][-1], lift[1][-1], SLEEP_POSE,
                                            self.config.transit_speed))

    def _ready_above(self) -> np.ndarray:
        cfg = self.config
        above = np.array([*cfg.ready_xy, cfg.approach_height])
        return self.kin.solve(above, self._guess(above))

    def _sleep_to_ready(self, t0: float, q0) -> tuple[np.ndarray, np.ndarray]:
        cfg = self.config
        move = self._joint_move(t0, q0, self._ready_above(), cfg.transit_speed)
        return _then(move, self._vertical(move[0][-1], move[1][-1], cfg.ready_xy,
                                          cfg.approach_height, cfg.push_height))

    def _via_approach_to_ready(self, t0: float, q0) -> tuple[np.ndarray, np.ndarray]:
        """Up to the approach height where the pusher is, then over to the ready pose."""
        lift = self._lift(t0, q0, only_if_vertical=False)
        return _then(lift, self._sleep_to_ready(lift[0][-1], lift[1][-1]))

    # --- commands --------------------------------------------------------------------------
    def command(self, velocity, now: float, age: float | None = None) -> JointPath | None:
        """A planar tip velocity (vx, vy) in the table frame, m/s, sent ``age`` s before
        ``now`` (its stamp; None: now); returns the path to send (None: nothing to send)."""
        v = np.asarray(velocity, dtype=float).reshape(-1)
        cfg = self.config
        if v.shape != (2,) or not np.all(np.isfinite(v)):
            raise CommandRefused(f"pusher velocity must be a finite (vx, vy), got {v.tolist()}")
        speed = float(np.linalg.norm(v))
        if speed > cfg.max_speed:
            raise CommandRefused(f"pusher velocity {speed:.3f} m/s is over the "
                                 f"{cfg.max_speed} m/s limit")
        if self.state != READY:
            if speed == 0.0:
                return None   # a stop: the arm is not pushing, so there is nothing to refuse
            raise CommandRefused(f"the arm is {self.state}, not ready for pushing")
        if now - self.measured_time > cfg.joint_state_timeout:
            raise CommandRefused("joint states are stale")
        if cfg.mode == "action":
            return self._push(v, now, cfg.action_duration)
        # A command's lifetime counts from when it was sent: one that waited in a queue behind
        # a busy core must not move the arm for a whole lifetime after it is read
        # (test_viperx_driver_node's streamed stop).
        lag = max(age or 0.0, 0.0)
        if lag >= cfg.command_timeout:
            raise CommandExpired(f"a command arrived {lag * 1000:.0f} ms after it was sent, "
                                 f"past command_timeout {cfg.command_timeout} s (a backlog, or "
                                 "the sender's clock apart from this one)")
        self._command, self._command_time = v, now - lag
        return self._push(v, now, min(cfg.horizon, cfg.command_timeout - lag))

    def _push(self, v: np.ndarray, now: float, duration: float) -> JointPath:
        """The line begins ``plan_lead`` after ``now``, where the path in flight will be then:
        its IK takes about 30 ms, and a path whose first points had passed by the time it was
        sent would start with a jump to catch up (seen: 4 m/s, and the tip 2.6 mm past the
        workspace edge). Until then the new path follows the old one."""
        cfg = self.config
        t0 = now + cfg.plan_lead
        q_now, q0 = self._planned_q(now), self._planned_q(t0)
        p0 = self.kin.tip(q0)
        k = max(1, int(math.ceil(duration / cfg.waypoint_dt - 1e-9)))
        offsets = np.linspace(0, duration, k + 1)[1:]
        xy = p0[:2] + offsets[:, None] * v
        x0, x1, y0, y1 = cfg.workspace
        clipped = np.column_stack([np.clip(xy[:, 0], x0, x1), np.clip(xy[:, 1], y0, y1)])
        if not np.allclose(clipped, xy):
            self.log("warning", "the command would take the pusher out of the workspace "
                                f"{cfg.workspace}: clipped at its edge")
        points = np.column_stack([clipped, np.full(k, cfg.push_height)])
        times, qs, slowed = self._line(t0, q0, points, duration / k, cfg.max_joint_speed)
        if slowed:
            self.log("warning", "the push needs joints over max_joint_speed here: slowed down")
        if t0 > now:
            times, qs = np.r_[now, times], np.vstack([q_now[None], qs])
        self.plan = self._checked(JointPath(times, qs))
        self._motion_start = t0
        return self.plan

    def on_time(self, path: JointPath, now: float) -> JointPath:
        """``path``, the plan just made, as it can still be followed when it is sent at
        ``now``: if planning outran ``plan_lead``, its motion is started late (the same
        motion, delayed; from rest exactly, and never faster) rather than with a jump to where
        it should be by now."""
        late = now - self._motion_start
        if path is not self.plan or late <= 0 or path.times.size < 2:
            return path
        self.log("warning", f"a path was planned {late * 1000:.0f} ms too late to start on "
                            "time (plan_lead too short for this machine?): started late")
        moving = path.times >= self._motion_start
        self.plan = JointPath(np.where(moving, path.times + late, path.times), path.positions)
        self._motion_start = now
        return self.plan

    def tick(self, now: float) -> JointPath | None:
        """Periodic: ends transit moves, halts on lost joint states, and in continuous mode
        extends the path of a fresh command; returns a path to send, if any."""
        cfg = self.config
        if self.state == MOVING and self.plan is not None and now >= self.plan.end:
            self.state, self.reason = self._after_move, "the move is done"
            self.log("info", f"the arm is {self.state}")
        # A tick long after the last one means the driver itself was held up (a long plan, a
        # busy core): the joint states it has not read yet are queued, not lost. It judges
        # them at the next tick, once they could be read (seen: a 0.46 s start-up plan under
        # load halted the arm on its own delay; test_pusher_driver).
        held_up = now - self._last_tick > cfg.joint_state_timeout / 2
        self._last_tick = now
        if self.state in (MOVING, READY) and not held_up and \
                now - self.measured_time > cfg.joint_state_timeout:
            why = f"no joint state for {cfg.joint_state_timeout} s"
            self.log("error", f"{why}: halting the arm")
            self._halted_for_staleness = True
            return self._halt(now, why)
        if cfg.mode != "continuous" or self.state != READY:
            return None
        expiry = self._command_time + cfg.command_timeout
        if now < expiry:
            end = min(now + cfg.horizon, expiry)
            if self.plan is not None and self.plan.end >= end - 1e-6:
                return None  # the path sent already reaches that far
            return self._push(self._command, now, end - now)
        if math.isfinite(self._command_time):
            # The last path ended at the expiry already; forget the command once.
            self.log("warning", f"no command for {cfg.command_timeout} s: the arm stopped")
            self._command_time = -math.inf
        return None
