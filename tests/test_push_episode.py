"""The push-to-goal episode without ROS: which commands it sends, when, and from which pusher
position, in lock-step and continuous timing, driven by a fake clock."""

import numpy as np
import pytest

from osf_interfaces.arrays import SceneArrays
from osf_planner.episode import (
    STOP,
    EpisodeSettings,
    PushEpisode,
    PusherTrack,
    WorldStatus,
)
from osf_planner.push_planner import PlanningError

NAMES = ["a", "b"]


def scene(x: float, names=NAMES) -> SceneArrays:
    poses = np.array([[x, 0.0, 0.02, 0, 0, 0, 1], [x, 0.1, 0.02, 0, 0, 0, 1]])[:len(names)]
    return SceneArrays(list(names), poses, -0.01 * np.ones((len(names), 3)),
                       0.01 * np.ones((len(names), 3)), np.ones(len(names)))


GOAL = scene(0.2)


class Recorder:
    """A policy that remembers what it was given and answers +x at 0.1 m/s."""

    def __init__(self, error: Exception | None = None):
        self.calls = []
        self.error = error

    def __call__(self, poses, pusher, lo, hi, step, lead=None):
        if self.error is not None:
            raise self.error
        self.calls.append((poses.copy(), np.array(pusher), step, lead))
        return np.array([0.1, 0.0])


class Planned(Recorder):
    """Continuous timing's policy: a plan of ``length`` actions, the k-th (0.01 (k + 1), 0)."""

    def __init__(self, length: int = 5):
        super().__init__()
        self.length = length

    def __call__(self, poses, pusher, lo, hi, step, lead=None):
        super().__call__(poses, pusher, lo, hi, step, lead)
        return np.column_stack([0.01 * np.arange(1, self.length + 1), np.zeros(self.length)])


def episode(timing="lockstep", max_steps=10, policy=None, world=None, **settings):
    track = PusherTrack()
    policy = policy or Recorder()
    ep = PushEpisode(GOAL, max_steps, 0.0, policy, track,
                     EpisodeSettings(timing=timing, **settings), world)
    return ep, track, policy


def test_lockstep_pairs_the_scene_with_the_pusher_state_of_its_stamp():
    ep, track, policy = episode()
    track.add([0.0, -0.1, 0.01], stamp=1.0, now=1.0)
    track.add([0.5, 0.5, 0.01], stamp=0.5, now=2.0)     # received last, not the scene's
    v = ep.on_scene(scene(0.0), stamp=1.0, now=2.1)
    np.testing.assert_array_equal(v, [0.1, 0.0])
    np.testing.assert_array_equal(policy.calls[0][1], [0.0, -0.1, 0.01])
    assert ep.steps == 1
    stamp, pusher = ep.planned_from           # what the feedback reports
    assert stamp == 1.0
    np.testing.assert_array_equal(pusher, [0.0, -0.1, 0.01])


def test_lockstep_waits_for_a_late_pusher_state_then_plans():
    ep, track, policy = episode()
    assert ep.on_scene(scene(0.0), stamp=3.0, now=3.0) is None   # no pusher state of 3.0 yet
    assert ep.on_pusher(now=3.1) is None                          # still none
    track.add([0.01, 0.02, 0.01], stamp=3.0, now=3.2)
    v = ep.on_pusher(now=3.2)
    assert v is not None and ep.steps == 1
    np.testing.assert_array_equal(policy.calls[0][1], [0.01, 0.02, 0.01])


def test_lockstep_does_not_plan_from_a_state_the_world_has_left():
    ep, track, policy = episode()
    track.add([0.0, 0.0, 0.01], stamp=1.0, now=1.0)
    track.add([0.3, 0.3, 0.01], stamp=5.0, now=5.0)     # e.g. the world was reset at 5.0
    assert ep.on_scene(scene(0.0), stamp=1.0, now=5.1) is None
    assert ep.on_pusher(now=5.2) is None and not policy.calls
    assert ep.on_scene(scene(0.1), stamp=5.0, now=6.0) is not None
    np.testing.assert_array_equal(policy.calls[0][1], [0.3, 0.3, 0.01])


