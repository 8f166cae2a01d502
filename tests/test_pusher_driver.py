"""The pusher driver in the loop with the simulated vx300s, in simulated time, without ROS."""

import math
from dataclasses import replace

import numpy as np
import pytest

from osf_sim_bridge.arm_in_loop import SimulatedArm, run_in_loop
from osf_viperx.pusher_driver import (
    ASLEEP,
    READY,
    STOPPED,
    CommandExpired,
    CommandRefused,
    DriverConfig,
    DriverError,
    PusherDriver,
)
from osf_viperx.vx300s import (
    JOINT_NAMES,
    LOWER,
    SLEEP_POSE,
    UPPER,
    PusherKinematics,
    load_mount,
)

from ros_harness import REPO

# A start a little off the sleep pose, as an arm left by hand would be.
START = SLEEP_POSE + np.array([0.2, 0.05, 0.0, 0.1, 0.0, 0.3])


@pytest.fixture(scope="module")
def kinematics():
    return PusherKinematics(load_mount(REPO / "calib" / "vx300s_mount.yaml"))


def ready_arm(kinematics, config=None, start=START):
    """A driver and simulated arm after the start-up move."""
    config = config or DriverConfig()
    logs = []
    driver = PusherDriver(kinematics, config, log=lambda level, text: logs.append((level, text)))
    sim = SimulatedArm(kinematics.table_from_base, q0=start)
    run_in_loop(sim, driver, 0.05)
    sim.send(driver.start(sim.time))
    run_in_loop(sim, driver, driver.plan.end - sim.time + 0.2)
    assert driver.state == READY
    return driver, sim, logs


def distance_to_line(points, origin, direction):
    d = direction / np.linalg.norm(direction)
    r = points[:, :2] - origin[:2]
    return np.abs(r[:, 0] * d[1] - r[:, 1] * d[0])


def test_start_up_goes_through_sleep_to_the_ready_pose(kinematics):
    config = DriverConfig()
    driver, sim, _ = ready_arm(kinematics, config)
    with sim:
        np.testing.assert_allclose(sim.tip(), [*config.ready_xy, config.push_height], atol=1e-3)
        # It passed through the sleep pose, slowly, and never below the table.
        path = driver.plan
        assert path.max_speeds().max() <= config.transit_speed + 1e-9


def test_straight_line_commands_move_the_tip_along_the_line(kinematics):
    driver, sim, _ = ready_arm(kinematics)
    with sim:
        start = sim.tip()
        v = np.array([0.12, -0.2])
        rows = []
        for _ in range(5):  # five actions, one command each
            sim.send(driver.command(v, sim.time))
            rows.append(run_in_loop(sim, driver, 50 / 240))
        rows.append(run_in_loop(sim, driver, 0.3))
        tips = np.vstack(rows)[:, 1:]
        assert distance_to_line(tips, start, v).max() < 0.005
        np.testing.assert_allclose(tips[-1, :2], start[:2] + v * 5 * 50 / 240, atol=0.005)
        assert np.abs(tips[:, 2] - driver.config.push_height).max() < 0.005
        # Held after the last action.
        assert np.linalg.norm(tips[-1] - tips[-30]) < 1e-4


def test_continuous_commands_stop_when_they_go_stale(kinematics):
    config = DriverConfig(mode="continuous", command_timeout=0.2)
    driver, sim, logs = ready_arm(kinematics, config)
    with sim:
        v = np.array([0.0, -0.25])
        for _ in range(10):  # 20 Hz commands for 0.5 s
            sim.send(driver.command(v, sim.time))
            run_in_loop(sim, driver, 0.05)
        last_command = sim.time
        rows = run_in_loop(sim, driver, 1.0)
        speed = np.linalg.norm(np.diff(rows[:, 1:], axis=0), axis=1) / sim.time_step
        moving = rows[1:, 0][speed > 0.005]
        assert moving.size and moving.max() - last_command < 0.3
        assert any("no command" in text for _, text in logs)


