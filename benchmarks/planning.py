"""Planning: the PropNet dynamics' held-out rollouts, MPPI's replanning time, closed-loop pushing.

1. `rollout3_pos_err_mm`: mean object position error after 3-step rollouts on a test split
   used for nothing else (300 trajectories of the appendix's random pushes in the preset's
   scenes, with their own data seed), beside `no_motion_pos_err_mm` (predicting no motion) on
   the same windows (target: at most a quarter of it); `rollout3_breakdown` splits that error by
   object and by how far the object truly moved. `rollouts` gives the same figures on a second
   test split whose pushes are half aimed at objects (contact as MPPI makes it), for every
   preset whose model is in the cache: the other presets are the peers, in the same run.
2. `replan_s_median`: one MPPI replan as the planner makes it (800 samples x horizon 30,
   3 objects, `iterations` updates), from the start scenes of the first trials, and
   `update_s_median` one update alone; the peer is the same replan with every sampled scene
   through the network (`skip_unreached` off), timed in the same run.
3. `closed_loop_gt`: the fixed task (osf_bringup.trials) over --trials seeded trials on ground-truth
   state in the simulator, 50 actions each: final and initial mean position error, mean and
   standard error (target: final <= 0.03 m; the paper's full system 0.078 +- 0.0056 m). The
   peer `closed_loop_gt_appendix_mppi`, same model and trials: one update per replan, costs
   scaled by their range (the planner before ours).
4. `short_push_gt`: the task's last stretch (osf_bringup.trials.short_push_task): from each
   seed's rig scene, the object nearest the pusher 4 cm further on in 8 actions, ours and the
   appendix-MPPI peer on the same trials; `final_over_initial_mean` is the share of the error
   left.
Every trial's record is saved under the cache, keyed by a digest of the planning code, the model
file and the settings, so an interrupted run resumes and a changed planner never reuses them.
Usage: source tools/env.sh && python benchmarks/planning.py [--preset full] [--trials 30]
"""

from __future__ import annotations

import argparse
import itertools
import json
import statistics
import sys
import time
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np
from tqdm import tqdm

from osf_bringup.trials import SHORT_PUSH_ACTIONS, run_trial, sample_task, short_push_task
from osf_common.cache import default_cache_dir
from osf_common.task import EPISODE_ACTIONS
from osf_planner.mppi import MPPIConfig
from osf_planner.propnet.dataset import load_trajectories
from osf_planner.propnet.model import DynamicsFileError, PropNetDynamics, model_path
from osf_planner.propnet.training import (
    PRESETS,
    TrainPreset,
    evaluate,
    final_errors,
    push_data_config,
    train_dynamics,
)
from osf_planner.push_planner import CostConfig, PushPlanner
from osf_sim_bridge.datagen import generate_push_data
from osf_sim_bridge.scenes import PushRecipe
from osf_sim_bridge.world import World

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import (  # noqa: E402
    REPO,
    code_digest,
    file_digest,
    settings_key,
    standard_error,
    write_results,
)

# Training data are generated with seed 0 (train_dynamics' default): the test trajectories'
# own seed gives trajectories that neither training nor the choice of epoch saw.
TEST_DATA_SEED = 1000
# What the trials run: the planner, the simulator, the task, and this script.
CODE = [*(REPO / "src" / "osf_planner" / "osf_planner").rglob("*.py"),
        *(REPO / "src" / "osf_sim_bridge" / "osf_sim_bridge").rglob("*.py"),
        REPO / "src" / "osf_bringup" / "osf_bringup" / "trials.py",
        REPO / "src" / "osf_common" / "osf_common" / "task.py", Path(__file__)]


# The random-walk validation split's size, so every session's figure is on the same trajectories.
TEST_TRAJECTORIES = 300
TEST_PUSHES = {"random_walk": PushRecipe(), "aimed": PushRecipe("aimed")}


def test_split(preset: TrainPreset, cache: Path, pushes: PushRecipe):
    """Test trajectories for this benchmark only: the preset's scenes and world, ``pushes``'
    actions (made once, cached)."""
    config = replace(push_data_config(preset, TEST_DATA_SEED, TEST_TRAJECTORIES), pushes=pushes)
    folder = cache / "push_data" / (f"{preset.name}_test_{TEST_TRAJECTORIES}x{preset.steps}"
                                    f"{pushes.tag}_seed{TEST_DATA_SEED}")
    generate_push_data(folder, config)
    return load_trajectories(folder)