def test_lockstep_reports_a_long_wait_for_the_next_scene():
    ep, track, _ = episode(wait_warning=10.0)
    track.add([0.0, 0.0, 0.01], stamp=1.0, now=1.0)
    assert not ep.waiting(50.0)                         # nothing commanded yet
    ep.on_scene(scene(0.0), stamp=1.0, now=2.0)
    assert not ep.waiting(11.0) and ep.waiting(12.5)    # e.g. the estimator died
    ep.sent(4.0)                                        # planning took 2 s: sent at 4.0
    assert not ep.waiting(13.5) and ep.waiting(14.5)
    track.add([0.1, 0.0, 0.01], stamp=2.0, now=13.0)
    ep.on_scene(scene(0.1), stamp=2.0, now=15.0)
    assert not ep.waiting(15.5)


def test_lockstep_sends_only_planned_commands_and_resends_a_lost_one():
    ep, track, _ = episode(resend_after=3.0)
    track.add([0.0, 0.0, 0.01], stamp=1.0, now=1.0)
    assert ep.on_scene(scene(0.0), 1.0, now=1.0) is not None
    # The world re-publishes the state planned from (its pusher state too): nothing is sent.
    track.add([0.0, 0.0, 0.01], stamp=1.0, now=2.0)
    assert ep.on_scene(scene(0.0), 1.0, now=2.0) is None
    assert all(ep.on_tick(now) is None for now in np.arange(1.0, 3.9, 0.1))
    # Past resend_after the world still shows that state: the command was lost; it goes
    # again, not as a new step, and not again before another resend_after.
    again = ep.on_tick(4.1)
    np.testing.assert_array_equal(again, [0.1, 0.0])
    assert (ep.steps, ep.resent) == (1, 1)
    assert ep.on_tick(5.0) is None
    # The world executes it: a newer pusher state. From then on no resend, however long the
    # scene takes (a slow estimator) ...
    track.add([0.02, 0.0, 0.01], stamp=5.0, now=5.0)
    assert all(ep.on_tick(now) is None for now in np.arange(5.0, 30.0, 0.1))
    # ... even when an old observation of the planned-from state comes through late.
    assert ep.on_scene(scene(0.0), 1.0, now=30.0) is None
    # A scene older than the one planned from is ignored; the newer one is the next step.
    assert ep.on_scene(scene(0.0), 0.5, now=30.1) is None
    assert ep.on_scene(scene(0.01), 5.0, now=30.2) is not None and ep.steps == 2


def test_a_slow_estimator_never_adds_world_actions_in_lockstep():
    """A lock-step world, an estimator slower than scene_timeout: every action the world
    executes is one the episode planned."""
    ep, track, _ = episode(max_steps=8, scene_timeout=1.0)
    now, x, stamp, world_actions = 0.0, 0.0, 0.0, 0
    track.add([x - 0.05, 0.0, 0.01], stamp, now)
    pending = [(now + 2.5, scene(x), stamp)]      # each scene takes 2.5 s to estimate
    while not ep.done and now < 100:
        now += 0.1
        commands = [ep.on_tick(now)]
        while pending and pending[0][0] <= now:
            _, sc, st = pending.pop(0)
            commands.append(ep.on_scene(sc, st, now))
        for v in commands:
            if v is None:
                continue
            world_actions += 1                    # the world executes it and re-observes
            x += v[0] * 50 / 240
            stamp = now
            track.add([x - 0.05, 0.0, 0.01], stamp, now)
            pending.append((now + 2.5, scene(x), stamp))
    assert ep.done and ep.success
    assert world_actions == ep.steps == 8