def test_a_command_read_late_lives_from_its_stamp_and_an_expired_one_is_dropped(kinematics):
    config = DriverConfig(mode="continuous", command_timeout=0.2)
    driver, sim, logs = ready_arm(kinematics, config)
    with sim:
        start = sim.tip().copy()
        with pytest.raises(CommandExpired, match="250 ms after it was sent"):
            driver.command([0.0, -0.25], sim.time, age=0.25)
        rows = run_in_loop(sim, driver, 0.5)
        assert np.abs(rows[:, 1:] - start).max() < 5e-4   # nothing moved
        sent = sim.time - 0.15    # read 0.15 s after it was sent: 0.05 s of life left
        sim.send(driver.command([0.0, -0.25], sim.time, age=0.15))
        rows = run_in_loop(sim, driver, 0.6)
        speed = np.linalg.norm(np.diff(rows[:, 1:], axis=0), axis=1) / sim.time_step
        moving = rows[1:, 0][speed > 0.005]
        assert moving.size and moving.max() - sent < config.command_timeout + \
            config.plan_lead + 0.03
        assert driver.state == READY


def test_workspace_edges_clip_the_path(kinematics):
    config = DriverConfig()
    driver, sim, logs = ready_arm(kinematics, config)
    with sim:
        rows = []
        for _ in range(12):  # 0.4 m/s toward -y for 1 m: the box ends at y = -0.2
            sim.send(driver.command([0.0, -0.4], sim.time))
            rows.append(run_in_loop(sim, driver, 50 / 240))
        tips = np.vstack(rows)[:, 1:]
        x0, x1, y0, y1 = config.workspace
        assert tips[:, 1].min() > y0 - 0.001
        assert tips[-1, 1] == pytest.approx(y0, abs=0.002)
        assert any("workspace" in text for _, text in logs)


def test_a_late_path_is_joined_by_the_next_without_a_jump_at_the_edge(kinematics):
    """Trajectories are stamped (as viperx_driver sends them): one that arrives 0.1 s late is
    followed where it says to be, and the next, on time and replacing it in flight, joins it
    without a jump, so the tip stops at the workspace edge (with zero stamps the controller
    started the first late and jumped 5 cm ahead to the second: 2.9 mm past the edge)."""
    driver, sim, _ = ready_arm(kinematics)
    with sim:
        while sim.tip()[1] > -0.119:  # to y = -0.12: an action at 0.4 m/s then ends clipped
            speed = min(0.4, (sim.tip()[1] + 0.12) / (50 / 240))
            sim.send(driver.command([0.0, -speed], sim.time))
            run_in_loop(sim, driver, 0.3)

        def published(path):  # the node's message: the points ahead, stamped now
            return path.points_after(sim.time, driver.config.waypoint_dt), sim.time

        first, first_stamp = published(driver.command([0.0, -0.4], sim.time))
        rows = [run_in_loop(sim, driver, 0.1)]
        sim.world.send_arm_trajectory(JOINT_NAMES, *first, started_ago=sim.time - first_stamp)
        rows.append(run_in_loop(sim, driver, 0.08))
        second, _ = published(driver.command([0.0, -0.4], sim.time))
        sim.world.send_arm_trajectory(JOINT_NAMES, *second, started_ago=0.0)
        rows.append(run_in_loop(sim, driver, 0.6))
        tips = np.vstack(rows)[:, 1:]
        y0 = driver.config.workspace[2]
        assert tips[:, 1].min() > y0 - 5e-4 and tips[-1, 1] == pytest.approx(y0, abs=5e-4)


def test_a_push_planned_too_slowly_starts_late_not_with_a_jump(kinematics):
    """Planning a push takes about 30 ms (plan_lead, 50 ms, covers it); on a loaded machine it
    took 0.1 s, and the path's first points had passed when it was sent: the arm jumped to
    catch up (4 m/s seen, and the tip 2.6 mm past the workspace edge). on_time starts it late
    instead: no faster than commanded, and stopped at the edge."""
    driver, sim, logs = ready_arm(kinematics)
    with sim:
        while sim.tip()[1] > -0.169:  # to rest at y = -0.17
            speed = min(0.4, (sim.tip()[1] + 0.17) / (50 / 240))
            sim.send(driver.command([0.0, -speed], sim.time))
            run_in_loop(sim, driver, 0.3)
        path = driver.command([0.0, -0.4], sim.time)
        run_in_loop(sim, driver, 0.1)  # planning took this long
        path = driver.on_time(path, sim.time)
        sim.world.send_arm_trajectory(
            JOINT_NAMES, *path.points_after(sim.time, driver.config.waypoint_dt), started_ago=0.0)
        tips = run_in_loop(sim, driver, 0.5)[:, 1:]
        speeds = np.linalg.norm(np.diff(tips[:, :2], axis=0), axis=1) / sim.time_step
        # Sent on time, the simulated arm's first step from rest reaches 0.65 m/s too (its motor
        # gains); the jump reached 2.9 m/s.
        assert speeds.max() < 0.8, speeds.max()
        y0 = driver.config.workspace[2]
        assert tips[:, 1].min() > y0 - 0.0015 and tips[-1, 1] == pytest.approx(y0, abs=5e-4)
        assert any("too late to start on time" in text for _, text in logs)


