"""The push-to-goal episode as a state machine, without ROS: the planner node feeds it scenes,
pusher states and the clock, and publishes the commands it answers with.

Two world timings. In lock-step (the simulator's default) the world moves only when commanded,
one action per command, and answers each with a fresh observation: every command sent is one
the planner planned, never a stop for a slow estimator (a stop would be one more action), and a
scene is planned from only if it shows a newer world state than the last one planned from. If
the world's pusher state still carries the planned-from stamp long after the command
(``resend_after``), the world never executed it: the command was lost and is sent again (a
scene is no evidence either way, since a slow estimator may still be working through older
observations). The world re-publishes its state while idle, so a lost observation comes back.
A scene older than the world's newest pusher state shows a state the world has left (after a
reset, or an estimator still catching up) and is not planned from.
In continuous mode (the real rig) the world runs on, and the episode executes what the dynamics
model predicts: each plan is streamed one action per ``action_period`` (the model's action
duration), every action held from its boundary to the next (``CommandStream``). A scene is
planned from the state the world will be in when the new plan starts, at the first boundary
after the planning is expected to end: the dynamics roll the scene forward through the actions
that run between its stamp and that boundary, and the plan is rolled on to start there. Times
are the world's clock, the one that stamps the scenes. A scene or pusher state older than its
timeout stops the pusher until fresh ones arrive.

The world says what it does with the commands (``WorldStatus``, the driver's or the bridge's
/pusher/status): while its pusher is not ready (an arm on its way to the ready pose) nothing is
planned or sent; a halted pusher or a refused command ends the episode with the world's reason,
the refused command not counted as an action. A world that never says is taken as ready.

Scene and pusher state come from different nodes (the estimator, the world). A scene is paired
with the pusher state of the same stamp (within ``stamp_tolerance``): in lock-step the world
stamps both alike, and the episode waits for the matching pusher state; in continuous mode,
where the pusher has moved on since the images, the latest fresh pusher state is used, since
the command starts from where the pusher is now.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from osf_interfaces.arrays import SceneArrays
from osf_planner.push_planner import PlanningError, position_errors

TIMINGS = ("lockstep", "continuous")
STOP = np.zeros(2)

# policy(poses, pusher, bbox_min, bbox_max, step) -> (vx, vy), m/s. Continuous timing:
# policy(poses, pusher, bbox_min, bbox_max, step, lead) -> the plan (K, 2) from lead's start.
Policy = Callable[..., np.ndarray]


@dataclass(frozen=True)
class EpisodeSettings:
    timing: str = "lockstep"
    scene_timeout: float = 1.0      # continuous: no fresh scene this long stops the pusher, s
    pusher_timeout: float = 1.0     # a pusher state older than this is not used, s
    stamp_tolerance: float = 0.05   # a pusher state this close to a scene's stamp is its, s
    resend_after: float = 3.0       # lock-step: the same state this long after a command, s
    wait_warning: float = 10.0      # lock-step: no new scene this long is reported, s
    action_period: float = 50 / 240  # continuous: each planned action held this long, s
    plan_actions: int = 0           # continuous: actions sent of each plan; 0 = all

    def __post_init__(self):
        if self.timing not in TIMINGS:
            raise ValueError(f"timing must be one of {TIMINGS}, got {self.timing!r}")
        for name in ("scene_timeout", "pusher_timeout", "stamp_tolerance", "resend_after",
                     "wait_warning", "action_period"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
        if self.plan_actions < 0:
            raise ValueError(f"plan_actions must be 0 (all) or more, got {self.plan_actions}")


class PusherTrack:
    """The pusher's recent positions as the world reports them: (stamp, received, xyz)."""

    def __init__(self, depth: int = 200):
        self._states: deque[tuple[float, float, np.ndarray]] = deque(maxlen=depth)

    def add(self, position, stamp: float, now: float) -> None:
        p = np.asarray(position, dtype=np.float64).reshape(3)
        if not np.all(np.isfinite(p)):
            raise ValueError(f"pusher position holds NaN or inf: {p.tolist()}")
        self._states.append((float(stamp), float(now), p))

    def at(self, stamp: float, tolerance: float) -> np.ndarray | None:
        """The state stamped closest to ``stamp``, if within ``tolerance``."""
        best = min(self._states, key=lambda s: abs(s[0] - stamp), default=None)
        return None if best is None or abs(best[0] - stamp) > tolerance else best[2]

    def newest_stamp(self) -> float:
        return self._states[-1][0] if self._states else -np.inf

    def latest(self, now: float, timeout: float) -> np.ndarray | None:
        """The newest state, if received within ``timeout``."""
        if not self._states or now - self._states[-1][1] > timeout:
            return None
        return self._states[-1][2]


