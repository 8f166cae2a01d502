"""The ViperX 300 driver: IK speed, how well the simulated arm follows planned pushes, the watchdog.

1. `ik_ms_median`: one IK solve (bounded least squares, analytic Jacobian) as the driver makes
   them, each seeded by the solution 8 mm back along a push (0.4 m/s at 50 Hz), over random
   straight pushes across the workspace; beside it a cold solve from a generic posture and the
   peer, the same solver with a finite-difference Jacobian, on the same targets.
2. `tracking_err_mm_mean`: --trials scenes of the fixed task (osf_common.task objects) with the
   simulated arm as the pusher; the driver takes the arm to its ready pose, the planner plans 30
   actions open loop (the paper's real-robot mode) with the cached dynamics, and the driver
   executes them in action mode, the loop as the nodes run it (joint states at 100 Hz, the
   driver's tick at 50 Hz, 5 ms from a path's sending to its arrival). The error is the distance
   of the simulated tip (PyBullet's own kinematics) from where the commands put it at the same
   instant, counted from plan_lead (50 ms) after the first, when the driver begins each push
   (the integrated velocities, clipped to the workspace as the driver clips), over every
   physics step; `path_err_mm_mean` is the distance to that path regardless of timing. The peer
   is the bridge's floating cylinder given the same commands from the same start; where the
   pushed objects end (`final_pos_err_arm_over_cylinder`, mean final object error to the goal,
   arm over cylinder) says whether the arm does the cylinder's job.
3. `watchdog_stop_s`: the driver node against the fake arm_controller over ROS, continuous mode,
   command_timeout 0.2 s, once the driver says the arm is ready: commands at 20 Hz for 1 s toward
   the workspace's centre line (so no push ends clipped at the workspace's edge), then none; the
   arm moves on for plan_lead (50 ms) after a command's expiry, by design; the
   time from the last command to the last joint state in which the tip still moved (> 0.1 mm
   in 10 ms), median over --stops repeats (target: within 0.3 s). A stop in which the tip was
   not moving when the last command went out measured nothing: it is counted as failed, never
   as a stop in 0 s (two such, pushes clipped at the edge after commands refused while the arm
   was still moving to its ready pose, once pulled the median down).
Usage: source tools/env.sh && python benchmarks/driver.py [--trials 5] [--stops 5]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares
from tqdm import tqdm

from osf_common.cache import default_cache_dir
from osf_common.task import TASK_OBJECTS
from osf_planner.mppi import MPPIConfig
from osf_planner.propnet.model import DynamicsFileError, PropNetDynamics, model_path
from osf_planner.propnet.training import PRESETS, train_dynamics
from osf_planner.push_planner import CostConfig, PushPlanner, position_errors
from osf_sim_bridge.arm_in_loop import SimulatedArm, run_in_loop
from osf_sim_bridge.catalogue import object_spec
from osf_sim_bridge.scenes import sample_scene
from osf_sim_bridge.world import ArmMount, World, WorldConfig
from osf_viperx.pusher_driver import DriverConfig, PusherDriver
from osf_viperx.vx300s import PusherKinematics, load_mount

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent / "tests"))
from _common import write_results  # noqa: E402

REPO = HERE.parent
ACTIONS = 30
LATENCY = 0.005


def kinematics() -> PusherKinematics:
    return PusherKinematics(load_mount(REPO / "calib" / "vx300s_mount.yaml"))


# --- 1. IK ---------------------------------------------------------------------------------
def push_targets(config: DriverConfig, rng, pushes: int = 20, step: float = 0.008):
    """(seed target, target) pairs along random straight pushes in the workspace."""
    x0, x1, y0, y1 = config.workspace
    pairs = []
    for _ in range(pushes):
        a, b = rng.uniform([x0, y0], [x1, y1], size=(2, 2))
        n = max(2, int(np.linalg.norm(b - a) / step))
        line = np.linspace(a, b, n)
        pts = np.column_stack([line, np.full(n, config.push_height)])
        pairs += list(zip(pts[:-1], pts[1:], strict=True))
    return pairs


def fd_solve(kin: PusherKinematics, target, seed):
    """The peer: the driver's problem, least squares with a finite-difference Jacobian."""
    target_base = kin.base_from_table[:3, :3] @ target + kin.base_from_table[:3, 3]
    x0 = np.clip(seed, kin.lower, kin.upper)
    answer = least_squares(lambda q: kin._residual_and_jacobian(q, target_base, x0)[0], x0,
                           jac="2-point", bounds=(kin.lower, kin.upper), method="trf",
                           xtol=1e-12, ftol=1e-12, gtol=1e-12, max_nfev=200)
    return answer.x