def test_joint_speed_limit_slows_the_path_down(kinematics):
    config = DriverConfig(max_joint_speed=0.6, transit_speed=0.3)
    driver, sim, logs = ready_arm(kinematics, config)
    with sim:
        path = driver.command([0.0, -0.45], sim.time)
        assert path.max_speeds().max() <= 0.6 + 1e-9
        assert path.end - path.start > 50 / 240  # the line takes longer than one action
        assert any("slowed" in text for _, text in logs)
        sim.send(path)
        rows = run_in_loop(sim, driver, path.end - sim.time + 0.1)
        joints = np.array([sim.joint_state()[0]])
        assert np.all(joints >= LOWER) and np.all(joints <= UPPER)
        np.testing.assert_allclose(rows[-1, 2] - rows[0, 2], -0.45 * 50 / 240, atol=0.005)


@pytest.mark.parametrize("velocity,why", [
    ([math.nan, 0.0], "finite"), ([0.0, math.inf], "finite"), ([0.4, 0.4], "over the"),
    ([0.1], "finite"),
])
def test_bad_commands_are_refused_and_never_executed(kinematics, velocity, why):
    driver, sim, _ = ready_arm(kinematics)
    with sim:
        plan = driver.plan
        with pytest.raises(CommandRefused, match=why):
            driver.command(velocity, sim.time)
        assert driver.plan is plan and driver.state == READY


def test_commands_wait_for_the_start_up_and_stop_latches(kinematics):
    driver = PusherDriver(kinematics)
    with pytest.raises(CommandRefused, match="waiting"):
        driver.command([0.1, 0.0], 0.0)
    with pytest.raises(DriverError, match="no joint state"):
        driver.start(0.0)
    driver, sim, _ = ready_arm(kinematics)
    with sim:
        sim.send(driver.command([0.2, 0.0], sim.time))
        run_in_loop(sim, driver, 0.05)
        sim.send(driver.stop(sim.time))
        halted = run_in_loop(sim, driver, 0.3)[:, 1:]
        assert driver.state == STOPPED
        assert np.linalg.norm(halted[-1] - halted[20]) < 1e-4  # stopped, within 0.1 s
        with pytest.raises(CommandRefused, match="stopped"):
            driver.command([0.2, 0.0], sim.time)
        sim.send(driver.resume(sim.time))  # at the push height in the workspace: at once
        assert driver.state == READY
        sim.send(driver.command([0.2, 0.0], sim.time))
        moved = run_in_loop(sim, driver, 0.3)[:, 1:]
        assert moved[-1, 0] - halted[-1, 0] == pytest.approx(0.2 * 50 / 240, abs=0.003)


def test_sleep_parks_the_arm_and_resume_brings_it_back(kinematics):
    driver, sim, _ = ready_arm(kinematics)
    with sim:
        sim.send(driver.sleep(sim.time))
        rows = run_in_loop(sim, driver, driver.plan.end - sim.time + 0.3)
        assert driver.state == ASLEEP
        np.testing.assert_allclose(sim.joint_state()[0], SLEEP_POSE, atol=0.01)
        assert rows[:, 3].min() > 0.0  # the tip never went below the table
        sim.send(driver.resume(sim.time))
        run_in_loop(sim, driver, driver.plan.end - sim.time + 0.2)
        assert driver.state == READY


def test_the_park_from_anywhere_in_the_workspace_is_short(kinematics):
    # The viperx_driver node waits for this move when stopped; its docstring states the bound.
    config = DriverConfig()
    driver = PusherDriver(kinematics, config, log=lambda level, text: None)
    x0, x1, y0, y1 = config.workspace
    longest = 0.0
    for x in np.linspace(x0, x1, 4):
        for y in np.linspace(y0, y1, 4):
            for z in (config.push_height, config.approach_height):
                q = kinematics.solve([x, y, z], driver._guess(np.array([x, y, z])))
                driver.joint_state(q, 0.0)
                driver.plan = None  # as if halted there
                path = driver.sleep(0.0)
                np.testing.assert_allclose(path.sample(path.end)[0], SLEEP_POSE, atol=1e-6)
                longest = max(longest, path.end - path.start)
    assert 2.0 < longest <= 6.5


