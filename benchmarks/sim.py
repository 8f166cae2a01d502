"""Simulated world speed: rendering, pushing, trajectory generation.

Baselines timed in the same run: PyBullet's bare getCameraImage (what our camera adds on top of
it: matrices, label and depth conversion) and bare stepSimulation (what the pusher control adds).
Usage: source tools/env.sh && python benchmarks/sim.py [--repeats N]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pybullet as pb
from tqdm import tqdm

from osf_common.task import TASK_OBJECTS
from osf_interfaces.calibration_file import load_calibration
from osf_sim_bridge.camera import Light, SimCamera
from osf_sim_bridge.catalogue import object_spec
from osf_sim_bridge.datagen import PushDataConfig, generate_push_data
from osf_sim_bridge.scenes import sample_scene
from osf_sim_bridge.world import World

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import median_time, write_results  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
NAMES = list(TASK_OBJECTS)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeats", type=int, default=15)
    parser.add_argument("--trajectories", type=int, default=12)
    args = parser.parse_args()

    rig = load_calibration(REPO / "calib" / "sim_default.yaml")
    cams = [SimCamera.from_calibration(c) for c in rig]
    cam = cams[1]
    small = cam.scaled(128, 128)
    light = Light()
    world = World()
    layout = sample_scene(np.random.default_rng(0), [object_spec(n) for n in NAMES])
    world.reset(NAMES, layout.poses, layout.pusher_xy)

    fig = {}
    steps = tqdm(total=6, desc="sim benchmark")
    fig["render_ms_640x480"] = 1e3 * median_time(lambda: world.render(cam, light), args.repeats)
    steps.update()
    fig["render_ms_128x128"] = 1e3 * median_time(lambda: world.render(small, light), args.repeats)
    steps.update()
    fig["render_ms_640x480_no_shadow"] = 1e3 * median_time(
        lambda: world.render(cam, Light(shadow=False)), args.repeats)
    steps.update()

    def bare_render():
        pb.getCameraImage(640, 480, cam.view_matrix(), cam.projection_matrix(),
                          lightDirection=list(light.direction), shadow=1,
                          renderer=pb.ER_TINY_RENDERER, physicsClientId=world.client)

    fig["baseline_bare_getcameraimage_ms_640x480"] = 1e3 * median_time(bare_render, args.repeats)
    fig["render_overhead_ratio"] = (fig["render_ms_640x480"]
                                    / fig["baseline_bare_getcameraimage_ms_640x480"])
    steps.update()

    rng = np.random.default_rng(1)
    actions = rng.uniform(-0.3, 0.3, size=(200, 2))
    world.reset(NAMES, layout.poses, layout.pusher_xy)
    t = time.perf_counter()
    for a in actions:
        world.step(a)
    fig["push_steps_per_s"] = len(actions) / (time.perf_counter() - t)
    fig["push_real_time_factor"] = fig["push_steps_per_s"] * world.config.action_duration

    t = time.perf_counter()
    for _ in range(len(actions) * world.config.action_steps):
        pb.stepSimulation(physicsClientId=world.client)
    fig["baseline_bare_actions_per_s"] = len(actions) / (time.perf_counter() - t)
    fig["pusher_control_overhead_ratio"] = (fig["baseline_bare_actions_per_s"]
                                            / fig["push_steps_per_s"])
    steps.update()
    world.close()

    with tempfile.TemporaryDirectory() as tmp:
        cfg = PushDataConfig(trajectories=args.trajectories, shard_size=args.trajectories)
        t = time.perf_counter()
        generate_push_data(Path(tmp), cfg, progress=False)
        fig["trajectories_per_s"] = args.trajectories / (time.perf_counter() - t)
    steps.update()
    steps.close()
    write_results("sim", {k: round(v, 3) for k, v in fig.items()}, notes={
        "render": "one camera, RGB + label mask + metric depth, TinyRenderer with shadows, "
                  "3 catalogue objects and the pusher on the table; median of repeats",
        "push_steps_per_s": "actions (50 physics steps at 240 Hz) per second, 3 objects, no "
                            "rendering; real_time_factor = simulated seconds per wall second",
        "trajectories_per_s": "the appendix generator: 3 random objects, 1000 settle steps, "
                              "50 random actions, recorded"})


if __name__ == "__main__":
    main()