def ik_figures(kin: PusherKinematics, config: DriverConfig) -> dict:
    driver = PusherDriver(kin, config)
    pairs = push_targets(config, np.random.default_rng(0))
    seeds = [kin.solve(a, driver._guess(a)) for a, _ in pairs]
    warm, cold, peer, errs, peer_errs = [], [], [], [], []
    for (_, target), seed in zip(pairs, seeds, strict=True):
        t = time.perf_counter()
        q = kin.solve(target, seed)
        warm.append(time.perf_counter() - t)
        errs.append(np.linalg.norm(kin.tip(q) - target))
        guess = driver._guess(target)
        t = time.perf_counter()
        kin.solve(target, guess)
        cold.append(time.perf_counter() - t)
        t = time.perf_counter()
        q = fd_solve(kin, target, seed)
        peer.append(time.perf_counter() - t)
        peer_errs.append(np.linalg.norm(kin.tip(q) - target))
    return {"ik_ms_median": 1000 * statistics.median(warm),
            "ik_cold_ms_median": 1000 * statistics.median(cold),
            "peer_fd_jacobian_ik_ms_median": 1000 * statistics.median(peer),
            "speed_ratio_vs_fd_jacobian": statistics.median(peer) / statistics.median(warm),
            "ik_err_mm_max": 1000 * float(max(errs)),
            "peer_ik_err_mm_max": 1000 * float(max(peer_errs)),
            "ik_solves": len(pairs)}


def command_ms(kin: PusherKinematics) -> float:
    """Planning one continuous-mode command's path (0.2 s ahead: 10 waypoints, 10 IK)."""
    config = DriverConfig(mode="continuous")
    driver = PusherDriver(kin, config)
    with SimulatedArm(kin.table_from_base) as sim:
        run_in_loop(sim, driver, 0.05)
        sim.send(driver.start(sim.time))
        run_in_loop(sim, driver, driver.plan.end - sim.time + 0.1)
        times = []
        for k in range(40):
            v = [0.15 * np.cos(k / 6), -0.15]
            t = time.perf_counter()
            sim.send(driver.command(v, sim.time))
            times.append(time.perf_counter() - t)
            run_in_loop(sim, driver, 0.02)
    return 1000 * statistics.median(times)