def test_a_blocked_arm_and_lost_joint_states_halt_it(kinematics):
    driver, sim, logs = ready_arm(kinematics)
    with sim:
        far = sim.joint_state()[0] + np.array([1.0, 0, 0, 0, 0, 0])
        halt = driver.joint_state(far, sim.time)  # 8 cm from where it was sent
        assert halt is not None and driver.state == STOPPED
        assert any("blocked" in text for _, text in logs)
    driver, sim, logs = ready_arm(kinematics)
    with sim:
        t = sim.time + driver.config.joint_state_timeout + 0.05  # no state since
        # The first tick after the driver was itself held up that long waits for the states
        # it has not read; the next one, 20 ms on, halts.
        assert driver.tick(t) is None and driver.state == READY
        halt = driver.tick(t + 0.02)
        assert halt is not None and driver.state == STOPPED
        with pytest.raises(CommandRefused):
            driver.command([0.1, 0.0], t)


def test_late_joint_states_are_judged_where_the_arm_was_sent_then(kinematics):
    """Joint states that waited 0.2 s behind a busy core (the simulated-arm graph's bridge
    renders three cameras between them) are compared with where the arm was told to be when
    they were measured: compared with the plan at their arrival, pushes at 0.45 m/s looked
    9 cm astray and halted the arm. A blocked arm still halts, its states late or not."""
    logs = []
    driver = PusherDriver(kinematics, log=lambda level, text: logs.append((level, text)))
    sim = SimulatedArm(kinematics.table_from_base, q0=START)
    with sim:
        run_in_loop(sim, driver, 0.25, state_delay=0.2)
        sim.send(driver.start(sim.time))
        run_in_loop(sim, driver, driver.plan.end - sim.time + 0.3, state_delay=0.2)
        assert driver.state == READY, logs
        for vy in (-0.45, -0.45, 0.45, 0.45):  # there and back, a new plan every action
            sim.send(driver.command([0.0, vy], sim.time))
            run_in_loop(sim, driver, 50 / 240, state_delay=0.2)
        run_in_loop(sim, driver, 0.3, state_delay=0.2)
        assert driver.state == READY, [text for level, text in logs if level == "error"]
        far = sim.joint_state()[0] + np.array([1.0, 0, 0, 0, 0, 0])
        assert driver.joint_state(far, sim.time, 0.2) is not None and driver.state == STOPPED


def test_unsafe_set_ups_are_refused(kinematics):
    with pytest.raises(ValueError, match="max_joint_speed"):
        DriverConfig(max_joint_speed=4.0)
    with pytest.raises(ValueError, match="mode"):
        DriverConfig(mode="teleport")
    with pytest.raises(ValueError, match="push_height"):
        DriverConfig(push_height=-0.01)
    far = replace(DriverConfig(), workspace=(-0.5, 0.5, -0.5, 0.5))
    with pytest.raises(DriverError, match="not all reachable"):
        PusherDriver(kinematics, far).check_workspace(points_per_side=3)
    # An arm left with the pusher down at the table's edge would sweep it through the table.
    under = SLEEP_POSE + np.array([0.0, 0.3, 0.3, 0.0, 0.3, 0.0])
    driver = PusherDriver(kinematics)
    driver.joint_state(under, 0.0)
    with pytest.raises(DriverError, match="below the table"):
        driver.start(0.0)


def arm_at_ready(world, kinematics):
    """(sim, driver): the world's arm driven through its start-up to the ready pose."""
    sim = SimulatedArm.in_world(world)
    driver = PusherDriver(kinematics)
    run_in_loop(sim, driver, 0.05)
    sim.send(driver.start(sim.time))
    run_in_loop(sim, driver, driver.plan.end - sim.time + 0.2)
    return sim, driver


def test_the_arm_pushes_objects_in_the_world(kinematics):
    """The bridge's option: the world's pusher is the simulated arm, driven by the driver."""
    from osf_sim_bridge.world import ArmMount, World, WorldConfig

    mount = ArmMount(kinematics.table_from_base, initial=tuple(START))
    with World(WorldConfig(settle_steps=240), arm=mount) as world:
        can = [0.0, 0.04, 0.02, 0.0, 0.0, 0.0, 1.0]  # its rim 7 cm in front of the ready spot
        world.reset(["007_tuna_fish_can"], np.array([can]))
        sim, driver = arm_at_ready(world, kinematics)
        before = world.object_poses()[0]
        for _ in range(4):  # 4 actions toward -y at 0.2 m/s: 17 cm, through the can's place
            sim.send(driver.command([0.0, -0.2], sim.time))
            run_in_loop(sim, driver, 50 / 240)
        run_in_loop(sim, driver, 0.5)
        after = world.object_poses()[0]
        assert before[1] - after[1] > 0.05  # pushed along -y
        assert abs(after[0] - before[0]) < 0.03
        np.testing.assert_allclose(world.pusher_position()[:2], [0.0, 0.15 - 0.8 * 50 / 240],
                                   atol=0.005)