def test_continuous_stops_on_a_stale_scene_and_uses_the_latest_pusher_state():
    ep, track, policy = episode("continuous", scene_timeout=1.0, pusher_timeout=0.5,
                                policy=Planned(10), action_period=0.25)
    track.add([0.0, 0.0, 0.01], stamp=9.0, now=10.0)
    track.add([0.03, 0.0, 0.01], stamp=10.0, now=10.2)
    # The images are from t=9.5, no pusher state of theirs: the newest is planned from.
    assert ep.on_scene(scene(0.0), stamp=9.5, now=10.3) is not None
    np.testing.assert_array_equal(policy.calls[0][1], [0.03, 0.0, 0.01])
    np.testing.assert_allclose(ep.on_tick(10.8), [0.02, 0])   # still fresh: the plan runs
    np.testing.assert_array_equal(ep.on_tick(11.5), STOP)  # stale: stop
    assert ep.on_tick(11.55) is None                       # and the plan is dropped
    assert ep.on_tick(11.6) is None and ep.stale          # not every tick
    np.testing.assert_array_equal(ep.on_tick(12.6), STOP)  # but again after scene_timeout
    # A fresh scene with only a stale pusher state: stop, do not plan.
    np.testing.assert_array_equal(ep.on_scene(scene(0.0), stamp=12.7, now=12.7), STOP)
    assert ep.steps == 2


def test_continuous_streams_each_plan_one_action_per_period_then_stops():
    """The world runs each action for the dynamics' duration, as the model predicted it."""
    ep, track, policy = episode("continuous", policy=Planned(3), action_period=0.25)
    track.add([0.0, 0.0, 0.01], stamp=0.0, now=0.0)
    np.testing.assert_allclose(ep.on_scene(scene(0.0), stamp=0.0, now=0.0), [0.01, 0])
    assert policy.calls[0][3].prior.shape == (0, 2)          # the pusher stood still
    # (ticks a little after each boundary, as the streaming thread wakes)
    assert ep.on_tick(0.2) is None                            # mid-action: nothing new
    np.testing.assert_allclose(ep.on_tick(0.26), [0.02, 0])   # the next boundary
    np.testing.assert_allclose(ep.on_tick(0.51), [0.03, 0])
    np.testing.assert_array_equal(ep.on_tick(0.76), STOP)     # the plan ran out
    assert ep.on_tick(0.9) is None and ep.steps == 3 and not ep.done


def test_continuous_plans_from_the_state_at_the_plans_start():
    """A scene of t=0.3 handled at t=0.6: the plan will start at the boundary t=0.75, so it is
    made from the scene rolled forward through what runs from 0.3 to 0.75: the rest of the
    second action (from 0.3 to 0.51, when the third was sent: 0.84 of it) and the third
    (0.51 to 0.75); the last plan is rolled on by 3 actions."""
    ep, track, policy = episode("continuous", policy=Planned(5), action_period=0.25)
    track.add([0.0, 0.0, 0.01], stamp=0.0, now=0.0)
    ep.on_scene(scene(0.0), stamp=0.0, now=0.0)
    ep.on_tick(0.26)
    ep.on_tick(0.51)
    track.add([0.01, 0.0, 0.01], stamp=0.3, now=0.35)
    assert ep.on_scene(scene(0.01), stamp=0.3, now=0.6) is None   # not yet at its start
    lead = policy.calls[1][3]
    np.testing.assert_allclose(lead.prior, [[0.84 * 0.02, 0], [0.96 * 0.03, 0]], atol=1e-4)
    assert lead.shift == 3
    np.testing.assert_array_equal(policy.calls[1][1], [0.01, 0.0, 0.01])   # its own stamp's
    np.testing.assert_allclose(ep.on_tick(0.76), [0.01, 0])      # the new plan's first
    np.testing.assert_allclose(ep.on_tick(1.01), [0.02, 0])
    assert ep.steps == 5