def rollout_figures(model: PropNetDynamics, windows) -> dict:
    scores = evaluate(model, windows)
    return {"rollout3_pos_err_mm": scores["rollout_pos_err_mm"],
            "no_motion_pos_err_mm": scores["no_motion_pos_err_mm"],
            "rollout3_over_no_motion": scores["rollout_pos_err_mm"]
            / scores["no_motion_pos_err_mm"]}


def rollouts_of_cached(cache: Path, splits: dict) -> dict:
    """Every test split's figures for each preset's model that is in the cache."""
    out = {}
    for name in sorted(PRESETS):
        try:
            model = PropNetDynamics.load(model_path(cache, name))
        except DynamicsFileError:
            continue
        out[name] = {split: rollout_figures(model, w) for split, w in splits.items()}
    return out


# How far an object truly moved over a window, mm: the bins of the breakdown.
MOTION_BINS_MM = (0.0, 1.0, 5.0, 20.0, 50.0, float("inf"))


def _part(err: np.ndarray, still: np.ndarray, total: float) -> dict:
    return {"object_windows": int(err.size), "rollout_mm": 1000 * float(err.mean()),
            "no_motion_mm": 1000 * float(still.mean()),
            "over_no_motion": float(err.mean() / still.mean()) if still.mean() > 0 else None,
            "share_of_error": float(err.sum() / total)}