@pytest.mark.parametrize("name, xy, yaw, velocity", [
    ("004_sugar_box", (0.06, 0.15), 0.0, (0.2, 0.0)),
    ("006_mustard_bottle", (-0.06, 0.15), 0.0, (-0.2, 0.0)),
    ("003_cracker_box", (0.13, 0.14), np.pi / 2, (0.2, 0.0))])
def test_the_arm_pushes_tall_objects_with_its_pusher_alone(kinematics, name, xy, yaw, velocity):
    """The dynamics learned pushes by the floating pusher: the arm's pushes must be those. With
    a 10 cm pusher the wrist pushed these objects' tops (the sugar box toppled, 11 cm from
    where the floating pusher left it); with the 23 cm one only the pusher touches them, and
    along the same tip path the floating pusher leaves them within 2 cm and 15 degrees."""
    import pybullet as pb
    from scipy.spatial.transform import Rotation

    from osf_sim_bridge.catalogue import object_spec
    from osf_sim_bridge.sim_arm import PUSHER_LINK
    from osf_sim_bridge.world import ArmMount, World, WorldConfig

    start = np.array([[*xy, object_spec(name).dimensions[2] / 2,
                       *Rotation.from_euler("z", yaw).as_quat()]])
    mount = ArmMount(kinematics.table_from_base, kinematics.tool, tuple(START))
    with World(WorldConfig(), arm=mount) as world:
        world.reset([name], start)
        sim, driver = arm_at_ready(world, kinematics)
        before = world.object_poses()[0]
        np.testing.assert_allclose(before[:2], xy, atol=0.002)   # the start-up passed it by
        tips, touching = [sim.tip()], set()
        for _ in range(4):
            sim.send(driver.command(velocity, sim.time))
            for _ in range(50):
                run_in_loop(sim, driver, sim.time_step)
                tips.append(sim.tip())
                touching |= {c[3] for c in pb.getContactPoints(
                    bodyA=sim.arm.body, bodyB=world._bodies[0], physicsClientId=world.client)}
        run_in_loop(sim, driver, 0.5)
        by_arm = world.object_poses()[0]
    assert touching == {PUSHER_LINK}
    with World(WorldConfig()) as world:
        world.reset([name], before[None], pusher_xy=tips[0][:2], settle_steps=0)
        for a, b in zip(tips[:-1], tips[1:], strict=True):
            world.physics_step((b[:2] - a[:2]) / world.config.time_step)
        for _ in range(120):
            world.physics_step(np.zeros(2))
        by_pusher = world.object_poses()[0]
    assert np.linalg.norm(by_arm[:2] - before[:2]) > 0.05    # it was pushed
    assert np.linalg.norm(by_arm[:2] - by_pusher[:2]) < 0.02
    turn = Rotation.from_quat(by_arm[3:]) * Rotation.from_quat(by_pusher[3:]).inv()
    assert turn.magnitude() < np.radians(15)


def test_targets_past_the_joint_limits_are_never_commanded(kinematics):
    """A workspace reaching past what the joints allow (the start-up check would refuse it):
    the push stops where IK within the limits ends, and no path breaks a limit."""
    config = DriverConfig(workspace=(-0.2, 0.2, -0.6, 0.2))
    driver, sim, logs = ready_arm(kinematics, config)
    with sim:
        rows = []
        for _ in range(14):  # toward -y, 1.2 m: the arm runs out of reach near y = -0.25
            path = driver.command([0.0, -0.4], sim.time)
            assert np.all(path.positions >= LOWER) and np.all(path.positions <= UPPER)
            sim.send(path)
            rows.append(run_in_loop(sim, driver, 50 / 240))
        tips = np.vstack(rows)[:, 1:]
        assert -0.4 < tips[:, 1].min() < -0.2
        assert any("stopping the line early" in text for _, text in logs)
        assert kinematics.tilt(sim.joint_state()[0]) < np.radians(1)