def test_the_episode_ends_after_max_steps_or_on_a_planning_error():
    ep, track, _ = episode(max_steps=2)
    answers = []
    for k in range(3):      # the world answers each action with its next state
        track.add([0.0, 0.0, 0.01], stamp=float(k), now=float(k))
        answers.append(ep.on_scene(scene(0.0), float(k), float(k)))
    assert answers[0] is not None and answers[1] is not None and answers[2] is None
    assert ep.done and ep.success and ep.steps == 2
    np.testing.assert_allclose(ep.errors, [0.2, 0.2])
    # Continuous: the stream sends no more than max_steps, then stops, and the episode ends.
    ep, track, _ = episode("continuous", max_steps=2, policy=Planned(5), action_period=0.25)
    track.add([0.0, 0.0, 0.01], stamp=0.0, now=0.0)
    sent = [ep.on_scene(scene(0.0), 0.0, 0.0)] + [ep.on_tick(0.25 * k + 0.01) for k in (1, 2)]
    np.testing.assert_allclose(np.array(sent), [[0.01, 0], [0.02, 0], STOP])
    assert not ep.done
    np.testing.assert_array_equal(ep.on_tick(0.55), STOP)
    assert ep.done and ep.success and ep.steps == 2
    ep, track, _ = episode(policy=Recorder(PlanningError("the plan holds NaN")))
    track.add([0.0, 0.0, 0.01], 0.0, 0.0)
    ep.on_scene(scene(0.0), 0.0, 0.0)
    assert ep.done and not ep.success and "NaN" in ep.message
    ep, track, _ = episode()
    track.add([0.0, 0.0, 0.01], 0.0, 0.0)
    ep.on_scene(scene(0.0, names=["a"]), 0.0, 0.0)
    assert ep.done and not ep.success and "lacks the goal's objects b" in ep.message


def test_bad_settings_and_pusher_states_are_refused():
    with pytest.raises(ValueError, match="timing"):
        EpisodeSettings(timing="sometimes")
    with pytest.raises(ValueError, match="resend_after"):
        EpisodeSettings(resend_after=0)
    with pytest.raises(ValueError, match="NaN"):
        PusherTrack().add([np.nan, 0, 0], 0.0, 0.0)


@pytest.mark.parametrize("timing", ["lockstep", "continuous"])
def test_nothing_is_sent_until_the_pusher_is_ready_then_the_waiting_scene_is_planned(timing):
    """An arm still on its way to the ready pose refuses commands: none is planned or sent
    (not even continuous timing's stop for a stale scene), and the scene waits for it."""
    world = WorldStatus()
    world.update("moving", "moving to the ready pose", 0)
    ep, track, policy = episode(timing, world=world)
    track.add([0.0, -0.1, 0.01], stamp=1.0, now=1.0)
    assert ep.on_scene(scene(0.0), stamp=1.0, now=1.0) is None
    assert ep.on_tick(now=5.0) is None and ep.steps == 0 and not policy.calls
    world.update("ready", "the move is done", 0)
    np.testing.assert_array_equal(ep.on_world(now=1.1), [0.1, 0.0])
    assert ep.steps == 1 and not ep.done


def test_a_refused_command_ends_the_episode_uncounted_with_the_worlds_reason():
    world = WorldStatus()
    world.update("ready", "", 3)                     # refusals before this episode
    ep, track, _ = episode(world=world)
    assert ep.on_world(now=0.5) is None and not ep.done
    track.add([0.0, -0.1, 0.01], stamp=1.0, now=1.0)
    ep.on_scene(scene(0.0), stamp=1.0, now=1.0)
    assert ep.steps == 1
    world.update("ready", "command refused: joint states are stale", 4)
    ep.on_world(now=1.2)
    assert ep.done and not ep.success and ep.steps == 0
    assert ep.message == "the world refused a command: command refused: joint states are stale"


def test_a_halted_pusher_ends_the_episode_with_its_reason_even_before_it_starts():
    world = WorldStatus()
    ep, track, _ = episode("continuous", world=world)
    track.add([0.0, -0.1, 0.01], stamp=1.0, now=1.0)
    ep.on_scene(scene(0.0), stamp=1.0, now=1.0)
    world.update("stopped", "the pusher is 66 mm from where it was sent (blocked?)", 0)
    np.testing.assert_array_equal(ep.on_world(now=1.5), STOP)
    assert ep.done and not ep.success and ep.steps == 1
    assert ep.message == ("the pusher is stopped: the pusher is 66 mm from where it was sent "
                          "(blocked?)")
    late, _, _ = episode(world=world)                # started while halted
    late.on_world(now=2.0)
    assert late.done and "stopped" in late.message
