"""Closed loop with perception in the loop, through the whole node graph: the paper's headline.

The same trials as ``planning.py`` (``osf_bringup.trials.sample_task``, task seeds 0..N-1: goal
and start drawn independently and settled), each placed in the running graph by the bridge's
reset to a given arrangement, 50 actions, the error measured on the simulator's ground truth:

- ``perception``: ``graphs/sim_perception.yaml`` (bridge in lock-step at 640x480 -> camera_ingest
  -> estimator with the full KiloOSF models -> planner with the full dynamics);
- ``ground_truth``: ``graphs/sim_ground_truth.yaml``, the same trials, the peer of this run;
- ``open_loop``: the perception graph, the planner planning once from the initial estimate;
- ``objects_2``, ``objects_4``: the perception graph with 2 and 4 objects (400 samples, the
  appendix), 10 trials each;
- ``other_objects``, ``other_objects_ground_truth``: three catalogue objects other than the
  task's, the bowl and the plate (thin, concave) among them (OTHER_OBJECTS), through the
  perception and the ground-truth graphs, 10 trials each: nothing is tuned to the task's three;
- the settings a real rig and the paper use (issue 46), on the same trials as ``perception``:
  ``first_mask`` (``sim_first_mask.yaml``: masks in the first frame only, the appendix's
  setting), ``unlabelled`` (``sim_unlabelled.yaml``: background masks), ``continuous`` (the
  perception graph with the floating pusher and the planner in continuous timing), ``sim_arm``
  (``sim_arm_perception.yaml``: the simulated ViperX 300) and ``real_rig_sim``
  (``sim_real_rig.yaml``: real_rig.yaml's graph, calibrated at start).

Per mode: ``success_within_2cm`` (the share of trials ending with every object within 2 cm of
its goal), ``stale_scenes`` (gaps between the planner's scenes longer than its 1 s
scene_timeout, over all trials), ``arm_halts`` (the pusher reported stopped on /pusher/status)
and ``stalled_episodes`` (episodes that ended short of their actions, or not at all).
In continuous timing an action's time is the episode's time over its actions.
Time per action is split, on this client's clock, into render (command seen -> the world's new
pusher state), ingest (-> its observation), estimate (-> the scene of that state) and plan (->
the next command). Every trial is saved under the cache as it ends, keyed by a digest of the
code, the mode's models and the settings, so an interrupted run resumes and a mode added later
reuses the others' trials. A run of some ``--modes`` keeps the other modes' figures from the
last JSON, each with the settings, command and date of the run that measured it (``notes.runs``).
Targets (issue 15): perception <= 0.04 m (half the paper's 0.078 m), within 1.3x of ground
truth, <= 2.0 s per action.
Usage: source tools/env.sh && python benchmarks/closed_loop.py [--trials 30] [--modes ...]
       [--kiloosf full] [--dynamics full]
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import rclpy
from action_msgs.msg import GoalStatus
from geometry_msgs.msg import Point, PointStamped, TwistStamped
from rclpy.action import ActionClient
from rclpy.node import Node
from rclpy.qos import QoSDurabilityPolicy, QoSProfile
from tqdm import tqdm

from osf_bringup.graph import GraphFile
from osf_bringup.launcher import Launcher
from osf_bringup.nodes.operator import ready_arm
from osf_bringup.trials import sample_task
from osf_common.atomic import atomic_write_json
from osf_common.cache import default_cache_dir
from osf_common.nodes import replies
from osf_common.share import installed_file
from osf_common.task import EPISODE_ACTIONS, TASK_OBJECTS
from osf_interfaces import conversions as conv
from osf_interfaces.action import PushToGoal
from osf_interfaces.msg import Observation, PusherStatus, SceneState
from osf_interfaces.srv import ResetEpisode
from osf_perception.kiloosf.model import KiloOSF, ModelFileError
from osf_perception.kiloosf.model import model_path as kiloosf_path
from osf_planner.episode import EpisodeSettings
from osf_planner.mppi import samples_for
from osf_planner.propnet.model import DynamicsFileError, PropNetDynamics, model_path
from osf_planner.push_planner import position_errors
from osf_sim_bridge.world import World

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import (  # noqa: E402
    REPO,
    RESULTS,
    code_digest,
    file_digest,
    settings_key,
    standard_error,
    write_results,
)

ENDED = (GoalStatus.STATUS_SUCCEEDED, GoalStatus.STATUS_ABORTED, GoalStatus.STATUS_CANCELED)
FOURTH_OBJECT = "004_sugar_box"
OTHER_OBJECTS = ["024_bowl", "029_plate", "004_sugar_box"]
MODES = ("perception", "ground_truth", "open_loop", "objects_2", "objects_4", "other_objects",
         "other_objects_ground_truth", "first_mask", "unlabelled", "continuous", "sim_arm",
         "real_rig_sim")
GRAPHS = {"first_mask": "sim_first_mask.yaml", "unlabelled": "sim_unlabelled.yaml",
          "continuous": "sim_perception.yaml", "sim_arm": "sim_arm_perception.yaml",
          "real_rig_sim": "sim_real_rig.yaml"}
CONTINUOUS_MODES = ("continuous", "sim_arm", "real_rig_sim")
SCENE_TIMEOUT = EpisodeSettings().scene_timeout   # the planner's, s
GROUND_TRUTH_MODES = ("ground_truth", "other_objects_ground_truth")
OTHER_MODES = ("objects_2", "objects_4", "other_objects", "other_objects_ground_truth")


def mode_objects(mode: str) -> list[str]:
    return {"objects_2": list(TASK_OBJECTS[:2]),
            "objects_4": [*TASK_OBJECTS, FOURTH_OBJECT],
            "other_objects": OTHER_OBJECTS,
            "other_objects_ground_truth": OTHER_OBJECTS}.get(mode, list(TASK_OBJECTS))


# What the benchmark's graphs run: every package, and of the bringup only
# the runner, the trials and the graph files (not push_demo nor its shipped weights).
NOT_RUN = ("src/osf_bringup/osf_bringup/nodes/",
           "src/osf_bringup/osf_bringup/demo.py", "src/osf_bringup/osf_bringup/weights.py")


def graph_code() -> list[Path]:
    """Every source, config and graph file the graph runs, and this script."""
    return [*(p for p in (REPO / "src").rglob("*")
              if p.suffix in {".py", ".yaml", ".xml", ".msg", ".srv", ".action"}
              and not str(p.relative_to(REPO)).startswith(NOT_RUN)), Path(__file__)]


class Client(Node):
    """Resets the world, sends goals, and times each action's stages from what it hears."""

    def __init__(self, truth_topic: str):
        super().__init__("closed_loop_benchmark")
        self.truth: list[SceneState] = []
        self.scenes: list[SceneState] = []                 # what the planner is sent
        self.events: list[tuple[str, float, float]] = []   # (kind, stamp, received)
        self.create_subscription(SceneState, truth_topic, self.truth.append, 50)
        self.create_subscription(SceneState, "/osf/scene", self.scenes.append, 50)
        self._note(TwistStamped, "/pusher/cmd_vel", "command")
        self._note(PointStamped, "/pusher/state", "state")
        self._note(Observation, "/osf/observation", "observation")
        self._note(SceneState, "/osf/scene", "scene")
        self.halts: list[float] = []          # when the pusher reported itself stopped
        self.create_subscription(PusherStatus, "/pusher/status", self._on_status, QoSProfile(
            depth=1, durability=QoSDurabilityPolicy.TRANSIENT_LOCAL))
        self.reset_client = self.create_client(ResetEpisode, "/sim/reset_episode")
        self.action = ActionClient(self, PushToGoal, "/osf/push_to_goal")

    def _on_status(self, msg: PusherStatus) -> None:
        if msg.state == "stopped":
            self.halts.append(time.monotonic())

    def _note(self, msg_type, topic, kind):
        def callback(msg):
            stamp = conv.time_to_seconds(msg.header.stamp)
            self.events.append((kind, stamp, time.monotonic()))
        self.create_subscription(msg_type, topic, callback, 50)

    def spin_until(self, predicate, timeout: float, what: str, launcher: Launcher) -> None:
        deadline = time.monotonic() + timeout
        while not predicate():
            rclpy.spin_once(self, timeout_sec=0.05)
            launcher.poll()
            if time.monotonic() > deadline:
                raise TimeoutError(f"no {what} within {timeout:.0f} s (see {launcher.logs}/)")

    def place(self, names, start: np.ndarray, pusher_xy, launcher) -> tuple[SceneState, float]:
        request = ResetEpisode.Request(object_names=names,
                                       object_poses=[conv.array_to_pose(p) for p in start],
                                       pusher_position=Point(x=float(pusher_xy[0]),
                                                             y=float(pusher_xy[1])))
        answer = replies.call_service(self, self.reset_client, request, timeout=120, attempt=30)
        if not answer.success:
            raise RuntimeError(f"the bridge refused the arrangement: {answer.message}")
        stamp = conv.time_to_seconds(answer.scene.header.stamp)
        return answer.scene, stamp

    def push(self, goal: conv.SceneArrays, actions: int, launcher,
             timeout: float) -> PushToGoal.Result | None:
        """The episode's result; None when it did not end within ``timeout`` (cancelled)."""
        handle = replies.send_goal(self, self.action, PushToGoal.Goal(
            goal=conv.arrays_to_scene(goal), max_steps=actions), timeout=60)
        if not handle.accepted:
            raise RuntimeError("the planner rejected the goal")
        try:
            self.spin_until(lambda: handle.status in ENDED, timeout, "end of the episode",
                            launcher)
        except TimeoutError:
            handle.cancel_goal_async()
            self.spin_until(lambda: handle.status in ENDED, 60, "the cancel", launcher)
            return None
        return replies.action_result(self, handle, timeout=60).result