def rollout_breakdown(model: PropNetDynamics, windows, names: np.ndarray) -> dict:
    """Where the test split's rollout error lies (per object, by how far the object truly
    moved, how much the worst 5 % of object-windows carry): what the mean alone cannot say
    about which change would lower it. ``names`` (J, N) of the trajectories the windows were
    cut from, which ``Trajectories.windows`` repeats once per start time."""
    err, still = (e.numpy() for e in final_errors(model, windows))
    names = np.concatenate([names] * (len(err) // len(names)))
    total = float(err.sum())
    worst = np.sort(err.ravel())[::-1][: max(1, err.size // 20)]
    bins = {}
    for lo, hi in itertools.pairwise(MOTION_BINS_MM):
        k = (still * 1000 >= lo) & (still * 1000 < hi)
        bins[f"{lo:g}-{hi:g}"] = _part(err[k], still[k], total)
    return {"worst_5pct_share_of_error": float(worst.sum() / total),
            "by_true_motion_mm": bins,
            "by_object": {n: _part(err[names == n], still[names == n], total)
                          for n in sorted(set(names.ravel()))}}


def replan_seconds(model: PropNetDynamics, scenes, config: MPPIConfig, repeats: int) -> list:
    times = []
    for poses, pusher, lo, hi, goal in scenes:
        planner = PushPlanner(model, config, CostConfig(), seed=0)
        planner.set_goal(goal)
        planner.act(poses, pusher, lo, hi)  # warm-up
        for _ in range(repeats):
            t = time.perf_counter()
            planner.act(poses, pusher, lo, hi)
            times.append(time.perf_counter() - t)
    return times


def closed_loop(model, mppi: MPPIConfig, cost: CostConfig, trials: int, actions: int,
                store: Path, task=sample_task) -> list[dict]:
    """One record per seeded trial of ``task``, each saved under ``store`` as it ends
    (resumable)."""
    store.mkdir(parents=True, exist_ok=True)
    records = []
    with World() as world:
        for seed in tqdm(range(trials), desc=f"closed loop ({store.name})", unit="trial"):
            path = store / f"trial_{seed:03d}.json"
            if path.exists():
                records.append(json.loads(path.read_text()))
                continue
            goal = task(world, seed)
            result = run_trial(world, PushPlanner(model, mppi, cost, seed=seed), goal, actions)
            record = {"seed": seed, "initial": result.initial_error, "final": result.final_error,
                      "errors": result.errors.mean(1).tolist(),
                      "plan_s_median": float(np.median(result.plan_seconds))}
            tmp = path.with_suffix(".tmp")
            tmp.write_text(json.dumps(record))
            tmp.replace(path)
            records.append(record)
    return records


def closed_loop_figures(records: list[dict]) -> dict:
    final = np.array([r["final"] for r in records])
    initial = np.array([r["initial"] for r in records])
    return {"trials": len(records), "final_pos_err_m_mean": float(final.mean()),
            "final_over_initial_mean": float((final / initial).mean()),
            "final_pos_err_m_se": standard_error(final),
            "initial_pos_err_m_mean": float(initial.mean()),
            "initial_pos_err_m_se": standard_error(initial),
            "plan_s_median": float(np.median([r["plan_s_median"] for r in records]))}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--preset", default="full", choices=sorted(PRESETS))
    parser.add_argument("--trials", type=int, default=30)
    parser.add_argument("--actions", type=int, default=EPISODE_ACTIONS)
    parser.add_argument("--replan-scenes", type=int, default=5)
    args = parser.parse_args()
    cache = default_cache_dir()
    preset = PRESETS[args.preset]
    try:
        model = PropNetDynamics.load(model_path(cache, preset.name))
    except DynamicsFileError:
        model, _ = train_dynamics(preset, cache)

    # 1. Rollouts on the test splits.
    test_trajectories = {k: test_split(preset, cache, v) for k, v in TEST_PUSHES.items()}
    splits = {k: t.windows(preset.rollout) for k, t in test_trajectories.items()}
    test = splits["random_walk"]
    breakdown = rollout_breakdown(model, test, test_trajectories["random_walk"].names)
    rollouts = rollouts_of_cached(cache, splits)

    mppi, cost = MPPIConfig(), CostConfig()
    settings = {"preset": preset.name, "actions": args.actions, "mppi": asdict(mppi),
                "cost": asdict(cost), "model": file_digest(model_path(cache, preset.name)),
                "code": code_digest(CODE)}
    key = settings_key(settings)
    store = cache / "benchmarks" / "planning" / key

    # 2. Replanning time, ours and the peer, on the first trials' start scenes.
    scenes = []
    with World() as world:
        for seed in range(args.replan_scenes):
            goal = sample_task(world, seed)
            lo, hi = world.bboxes()
            scenes.append((world.object_poses(), world.pusher_position(), lo, hi, goal))
    ours = replan_seconds(model, scenes, mppi, 3)
    one = replan_seconds(model, scenes, replace(mppi, iterations=1), 3)
    dense = PropNetDynamics(replace(model.config, skip_unreached=False))
    dense.load_state_dict(model.state_dict())
    peer = replan_seconds(dense.eval(), scenes, mppi, 3)

    # 3. Closed loop on ground truth, ours and the peer.
    records = closed_loop(model, mppi, cost, args.trials, args.actions, store)
    appendix = replace(mppi, iterations=1, cost_scale="range")
    peer_store = store.parent / f"{key}-appendix-mppi"
    peer_records = closed_loop(model, appendix, cost, args.trials, args.actions, peer_store)
    short = {name: closed_loop_figures(closed_loop(
        model, config, cost, args.trials, SHORT_PUSH_ACTIONS,
        store.parent / f"{key}-short-push{suffix}", short_push_task))
        for name, config, suffix in (("ours", mppi, ""),
                                     ("appendix_mppi", appendix, "-appendix-mppi"))}
    figures = {
        **rollouts[preset.name]["random_walk"],
        "rollout3_breakdown": breakdown,
        "rollouts": rollouts,
        "replan_s_median": statistics.median(ours),
        "update_s_median": statistics.median(one),
        "peer_dense_replan_s_median": statistics.median(peer),
        "speed_ratio_vs_dense": statistics.median(peer) / statistics.median(ours),
        "closed_loop_gt": closed_loop_figures(records),
        "closed_loop_gt_appendix_mppi": closed_loop_figures(peer_records),
        "short_push_gt": short["ours"],
        "short_push_gt_appendix_mppi": short["appendix_mppi"],
    }
    write_results("planning", figures, notes={
        "targets": {"rollout3_pos_err_mm": "<= no_motion_pos_err_mm / 4",
                    "replan_s_median": "<= 1.0", "closed_loop_gt.final_pos_err_m_mean": "<= 0.03"},
        "paper": "0.078 +- 0.0056 m final error with perception in the loop (30 trials)",
        "preset": preset.name, "test_windows": len(test), "test_data_seed": TEST_DATA_SEED,
        "settings": settings, "records": str(store)})


if __name__ == "__main__":
    main()