@dataclass
class WorldStatus:
    """The world's latest /pusher/status; ``known`` once one came."""

    known: bool = False
    state: str = "ready"
    reason: str = ""
    refused: int = 0

    def update(self, state: str, reason: str, refused: int) -> None:
        self.known, self.state, self.reason, self.refused = True, state, reason, int(refused)

    @property
    def ready(self) -> bool:
        return self.state == "ready"


HALTED = ("stopped", "asleep")


@dataclass(frozen=True)
class Lead:
    """Continuous timing: what runs between a scene and the plan made from it. ``prior``:
    (M, 2) actions, of the model's duration, the world executes from the scene's stamp to the
    plan's start (a part of a period as its share of the velocity); ``shift``: the previous
    plan's actions that ran before this one starts (0 for the first)."""

    prior: np.ndarray
    shift: int


class CommandStream:
    """Continuous timing: plans streamed one action per ``period``, each from its boundary, as
    the dynamics model takes them. Thread-safe: the node's streaming thread sends (``due``), the
    planning thread schedules plans and stops. The stream sends at most ``limit`` planned
    actions, and of each plan at most ``per_plan`` (0: all); a plan run out is a stop, and the
    next plan then starts as soon as it is made."""

    def __init__(self, period: float, limit: int, per_plan: int = 0):
        self.period, self.limit, self.per_plan = float(period), int(limit), int(per_plan)
        self._lock = threading.Lock()
        self._plans: list[tuple[float, np.ndarray]] = []   # (start, (K, 2)), newest last
        self._next: float | None = None          # the next boundary; None while stopped
        self._sent: deque[tuple[float, np.ndarray]] = deque(maxlen=400)  # (when, velocity)
        self.count = 0                            # planned actions sent

    @property
    def running(self) -> bool:
        with self._lock:
            return self._next is not None

    @property
    def exhausted(self) -> bool:
        return self.count >= self.limit

    def start_after(self, t: float) -> float:
        """When a plan ready at ``t`` starts: the first boundary from ``t`` on, or ``t``
        itself when nothing runs."""
        with self._lock:
            if self._next is None:
                return t
            k = max(0, int(np.ceil((t - self._next) / self.period - 1e-9)))
            return self._next + k * self.period

    def schedule(self, start: float, plan: np.ndarray) -> None:
        """``plan`` from ``start`` on; the earlier plan keeps the boundaries before it."""
        plan = np.asarray(plan, dtype=np.float64).reshape(-1, 2)
        if self.per_plan:
            plan = plan[:self.per_plan]
        with self._lock:
            self._plans = [p for p in self._plans if p[0] < start - 1e-9][-1:] + [(start, plan)]
            if self._next is None:
                self._next = start

    def stop(self, now: float | None = None) -> None:
        """Nothing more is sent; ``now``: when the stop itself was sent (kept only if
        something ran, so a stop repeated while stale leaves one mark)."""
        with self._lock:
            if now is not None and self._next is not None:
                self._sent.append((now, STOP))
            self._plans, self._next = [], None

    def next_due(self) -> float | None:
        with self._lock:
            return self._next

    def due(self, now: float) -> np.ndarray | None:
        """The velocity to send at ``now``, if a boundary has come (a late thread takes the
        latest boundary passed, the skipped ones unsent); STOP when the plan ran out."""
        with self._lock:
            if self._next is None or now < self._next - 1e-6:
                return None
            k = max(0, int((now - self._next + 1e-6) / self.period))
            boundary = self._next + k * self.period
            self._next = boundary + self.period
            v = self._action_at(boundary)
            if v is None or self.count >= self.limit:
                self._plans, self._next = [], None
                v = STOP
            else:
                self.count += 1
            self._sent.append((now, v))
            return v

    def _action_at(self, boundary: float) -> np.ndarray | None:
        for start, plan in reversed(self._plans):
            if boundary >= start - 1e-6:
                k = int(round((boundary - start) / self.period))
                return plan[k].copy() if k < len(plan) else None
        return None

    def lead(self, since: float, start: float, previous_start: float | None) -> Lead:
        """What runs from ``since`` (a scene's stamp) to ``start``: the velocities sent, then
        those scheduled, cut into the model's actions."""
        with self._lock:
            events = [(t, v) for t, v in self._sent]
            boundary = self._next
            while boundary is not None and boundary < start - 1e-9:
                v = self._action_at(boundary)
                events.append((boundary, STOP if v is None else v))
                boundary += self.period
        actions = []
        ends = [t for t, _ in events[1:]] + [start]
        for (t0, v), t1 in zip(events, ends[:len(events)], strict=True):
            t0, t1 = max(t0, since), min(t1, start)
            while t1 - t0 > 1e-6:
                d = min(self.period, t1 - t0)
                actions.append(v * (d / self.period))
                t0 += d
        while actions and not np.any(actions[-1]):
            actions.pop()                         # standing still at the end changes nothing
        shift = 0 if previous_start is None else int(round((start - previous_start)
                                                           / self.period))
        if self.per_plan:
            shift = min(shift, self.per_plan)   # no more of it ran: the rest is still to come
        return Lead(np.array(actions, dtype=np.float64).reshape(-1, 2), max(0, shift))