def stage_seconds(events, since: float) -> dict[str, list[float]]:
    """Per action: render, ingest, estimate, plan (s), from the events after ``since``."""
    ev = [e for e in events if e[2] >= since]
    first = {}
    for kind, stamp, received in ev:
        first.setdefault((kind, round(stamp, 6)), received)
    out = {"render": [], "ingest": [], "estimate": [], "plan": [], "action": []}
    commands = [r for k, _, r in ev if k == "command"]
    states = sorted({(r, s) for (k, s), r in first.items() if k == "state"})
    for c0, c1 in zip(commands, commands[1:], strict=False):
        after = [(r, s) for r, s in states if r > c0]
        if not after:
            continue
        t_state, stamp = after[0]
        t_obs = first.get(("observation", stamp))
        t_scene = first.get(("scene", stamp))
        out["render"].append(t_state - c0)
        if t_obs is not None and t_scene is not None:
            out["ingest"].append(t_obs - t_state)
            out["estimate"].append(t_scene - t_obs)
            out["plan"].append(c1 - t_scene)
        out["action"].append(c1 - c0)
    return out


def start_graph(mode: str, names, args, cache: Path, logs: Path) -> Launcher:
    perception = mode not in GROUND_TRUTH_MODES
    graph = GRAPHS.get(mode, "sim_perception.yaml" if perception else "sim_ground_truth.yaml")
    planner = {"model_path": str(model_path(cache, args.dynamics)), "seed": 0,
               "mode": "open_loop" if mode == "open_loop" else "closed_loop"}
    if mode not in CONTINUOUS_MODES:   # those keep their graph's (the real rig's) planner
        planner["samples"] = samples_for(len(names))
    if args.planner_threads is not None:
        planner["torch_threads"] = args.planner_threads
    overrides = {"bridge": {"objects": names}, "planner": planner}
    if perception:
        overrides["estimator"] = {"objects": names, "preset": args.kiloosf, "state_file": ""}
    if mode == "continuous":   # the floating pusher under the real rig's planner
        overrides["bridge"]["mode"] = "continuous"
        real = {n.name: n for n in GraphFile.load(installed_file(
            "osf_bringup", "graphs/real_rig.yaml")).nodes}["planner"].parameters
        planner.update({k: v for k, v in real.items() if k not in planner})
    if mode == "real_rig_sim":   # the calibration goes to the store, not the working folder
        rig = logs.parent / "sim_rig"
        overrides["bridge"]["calibration_shoot"] = str(rig / "board")
        overrides["calibrator"] = {"image_folder": str(rig / "board"),
                                   "output_file": str(rig / "rig.yaml")}
    launcher = Launcher(GraphFile.load(installed_file("osf_bringup", "graphs/" + graph),
                                       overrides), logs,
                        env={"ROS_DOMAIN_ID": str(args.domain_id)})
    return launcher.start()


