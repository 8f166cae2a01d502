"""Continuous timing: the planner streaming plans to a world that runs on while it plans, against
lock-step, on ground truth and without ROS (``osf_bringup.trials.run_continuous_trial``).

The world runs in simulated time; each plan takes as long as the planning really takes on this
machine (MPPI 400 samples x 1 update, as the continuous graphs plan), scenes come at 10 Hz and
0.4 s old (the perception graph's latency). Figures, on the fixed task's seeded trials (0..N-1):

- `continuous`: the planner's shipped `plan_actions` (planner.yaml): final mean position error,
  mean and standard error, and world seconds per action;
- `lockstep`: the same planner and trials in lock-step (`run_trial`, looking ahead as the node
  does), the peer: `continuous_over_lockstep` is the ratio of their final errors.

`validation` holds the choice of `plan_actions` (1, 2 and 4) on seeds 100-104, which the
reported trials never see. Timing-sensitive: run on a quiet machine. Every trial's record is
saved under the cache, keyed by a digest of the code, the model and the settings, so an
interrupted run resumes and changed code never reuses them.
Usage: source tools/env.sh && python benchmarks/continuous.py [--trials 10]
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np
import torch
import yaml
from tqdm import tqdm

from osf_bringup.trials import run_continuous_trial, run_trial, sample_task
from osf_common.atomic import atomic_write_json
from osf_common.cache import default_cache_dir
from osf_common.task import EPISODE_ACTIONS
from osf_planner.mppi import MPPIConfig
from osf_planner.propnet.model import PropNetDynamics, model_path
from osf_planner.push_planner import CostConfig, PushPlanner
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

CODE = [*(REPO / "src" / "osf_planner" / "osf_planner").rglob("*.py"),
        *(REPO / "src" / "osf_sim_bridge" / "osf_sim_bridge").rglob("*.py"),
        REPO / "src" / "osf_bringup" / "osf_bringup" / "trials.py",
        REPO / "src" / "osf_common" / "osf_common" / "task.py", Path(__file__)]
VALIDATION_SEEDS = range(100, 105)
CHOICES = (1, 2, 4)
LATENCY = 0.4     # s: a scene's age when it reaches the planner in the perception graph
SAMPLES, ITERATIONS = 400, 1   # as the continuous graphs plan (graphs/real_rig.yaml)


def shipped_plan_actions() -> int:
    doc = yaml.safe_load((REPO / "src" / "osf_planner" / "config" / "planner.yaml").read_text())
    return int(doc["/planner"]["ros__parameters"]["plan_actions"])


def trial(world: World, model, seed: int, plan_actions: int | None, actions: int) -> dict:
    """One record; ``plan_actions`` None: lock-step."""
    goal = sample_task(world, seed)
    planner = PushPlanner(model, replace(MPPIConfig(), samples=SAMPLES, iterations=ITERATIONS),
                          CostConfig(), seed=seed)
    if plan_actions is None:
        r = run_trial(world, planner, goal, actions, look_ahead=True)
        return {"seed": seed, "initial": r.initial_error, "final": r.final_error,
                "actions": actions, "world_s_per_action": world.config.action_duration,
                "plan_s_median": float(np.median(r.plan_seconds))}
    r = run_continuous_trial(world, planner, goal, actions, plan_actions, LATENCY)
    return {"seed": seed, "initial": r.initial_error, "final": r.final_error,
            "actions": r.actions, "world_s_per_action": r.world_seconds / max(r.actions, 1),
            "plan_s_median": float(np.median(r.plan_seconds))}


def run(world, model, seeds, plan_actions, actions, store: Path) -> list[dict]:
    store.mkdir(parents=True, exist_ok=True)
    records = []
    label = "lockstep" if plan_actions is None else f"plan_actions {plan_actions}"
    for seed in tqdm(list(seeds), desc=label, unit="trial"):
        path = store / f"trial_{seed:03d}.json"
        if path.exists():
            records.append(json.loads(path.read_text()))
            continue
        record = trial(world, model, seed, plan_actions, actions)
        atomic_write_json(path, record)
        records.append(record)
    return records


def figures_of(records: list[dict]) -> dict:
    final = [r["final"] for r in records]
    return {"trials": len(records), "final_pos_err_m_mean": float(np.mean(final)),
            "final_pos_err_m_se": standard_error(final),
            "initial_pos_err_m_mean": float(np.mean([r["initial"] for r in records])),
            "world_s_per_action": float(np.mean([r["world_s_per_action"] for r in records])),
            "plan_s_median": float(np.median([r["plan_s_median"] for r in records]))}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--trials", type=int, default=10)
    parser.add_argument("--actions", type=int, default=EPISODE_ACTIONS)
    args = parser.parse_args()
    torch.set_num_threads(1)   # the planner node's, beside the graph's other nodes
    cache = default_cache_dir()
    model = PropNetDynamics.load(model_path(cache, "full"))
    settings = {"actions": args.actions, "latency": LATENCY, "samples": SAMPLES,
                "iterations": ITERATIONS, "cost": asdict(CostConfig()),
                "model": file_digest(model_path(cache, "full")), "code": code_digest(CODE)}
    root = cache / "benchmarks" / "continuous" / settings_key(settings)
    chosen = shipped_plan_actions()
    with World() as world:
        validation = {str(k): figures_of(run(world, model, VALIDATION_SEEDS, k, args.actions,
                                              root / f"validation-{k}")) for k in CHOICES}
        seeds = range(args.trials)
        ours = figures_of(run(world, model, seeds, chosen, args.actions, root / f"test-{chosen}"))
        peer = figures_of(run(world, model, seeds, None, args.actions, root / "test-lockstep"))
    write_results("continuous", {
        "plan_actions": chosen, "continuous": ours, "lockstep": peer,
        "continuous_over_lockstep": ours["final_pos_err_m_mean"] / peer["final_pos_err_m_mean"],
        "validation": validation,
    }, notes={"settings": settings, "validation_seeds": list(VALIDATION_SEEDS),
              "records": str(root)})


if __name__ == "__main__":
    main()