class PushEpisode:
    """One push-to-goal run: feed it ``on_scene``, ``on_pusher`` and ``on_tick``; each returns
    the command to publish now (or None). ``done`` once finished; ``success``, ``message``,
    ``steps`` and ``errors`` (per object, on the latest scene) say how it went."""

    def __init__(self, goal: SceneArrays, max_steps: int, tolerance: float, policy: Policy,
                 pusher: PusherTrack, settings: EpisodeSettings | None = None,
                 world: WorldStatus | None = None):
        if max_steps < 1:
            raise ValueError(f"an episode needs at least one action, got max_steps={max_steps}")
        self.goal, self.max_steps, self.tolerance = goal, max_steps, tolerance
        self.policy, self.pusher = policy, pusher
        self.settings = settings or EpisodeSettings()
        self.world = world or WorldStatus()
        self._refused_before = self.world.refused   # refusals of earlier episodes
        self._steps = 0
        s = self.settings
        self.stream = None if self.lockstep else CommandStream(s.action_period, max_steps,
                                                               s.plan_actions)
        self._plan_start: float | None = None       # continuous: the last plan's start
        self.planning_s = 0.0                       # continuous: a plan's expected time
        self.resent = 0
        self.done = False
        self.success = False
        self.message = ""
        self.errors: np.ndarray | None = None
        self.stale = False                  # continuous: stopped for want of fresh input
        self.planned_from: tuple[float, np.ndarray] | None = None  # last (stamp, pusher xyz)
        self._planned_stamp: float | None = None
        self._command: tuple[np.ndarray, float] | None = None   # last planned, when sent
        self._pending: tuple[SceneArrays, float] | None = None  # waiting for its pusher state
        self._scene_seen = -np.inf                              # when a scene last arrived
        self._last_stop = -np.inf

    @property
    def lockstep(self) -> bool:
        return self.settings.timing == "lockstep"

    @property
    def steps(self) -> int:
        """Actions the world was sent (continuous: planned actions streamed), refused ones
        not counted."""
        return self._steps + (0 if self.stream is None else self.stream.count)

    def waiting(self, now: float) -> bool:
        """Lock-step: no scene of a newer state for ``wait_warning`` seconds since the last
        command (the world waits for the next one, so the planner can only wait too)."""
        if not self.lockstep or self.done or self._command is None:
            return False
        return now - max(self._command[1], self._scene_seen) > self.settings.wait_warning

    # --- inputs ------------------------------------------------------------------------------
    def on_scene(self, scene: SceneArrays, stamp: float, now: float,
                 received: float | None = None) -> np.ndarray | None:
        """A scene of the world at ``stamp``, handled at ``now`` (``received``: when it came,
        if earlier: freshness counts from then, a plan's start from now)."""
        if self.done:
            return None
        self._scene_seen = now if received is None else received
        if self._planned_stamp is not None:
            if stamp < self._planned_stamp - 1e-9:
                return None                  # an older state than one already planned from
            if abs(stamp - self._planned_stamp) <= 1e-9:
                return None                  # the state already planned from
        self._pending = (scene, stamp)
        return self._try_step(now)

    def on_world(self, now: float) -> np.ndarray | None:
        """After the node updated ``world`` (and when the episode starts): a halted pusher or
        a refused command ends the episode; a pusher now ready takes the waiting scene."""
        w = self.world
        if self.done or not w.known:
            return None
        if w.refused > self._refused_before:
            self._refused_before = w.refused
            if self.steps > 0:
                self._steps -= 1                     # the refused one was no action
            return self.finish(False, f"the world refused a command: {w.reason}")
        if w.state in HALTED:
            return self.finish(False, f"the pusher is {w.state}: {w.reason}")
        return self.on_pusher(now)

    def on_pusher(self, now: float) -> np.ndarray | None:
        """After the node added a pusher state to the track: a waiting scene may now go."""
        return None if self.done or self._pending is None else self._try_step(now)

    def on_tick(self, now: float) -> np.ndarray | None:
        """Continuous mode: stop the pusher while the scene is stale (repeated each
        scene_timeout, in case one stop is lost). Lock-step: only a lost command, again."""
        if self.done or not self.world.ready:
            return None                      # a pusher not taking commands: nothing to send
        if self.lockstep:
            return self._resend(now)
        if self.stream.exhausted and not self.stream.running:
            return self.finish(True, self._summary())
        if now - self._scene_seen <= self.settings.scene_timeout:
            return self.stream.due(now)
        self.stale = True
        self.stream.stop(now)
        if now - self._last_stop < self.settings.scene_timeout:
            return None
        self._last_stop = now
        return STOP

    def sent(self, now: float) -> None:
        """The node published the last answer at ``now``: the resend and wait clocks count
        from here, not from when the scene that was planned from arrived."""
        if self._command is not None:
            self._command = (self._command[0], max(self._command[1], now))

    def finish(self, success: bool, message: str) -> np.ndarray | None:
        """End the episode; the command that ends it (continuous: stop; lock-step: none, the
        world already waits)."""
        if self.done:
            return None
        self.done, self.success, self.message = True, success, message
        if self.lockstep:
            return None
        self.stream.stop()
        return STOP

    # --- stepping ----------------------------------------------------------------------------
    def _pusher_for(self, stamp: float, now: float) -> np.ndarray | None:
        s = self.settings
        matched = self.pusher.at(stamp, s.stamp_tolerance)
        if matched is not None or self.lockstep:
            return matched
        return self.pusher.latest(now, s.pusher_timeout)

    def _try_step(self, now: float) -> np.ndarray | None:
        if not self.world.ready:
            return None                      # kept pending until the pusher is ready
        scene, stamp = self._pending
        if self.lockstep and self.pusher.newest_stamp() > stamp + self.settings.stamp_tolerance:
            self._pending = None             # the world has moved on (or was reset) since
            return None
        pusher = self._pusher_for(stamp, now)
        if pusher is None:
            if self.lockstep:
                return None                  # its pusher state is on its way
            self.stale = True                # continuous: no fresh pusher state
            self.stream.stop(now)
            return STOP
        self._pending = None
        self.stale = False
        if self.lockstep:
            return self._step(scene, stamp, pusher, now)
        return self._stream_from(scene, stamp, pusher, now)

    def _matched(self, scene: SceneArrays):
        missing = [n for n in self.goal.names if n not in scene.names]
        if missing:
            raise PlanningError(f"the scene lacks the goal's objects {', '.join(missing)}")
        idx = [scene.names.index(n) for n in self.goal.names]
        return scene.poses[idx], scene.bbox_min[idx], scene.bbox_max[idx]

    def _summary(self) -> str:
        error = "" if self.errors is None else f", mean position error {self.errors.mean():.4f} m"
        return f"{self.steps} actions{error}"

    def _reached(self, scene) -> tuple | None:
        """The scene's matched poses and boxes, or None when the episode ends on it."""
        poses, lo, hi = self._matched(scene)
        self.errors = position_errors(poses, self.goal.poses)
        if (self.lockstep and self.steps >= self.max_steps) or (
                self.tolerance > 0 and self.errors.mean() < self.tolerance):
            return None
        return poses, lo, hi

    def _step(self, scene, stamp, pusher, now) -> np.ndarray | None:
        try:
            matched = self._reached(scene)
            if matched is None:
                return self.finish(True, self._summary())
            poses, lo, hi = matched
            v = np.asarray(self.policy(poses, pusher, lo, hi, self.steps), dtype=np.float64)
        except (PlanningError, FloatingPointError) as err:
            return self.finish(False, f"planning failed: {err}")
        # planned_from before steps: the node's action thread reports both once steps changes
        self._planned(stamp, pusher, v, now)
        self._steps += 1
        return v

    def _planned(self, stamp, pusher, first: np.ndarray, now: float) -> None:
        self.planned_from = (stamp, np.asarray(pusher, dtype=np.float64).copy())
        self._planned_stamp = stamp
        self._command = (first, now)

    def _stream_from(self, scene, stamp, pusher, now) -> np.ndarray | None:
        """Continuous: plan from the state at the plan's start (the first boundary after the
        planning is expected to end), and stream it from there."""
        if self.stream.exhausted:
            return None                      # the last action runs; on_tick ends the episode
        t0 = time.perf_counter()
        try:
            matched = self._reached(scene)
            if matched is None:
                return self.finish(True, self._summary())
            poses, lo, hi = matched
            start = self.stream.start_after(now + self.planning_s)
            lead = self.stream.lead(stamp, start, self._plan_start)
            plan = np.asarray(self.policy(poses, pusher, lo, hi, self.steps, lead),
                              dtype=np.float64).reshape(-1, 2)
        except (PlanningError, FloatingPointError) as err:
            return self.finish(False, f"planning failed: {err}")
        took = time.perf_counter() - t0
        # The slower of the last and the average, so one quick plan does not start the next
        # too early (a plan late to its boundary starts a period on).
        self.planning_s = took if self._plan_start is None else max(
            took, 0.7 * self.planning_s + 0.3 * took)
        idle = not self.stream.running
        if idle:
            start = now + took               # nothing runs: start as soon as it is made
        self._plan_start = start
        self._planned(stamp, pusher, plan[0] if len(plan) else STOP, now)
        self.stream.schedule(start, plan)
        # Idle, its first action is due now; else the stream sends at the boundaries.
        return self.stream.due(start) if idle else None

    def _resend(self, now: float) -> np.ndarray | None:
        if self._command is None:
            return None
        v, sent = self._command
        if now - sent < self.settings.resend_after:
            return None
        if self.pusher.newest_stamp() > self._planned_stamp + self.settings.stamp_tolerance:
            return None                      # the world has moved on: it got the command
        self._command = (v, now)
        self.resent += 1
        return v