def run_mode(mode: str, trials: int, args, cache: Path, store: Path) -> list[dict]:
    names = mode_objects(mode)
    store.mkdir(parents=True, exist_ok=True)
    todo = [s for s in range(trials) if not (store / f"trial_{s:03d}.json").exists()]
    if todo:
        tasks = {}
        with World() as world:
            for seed in todo:
                goal = sample_task(world, seed, names)
                tasks[seed] = (goal, world.object_poses(), world.pusher_position()[:2])
        rclpy.init(domain_id=args.domain_id)
        # On ground truth the bridge's /sim/ground_truth is remapped onto /osf/scene.
        perception = mode not in GROUND_TRUTH_MODES
        client = Client("/sim/ground_truth" if perception else "/osf/scene")
        launcher = start_graph(mode, names, args, cache, store / "logs")
        try:
            client.spin_until(lambda: client.reset_client.service_is_ready()
                              and client.action.server_is_ready(), 300, "graph", launcher)
            for seed in tqdm(todo, desc=mode, unit="trial"):
                record = run_trial(client, launcher, names, seed, *tasks[seed], args.actions,
                                   perception=perception,
                                   continuous=mode in CONTINUOUS_MODES)
                atomic_write_json(store / f"trial_{seed:03d}.json", record)
        finally:
            launcher.stop()
            client.destroy_node()
            rclpy.try_shutdown()
    return [json.loads((store / f"trial_{s:03d}.json").read_text()) for s in range(trials)]