# --- 2. Tracking ---------------------------------------------------------------------------
def ideal_path(start_xy, commands, duration, box, times):
    """Where the commands put the tip at ``times`` (seconds since the first command): the
    integrated velocities, each coordinate clipped to ``box`` as the driver clips."""
    x0, x1, y0, y1 = box

    def clip(p):
        return np.array([np.clip(p[0], x0, x1), np.clip(p[1], y0, y1)])

    commands = np.asarray(commands, dtype=float)
    ends = [clip(start_xy)]
    for v in commands:
        ends.append(clip(ends[-1] + v * duration))
    out = np.zeros((len(times), 2))
    for i, t in enumerate(times):
        k = int(t // duration)
        out[i] = ends[-1] if k >= len(commands) else clip(ends[k] + commands[k] * (
            t - k * duration))
    return out


def distance_to_polyline(points, vertices):
    best = np.full(len(points), np.inf)
    for a, b in zip(vertices[:-1], vertices[1:], strict=True):
        ab = b - a
        denom = float(ab @ ab)
        s = np.zeros(len(points)) if denom < 1e-18 else np.clip((points - a) @ ab / denom, 0, 1)
        best = np.minimum(best, np.linalg.norm(points - (a + s[:, None] * ab), axis=1))
    return best


def tracking_trial(seed: int, kin: PusherKinematics, model, config: DriverConfig) -> dict:
    world_config = WorldConfig()
    duration = world_config.action_duration
    specs = [object_spec(n) for n in TASK_OBJECTS]
    rng = np.random.default_rng(seed)
    goal_layout = sample_scene(rng, specs, keep_clear=[config.ready_xy])
    start_layout = sample_scene(rng, specs, keep_clear=[config.ready_xy])
    mount = ArmMount(kin.table_from_base)
    with World(world_config, arm=mount) as world:
        world.reset(list(TASK_OBJECTS), goal_layout.poses)
        goal = world.object_poses()
        world.reset(list(TASK_OBJECTS), start_layout.poses)
        sim = SimulatedArm.in_world(world)
        driver = PusherDriver(kin, config)
        run_in_loop(sim, driver, 0.05)
        sim.send(driver.start(sim.time))
        run_in_loop(sim, driver, driver.plan.end - sim.time + 0.2)
        lo, hi = world.bboxes()
        start_poses, start_tip = world.object_poses(), world.pusher_position()
        planner = PushPlanner(model, MPPIConfig(horizon=ACTIONS), CostConfig(), seed=seed)
        planner.set_goal(goal)
        plan = planner.plan_sequence(start_poses, start_tip, lo, hi, iterations=10)
        t0, rows = sim.time, []
        for v in plan:
            path = driver.command(v, sim.time)
            rows.append(run_in_loop(sim, driver, LATENCY))
            sim.send(path)
            rows.append(run_in_loop(sim, driver, duration - LATENCY))
        rows.append(run_in_loop(sim, driver, 0.3))
        rows = np.vstack(rows)
        arm_final = float(position_errors(world.object_poses(), goal).mean())
    # Each push begins plan_lead after its command (time to plan it on a real machine): the
    # ideal is timed from there, so the figure is the tracking, not that chosen delay.
    ideal = ideal_path(start_tip[:2], plan, duration, config.workspace,
                       np.maximum(rows[:, 0] - t0 - config.plan_lead, 0.0))
    arm_err = np.linalg.norm(np.column_stack([rows[:, 1:3] - ideal,
                                              rows[:, 3] - config.push_height]), axis=1)
    arm_path_err = distance_to_polyline(rows[:, 1:3], ideal[::4])

    # The peer: the floating cylinder from the same start, the same commands.
    with World(world_config) as world:
        world.reset(list(TASK_OBJECTS), start_layout.poses, start_tip[:2])
        tips = []
        for v in plan:
            for _ in range(world_config.action_steps):
                world.physics_step(v)
                tips.append(world.pusher_position())
        tips = np.array(tips)
        times = world_config.time_step * np.arange(1, len(tips) + 1)
        cyl_final = float(position_errors(world.object_poses(), goal).mean())
    cyl_ideal = ideal_path(start_tip[:2], plan, duration, world_config.workspace, times)
    cyl_err = np.linalg.norm(tips[:, :2] - cyl_ideal, axis=1)
    return {"seed": seed, "tracking_err_mm_mean": 1000 * float(arm_err.mean()),
            "tracking_err_mm_max": 1000 * float(arm_err.max()),
            "path_err_mm_mean": 1000 * float(arm_path_err.mean()),
            "peer_cylinder_tracking_err_mm_mean": 1000 * float(cyl_err.mean()),
            "peer_cylinder_tracking_err_mm_max": 1000 * float(cyl_err.max()),
            "initial_pos_err_m": float(position_errors(start_poses, goal).mean()),
            "arm_final_pos_err_m": arm_final, "cylinder_final_pos_err_m": cyl_final}


# --- 3. Watchdog ---------------------------------------------------------------------------
def watchdog_stops(stops: int) -> tuple[list[float], int]:
    """(stop times, s; how many stops measured nothing)."""
    import rclpy
    from geometry_msgs.msg import PointStamped, TwistStamped
    from std_srvs.srv import Trigger

    from ros_harness import (
        NodeProcess,
        call_service,
        executable,
        private_context,
        python_script,
        spin_until,
    )

    out, failed = [], 0
    with private_context() as (context, domain_id):
        node = rclpy.create_node("watchdog_bench", context=context)
        states = []
        node.create_subscription(PointStamped, "/pusher/state", lambda m: states.append(
            (time.monotonic(), np.array([m.point.x, m.point.y]))), 50)
        pub = node.create_publisher(TwistStamped, "/pusher/cmd_vel", 10)
        resume = node.create_client(Trigger, "/viperx_driver/resume")
        driver = [executable("osf_viperx", "viperx_driver"), "--ros-args",
                  "-p", "mode:=continuous", "-p", "command_timeout:=0.2",
                  "-p", "sleep_on_shutdown:=false"]
        fake = python_script(REPO / "tests" / "fake_arm_controller.py")

        def spin_for(seconds):
            end = time.monotonic() + seconds
            spin_until(node, lambda: time.monotonic() >= end, seconds + 5, "time")

        def ready() -> bool:   # commands sent before this are refused (the arm is moving)
            answer = call_service(node, resume, Trigger.Request(), timeout=60)
            return answer.success and answer.message.endswith("is ready")

        try:
            with NodeProcess(fake, domain_id), NodeProcess(driver, domain_id):
                deadline = time.monotonic() + 60
                while not ready():
                    if time.monotonic() > deadline:
                        raise RuntimeError("the driver never said the arm is ready")
                    spin_for(0.2)
                for _ in tqdm(range(stops), desc="watchdog stops", unit="stop"):
                    toward_centre = -0.12 if states[-1][1][1] > 0 else 0.12
                    for _ in range(20):
                        msg = TwistStamped()
                        msg.header.frame_id = "table"
                        msg.twist.linear.y = toward_centre
                        pub.publish(msg)
                        last_command = time.monotonic()
                        spin_for(0.05)
                    first = len(states)
                    spin_for(1.0)
                    stamps = np.array([t for t, _ in states[first - 1:]])
                    tips = np.array([p for _, p in states[first - 1:]])
                    moved = np.linalg.norm(np.diff(tips, axis=0), axis=1) > 1e-4
                    if moved.any() and moved[0]:
                        out.append(float(stamps[1:][moved].max() - last_command))
                    else:
                        failed += 1
        finally:
            node.destroy_node()
    return out, failed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--trials", type=int, default=5)
    parser.add_argument("--stops", type=int, default=5)
    parser.add_argument("--preset", default="full", choices=sorted(PRESETS))
    args = parser.parse_args()
    kin, config = kinematics(), DriverConfig()
    figures = ik_figures(kin, config)
    figures["command_plan_ms_median"] = command_ms(kin)

    cache = default_cache_dir()
    try:
        model = PropNetDynamics.load(model_path(cache, args.preset))
    except DynamicsFileError:
        model, _ = train_dynamics(PRESETS[args.preset], cache)
    trials = [tracking_trial(seed, kin, model, config)
              for seed in tqdm(range(args.trials), desc="tracking trials", unit="trial")]
    for key in ("tracking_err_mm_mean", "path_err_mm_mean",
                "peer_cylinder_tracking_err_mm_mean"):
        figures[key] = float(np.mean([t[key] for t in trials]))
    figures["tracking_err_mm_max"] = float(max(t["tracking_err_mm_max"] for t in trials))
    # No ratio of the two tracking errors: the cylinder follows its path to float precision in
    # some trials (1e-12 mm), and a ratio over ~0 says nothing. What the peer is for: the same
    # commands through the arm and through the cylinder, the same task outcome.
    for key in ("arm_final_pos_err_m", "cylinder_final_pos_err_m", "initial_pos_err_m"):
        figures[f"{key}_mean"] = float(np.mean([t[key] for t in trials]))
    figures["final_pos_err_arm_over_cylinder"] = (figures["arm_final_pos_err_m_mean"]
                                                  / figures["cylinder_final_pos_err_m_mean"])
    stops, failed = watchdog_stops(args.stops)
    figures["watchdog_stop_s"] = statistics.median(stops) if stops else None
    figures["watchdog_stop_s_max"] = max(stops) if stops else None
    figures["watchdog_stops_failed"] = failed
    write_results("driver", figures, notes={
        "targets": {"watchdog_stop_s": "<= 0.3 (command_timeout 0.2)"},
        "tracking": f"{args.trials} trials x {ACTIONS} actions open loop, {args.preset} "
                    f"dynamics, path latency {LATENCY} s, joint states 100 Hz",
        "trials": trials, "watchdog_stops_s": stops})


if __name__ == "__main__":
    main()