def run_trial(client: Client, launcher, names, seed, goal, start, pusher_xy, actions,
              perception: bool, continuous: bool = False) -> dict:
    if any(n.name == "viperx_driver" for n in launcher.graph.nodes):
        ready_arm(client, lambda s: rclpy.spin_once(client, timeout_sec=s))
    scene, stamp = client.place(names, start, pusher_xy, launcher)
    placed = conv.scene_to_arrays(scene)
    if perception:   # the estimate of the start state, before the clock of the episode runs
        t0 = time.monotonic()
        client.spin_until(lambda: any(k == "scene" and abs(s - stamp) < 1e-6
                                      for k, s, _ in client.events), 600,
                          "estimate of the start scene", launcher)
        first_estimate = time.monotonic() - t0
    since = time.monotonic()
    halts_before = len(client.halts)
    goal_scene = conv.SceneArrays(names, goal, placed.bbox_min, placed.bbox_max,
                                  np.ones(len(names)))
    result = client.push(goal_scene, actions, launcher, timeout=max(300.0, 12.0 * actions))
    seconds = time.monotonic() - since
    steps = 0 if result is None else int(result.steps)
    if continuous:   # the world runs on: its state a moment after the last action
        end_time = time.monotonic() + 1.0
        client.spin_until(lambda: time.monotonic() > end_time, 5, "the world", launcher)
    else:
        client.spin_until(lambda: client.truth and client.truth[-1].step >= placed.step
                          + steps, 30, "the world's last state", launcher)
    end = conv.scene_to_arrays(client.truth[-1])
    idx = [end.names.index(n) for n in names]
    final = position_errors(end.poses[idx], goal)
    scenes = sorted(r for k, _, r in client.events if k == "scene" and r >= since)
    record = {"seed": seed, "objects": names, "steps": steps,
              "initial": float(position_errors(placed.poses, goal).mean()),
              "final": float(final.mean()), "within_2cm": bool(np.all(final < 0.02)),
              "seconds": seconds, "stages": stage_seconds(client.events, since),
              "stale_scenes": int(sum(b - a > SCENE_TIMEOUT
                                      for a, b in zip(scenes, scenes[1:], strict=False))),
              "arm_halts": len(client.halts) - halts_before,
              "stalled": result is None or steps < actions}
    if continuous:
        record["s_per_action"] = seconds / max(steps, 1)
    if perception:
        record["first_estimate_s"] = first_estimate
        record["trace"] = trace(client, names, stamp)
    client.events.clear()
    client.scenes.clear()
    client.truth[:-1] = []
    return record


def trace(client: Client, names, since: float) -> dict:
    """Per world state of the episode that got a scene: the estimate and the truth (poses in
    ``names`` order, rounded to 0.1 mm), for reading a trial's failure afterwards."""
    truth = {round(conv.time_to_seconds(m.header.stamp), 6): m for m in client.truth}
    out = {"step": [], "estimate": [], "truth": [], "estimate_pos_err_m": []}
    for msg in client.scenes:
        stamp = round(conv.time_to_seconds(msg.header.stamp), 6)
        if stamp < since - 1e-6 or stamp not in truth:
            continue
        est, true = conv.scene_to_arrays(msg), conv.scene_to_arrays(truth[stamp])
        est_poses = est.poses[[est.names.index(n) for n in names]]
        true_poses = true.poses[[true.names.index(n) for n in names]]
        out["step"].append(int(true.step))
        out["estimate"].append(np.round(est_poses, 4).tolist())
        out["truth"].append(np.round(true_poses, 4).tolist())
        out["estimate_pos_err_m"].append(float(position_errors(est_poses, true_poses).mean()))
    return out


def figures_of(records: list[dict]) -> dict:
    final = np.array([r["final"] for r in records])
    initial = np.array([r["initial"] for r in records])
    actions = [r["s_per_action"] for r in records if "s_per_action" in r] or \
        [t for r in records for t in r["stages"]["action"]]
    out = {"trials": len(records), "final_pos_err_m_mean": float(final.mean()),
           "final_pos_err_m_se": standard_error(final),
           "initial_pos_err_m_mean": float(initial.mean()),
           "initial_pos_err_m_se": standard_error(initial),
           "s_per_action_median": statistics.median(actions) if actions else None}
    if all("within_2cm" in r for r in records):   # trials of the modes that count these
        out["success_within_2cm"] = float(np.mean([r["within_2cm"] for r in records]))
        out["stale_scenes"] = sum(r["stale_scenes"] for r in records)
        out["arm_halts"] = sum(r["arm_halts"] for r in records)
        out["stalled_episodes"] = sum(r["stalled"] for r in records)
    for stage in ("render", "ingest", "estimate", "plan"):
        values = [t for r in records for t in r["stages"][stage]]
        out[f"{stage}_s_median"] = statistics.median(values) if values else None
    firsts = [r["first_estimate_s"] for r in records if "first_estimate_s" in r]
    if firsts:
        out["first_estimate_s_median"] = statistics.median(firsts)
    traced = [e for r in records for e in r.get("trace", {}).get("estimate_pos_err_m", [])]
    if traced:  # how far the scenes the planner got were from the truth, over every state
        out["estimate_pos_err_m_mean"] = float(np.mean(traced))
        out["estimate_pos_err_m_max"] = float(np.max(traced))
        out["estimate_pos_err_m_by_object"] = estimate_errors_by_object(records)
    return out


def estimate_errors_by_object(records: list[dict]) -> dict[str, float]:
    """Each object's mean estimate error over every traced state: a thin or concave object's
    own figure, which the mean over the scene would hide."""
    errors: dict[str, list[float]] = {}
    for r in records:
        trace = r.get("trace", {})
        for est, true in zip(trace.get("estimate", []), trace.get("truth", []), strict=True):
            for name, e in zip(r["objects"], position_errors(np.array(est), np.array(true)),
                               strict=True):
                errors.setdefault(name, []).append(float(e))
    return {name: float(np.mean(e)) for name, e in errors.items()}


def with_earlier_modes(figures: dict, notes: dict, path: Path) -> tuple[dict, dict]:
    """A run of some modes keeps the figures of the modes it did not run from the last
    ``closed_loop.json``, each with the settings (code digest, models), store, command and date
    it was measured with, so one file holds every mode and says which run gave which."""
    try:
        earlier = json.loads(path.read_text())
    except (OSError, ValueError):
        return figures, notes
    old_notes = earlier.get("notes", {})
    old_settings = old_notes.get("settings", {})
    old_runs = old_notes.get("runs", {})
    for mode in MODES:
        if mode in figures or mode not in earlier.get("figures", {}):
            continue
        figures[mode] = earlier["figures"][mode]
        if "code" in old_settings:  # a file from before per-mode settings: one run, all modes
            notes["settings"][mode] = old_settings
            notes["stores"][mode] = f"{old_notes.get('store', '?')}/{mode}"
            notes["runs"][mode] = {"command": earlier.get("command"), "date": earlier.get("date")}
        else:
            notes["settings"][mode] = old_settings.get(mode)
            notes["stores"][mode] = old_notes.get("stores", {}).get(mode)
            notes["runs"][mode] = old_runs.get(mode, {"command": earlier.get("command"),
                                                      "date": earlier.get("date")})
    return {m: figures[m] for m in MODES if m in figures}, notes


def check_models(args, cache: Path, mode: str) -> dict:
    """The digests of the models ``mode`` uses; a clear error naming the training command when
    one is missing."""
    try:
        PropNetDynamics.load(model_path(cache, args.dynamics))
    except DynamicsFileError as err:
        sys.exit(f"closed_loop: {err}\n  train it: train_dynamics --preset {args.dynamics}")
    digests = {"dynamics": file_digest(model_path(cache, args.dynamics))}
    for name in sorted(mode_objects(mode)) if mode not in GROUND_TRUTH_MODES else []:
        path = kiloosf_path(cache, name, args.kiloosf)
        try:
            KiloOSF.load(path, name)
        except ModelFileError as err:
            sys.exit(f"closed_loop: {err}\n  train it: train_kiloosf --preset {args.kiloosf} "
                     f"--object {name}")
        digests[name] = file_digest(path)
    return digests


def trials_of(mode: str, args) -> int:
    if mode in OTHER_MODES:
        return args.trials_other
    if mode == "open_loop":
        return args.trials_open_loop or args.trials
    return args.trials


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--trials", type=int, default=30, help="trials of the 3-object modes")
    p.add_argument("--trials-other", type=int, default=10,
                   help="trials with 2 and 4 objects, and with the other objects")
    p.add_argument("--trials-open-loop", type=int, default=None,
                   help="open-loop trials; default: --trials")
    p.add_argument("--actions", type=int, default=EPISODE_ACTIONS)
    p.add_argument("--modes", nargs="+", default=list(MODES), choices=MODES)
    p.add_argument("--kiloosf", default="full", choices=("quick", "full"))
    p.add_argument("--dynamics", default="full", choices=("quick", "full"))
    p.add_argument("--domain-id", type=int, default=77)
    p.add_argument("--planner-threads", type=int, default=None,
                   help="the planner's torch_threads (default: the graph file's)")
    args = p.parse_args()
    cache = default_cache_dir()
    code = code_digest(graph_code())
    # Each mode's trials are keyed by what that mode runs: the code, its models, the settings
    # (so adding a mode with a fourth object reuses the 3-object trials).
    settings, stores, figures = {}, {}, {}
    for mode in args.modes:
        settings[mode] = {"code": code, "models": check_models(args, cache, mode),
                          "actions": args.actions, "kiloosf": args.kiloosf,
                          "dynamics": args.dynamics}
        if args.planner_threads is not None:  # absent by default: the stores keep their keys
            settings[mode]["planner_threads"] = args.planner_threads
        stores[mode] = cache / "benchmarks" / "closed_loop" / settings_key(settings[mode]) / mode
    for mode in args.modes:
        figures[mode] = figures_of(run_mode(mode, trials_of(mode, args), args, cache,
                                            stores[mode]))
    run = {"command": " ".join([Path(sys.executable).name, *sys.argv]),
           "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
    notes = {"settings": settings, "stores": {m: str(p) for m, p in stores.items()},
             "runs": {mode: run for mode in args.modes}}
    # An experiment on the planner's threads has a file of its own: a few trials of it must
    # never stand in for the headline's figures in closed_loop.json.
    name = "closed_loop" if args.planner_threads is None else \
        f"closed_loop_planner_threads_{args.planner_threads}"
    figures, notes = with_earlier_modes(figures, notes, RESULTS / f"{name}.json")
    if "perception" in figures and "ground_truth" in figures:
        figures["perception_over_ground_truth"] = (
            figures["perception"]["final_pos_err_m_mean"]
            / figures["ground_truth"]["final_pos_err_m_mean"])
    if "other_objects" in figures and "other_objects_ground_truth" in figures:
        figures["other_objects_over_ground_truth"] = (
            figures["other_objects"]["final_pos_err_m_mean"]
            / figures["other_objects_ground_truth"]["final_pos_err_m_mean"])
    if "perception" in figures:
        figures["s_per_action_median"] = figures["perception"]["s_per_action_median"]
    write_results(name, figures, {
        **notes,
        "targets": {"perception.final_pos_err_m_mean": 0.04, "perception_over_ground_truth": 1.3,
                    "s_per_action_median": 2.0},
        "paper": {"perception.final_pos_err_m_mean": 0.078, "se": 0.0056}})


if __name__ == "__main__":
    main()
