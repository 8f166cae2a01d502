"""Training the dynamics (appendix section 4): 3-step autoregressive rollouts, the loss the sum of
the per-step state MSE (or, ours, ``loss="distance"``: of each object's errors as distances, the
form of the rollout error), Adam 3e-4, batch 32; validation each epoch and the best epoch kept.
The full preset anneals the rate to 0 over its epochs (ours, ``decay``; "none" is the
appendix's constant rate).

State errors are measured in the units of one action's typical motion (the training data's
standard deviation of planar displacement for positions, of yaw change for rotations), so
positions and orientations weigh alike. Each training window is turned by a random yaw about the
table's axis (ours, ``turn_scenes``), optionally its boxes grown at random, as the estimator's
occupancy boxes are larger than the catalogue's (ours, ``box_growth``; off: no gain measured),
and windows in which the pusher reaches no object are left out (ours, ``reaching``: they carry
no gradient). The full preset's pushes are half aimed at objects (ours, ``pushes``; the
``random_walk`` preset keeps the appendix's uniform random pushes). Resumable: a checkpoint
after every epoch. Console script: ``train_dynamics --preset quick|full|random_walk``.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from osf_common.atomic import atomic_write
from osf_planner.propnet.dataset import Windows, load_trajectories, normalisation, split
from osf_planner.propnet.model import FILE_VERSION, DynamicsConfig, PropNetDynamics, model_path
from osf_planner.propnet.rotations import rotation_between
from osf_sim_bridge.scenes import PushRecipe, SceneConfig
from osf_sim_bridge.world import WorldConfig

DECAYS = ("none", "cosine")
LOSSES = ("mse", "distance")
DISTANCE_EPS = 1e-4     # (typical motions)^2 under each root: a finite gradient at zero error


@dataclass(frozen=True)
class TrainPreset:
    name: str
    trajectories: int           # generated push trajectories
    steps: int                  # actions per trajectory (appendix: 50)
    epochs: int
    rollout: int = 3            # appendix section 4
    batch: int = 32             # appendix section 4
    learning_rate: float = 3e-4  # appendix section 4
    decay: str = "none"         # appendix: a constant rate; ours in full: "cosine" anneals
                                # it to 0 over the epochs
    validation: float = 0.1
    loss: str = "mse"           # appendix: the state MSE; "distance" (ours): each object's
                                # position and rotation errors as distances, the metric's form
    turn_scenes: bool = True    # ours: each training window turned by a random yaw
    box_growth: float = 0.0     # ours, off: each box side grown by U(0, this) m at training,
                                # as occupancy boxes are (0.015 gave no gain, benchmarks/README)
    model: DynamicsConfig = field(default_factory=DynamicsConfig)
    scene: SceneConfig = field(default_factory=SceneConfig)     # the appendix's by default
    world: WorldConfig = field(default_factory=WorldConfig)
    pushes: PushRecipe = field(default_factory=PushRecipe)      # the appendix's by default

    def __post_init__(self):
        if self.decay not in DECAYS:
            raise ValueError(f"decay must be one of {DECAYS}, not {self.decay!r}")
        if self.loss not in LOSSES:
            raise ValueError(f"loss must be one of {LOSSES}, not {self.loss!r}")


# quick: for tests and a first demo. The appendix's random walk touches an object in ~3% of
# actions, too few in a small set, so its short trajectories start the pusher among the objects
# (and settle for 1 s instead of 1000 steps). random_walk follows the appendix's recipe, which
# leaves the number of trajectories open: 3000, since fewer left the model data-bound; it
# trains 40 epochs with the rate annealed (cosine), since at a constant rate the model was still
# improving at epoch 30 (validation 0.60 -> 0.54 mm, benchmarks/README.md). full (ours) aims
# half of the actions at an object, which triples the object-windows that move (6 % -> 18 %),
# since the rollout error lies at contact; 2000 trajectories keep its training time that of
# random_walk's 3000. An invariant network (DynamicsConfig.invariant) trained on the same data
# learnt faster but overfitted, ending at the same test-split rollout (0.325 against 0.323 of no
# motion; benchmarks/README.md, twenty-fifth session): off until more data pays for it. full
# trains on distances (``loss``), not the appendix's MSE, which made the network hedge at the
# edge of contact (benchmarks/README.md, twenty-sixth session).
PRESETS = {
    "quick": TrainPreset("quick", trajectories=300, steps=10, epochs=30,
                         scene=SceneConfig(pusher_range=0.12),
                         world=WorldConfig(settle_steps=240)),
    "random_walk": TrainPreset("random_walk", trajectories=3000, steps=50, epochs=40,
                               decay="cosine"),
    "full": TrainPreset("full", trajectories=2000, steps=50, epochs=40, decay="cosine",
                        loss="distance", pushes=PushRecipe("aimed")),
}


def data_dir(cache: Path, preset: TrainPreset, seed: int) -> Path:
    name = f"{preset.name}_{preset.trajectories}x{preset.steps}{preset.pushes.tag}_seed{seed}"
    return Path(cache) / "push_data" / name


def state_error(model: PropNetDynamics, pred: torch.Tensor, true: torch.Tensor) -> torch.Tensor:
    """Per-element squared state error, in units of one action's typical motion."""
    pos_scale = model.motion_std[:2].mean()
    rot_scale = model.motion_std[5]
    pos = (pred[..., :3] - true[..., :3]) / pos_scale
    rot = rotation_between(pred[..., 3:], true[..., 3:]) / rot_scale
    return torch.cat([pos, rot], -1) ** 2


@torch.no_grad()
def reaching(model: PropNetDynamics, w: Windows) -> torch.Tensor:
    """(W,) bool: windows in which the pusher reaches some object at one of the true states.

    The others cost the same whatever the weights (an unreached object is left where it is),
    so training on them only dilutes the batches: on the appendix's random walk more than half
    of all windows."""
    keep = torch.zeros(len(w), dtype=torch.bool)
    for k in range(w.actions.shape[1]):
        _, adj = model.graph(w.poses[:, k], w.pusher[:, k], w.actions[:, k], w.bbox_min,
                             w.bbox_max)
        keep |= model.reached(adj).any(1)
    return keep


def step_loss(model: PropNetDynamics, pred: torch.Tensor, true: torch.Tensor,
              loss: str = "mse") -> torch.Tensor:
    """One step's loss: the mean squared state error (the appendix's), or the mean over
    objects of their position and rotation errors as distances. Squares make the network hedge
    between a graze and a miss, giving objects that stay put some motion; a distance is least
    for the likelier outcome, as the rollout error (a mean distance) is."""
    err = state_error(model, pred, true)
    if loss == "mse":
        return err.mean()
    return (torch.sqrt(err[..., :3].sum(-1) + DISTANCE_EPS)
            + torch.sqrt(err[..., 3:].sum(-1) + DISTANCE_EPS)).mean()


def rollout_loss(model: PropNetDynamics, w: Windows, poses: torch.Tensor | None = None,
                 loss: str = "mse") -> torch.Tensor:
    """Sum over the rollout's steps of ``step_loss``; ``poses`` the rollout's, when made."""
    if poses is None:
        poses, _ = model.rollout(w.poses[:, 0], w.pusher[:, 0], w.actions, w.bbox_min,
                                 w.bbox_max)
    return sum(step_loss(model, poses[:, k], w.poses[:, k + 1], loss)
               for k in range(w.actions.shape[1]))


def _rollouts(model: PropNetDynamics, w: Windows, batch: int):
    """Each batch of windows with its rolled-out poses (the caller turns gradients off)."""
    model.eval()
    for s in range(0, len(w), batch):
        part = w.subset(slice(s, s + batch))
        yield part, model.rollout(part.poses[:, 0], part.pusher[:, 0], part.actions,
                                  part.bbox_min, part.bbox_max)[0]


def _final_errors(part: Windows, poses: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    final = part.poses[:, -1, :, :3]
    return (torch.linalg.norm(poses[:, -1, :, :3] - final, dim=-1),
            torch.linalg.norm(part.poses[:, 0, :, :3] - final, dim=-1))


@torch.no_grad()
def final_errors(model: PropNetDynamics, w: Windows, batch: int = 4096
                 ) -> tuple[torch.Tensor, torch.Tensor]:
    """(W, N) each object's position error after the rollout (m), and that of predicting no
    motion: the per-object figures behind the mean, to see where the error lies."""
    err, still = zip(*(_final_errors(part, poses) for part, poses in _rollouts(model, w, batch)),
                     strict=True)
    return torch.cat(err), torch.cat(still)


@torch.no_grad()
def evaluate(model: PropNetDynamics, w: Windows, batch: int = 4096, loss: str = "mse") -> dict:
    """Validation loss and the mean position error after the rollout (mm), beside not moving;
    one rollout per batch serves both."""
    total, err, still = 0.0, [], []
    for part, poses in _rollouts(model, w, batch):
        total += float(rollout_loss(model, part, poses, loss)) * len(part)
        e, s = _final_errors(part, poses)
        err.append(e)
        still.append(s)
    return {"loss": total / len(w), "rollout_pos_err_mm": 1000 * float(torch.cat(err).mean()),
            "no_motion_pos_err_mm": 1000 * float(torch.cat(still).mean())}


def learning_rate(preset: TrainPreset, epoch: int) -> float:
    """The rate of one epoch (0-based), a function of the epoch alone so a resumed run goes on
    as it would have."""
    if preset.decay == "cosine":
        return preset.learning_rate * 0.5 * (1 + np.cos(np.pi * epoch / preset.epochs))
    return preset.learning_rate


def augmented(preset: TrainPreset, batch: Windows, rng: np.random.Generator) -> Windows:
    """A training batch turned and its boxes grown at random, as the preset asks."""
    if preset.turn_scenes:
        batch = batch.turned(torch.as_tensor(rng.uniform(0, 2 * np.pi, len(batch))))
    if preset.box_growth > 0:
        shape = tuple(batch.bbox_min.shape)
        batch = batch.grown(*(torch.as_tensor(rng.uniform(0, preset.box_growth, shape),
                                              dtype=batch.bbox_min.dtype) for _ in range(2)))
    return batch


def fit(preset: TrainPreset, data: Path, out: Path, seed: int = 0,
        progress: bool = True) -> tuple[PropNetDynamics, dict]:
    """Train on the trajectories in ``data``; the best epoch is saved at ``out``."""
    t0 = time.perf_counter()
    train_traj, val_traj = split(load_trajectories(data), preset.validation, seed)
    torch.manual_seed(seed)
    model = PropNetDynamics(preset.model)
    model.set_normalisation(*normalisation(train_traj, preset.model.pusher_radius,
                                           preset.model.pusher_height, preset.model.invariant))
    every, val = train_traj.windows(preset.rollout), val_traj.windows(preset.rollout)
    train = every.subset(torch.nonzero(reaching(model, every)).squeeze(1))
    optimiser = torch.optim.Adam(model.parameters(), lr=preset.learning_rate)
    out.parent.mkdir(parents=True, exist_ok=True)
    checkpoint = out.with_suffix(".checkpoint.pt")
    history, best, start = [], None, 0
    if checkpoint.is_file():
        state = torch.load(checkpoint, map_location="cpu", weights_only=False)
        if (state.get("preset") == asdict(preset) and state.get("data") == str(data)
                and state.get("version") == FILE_VERSION):
            model.load_state_dict(state["model"])
            optimiser.load_state_dict(state["optimiser"])
            history, best, start = state["history"], state["best"], state["epoch"]
            torch.set_rng_state(state["rng"])
    rng = np.random.default_rng(seed + start)
    bar = tqdm(total=preset.epochs, initial=start, desc="dynamics epochs", unit="epoch",
               disable=not progress)
    for epoch in range(start, preset.epochs):
        model.train()
        for group in optimiser.param_groups:
            group["lr"] = learning_rate(preset, epoch)
        order = torch.as_tensor(rng.permutation(len(train)))
        total = 0.0
        for s in tqdm(range(0, len(order), preset.batch), desc=f"epoch {epoch + 1}",
                      unit="batch", leave=False, disable=not progress):
            batch = augmented(preset, train.subset(order[s:s + preset.batch]), rng)
            loss = rollout_loss(model, batch, loss=preset.loss)
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            total += float(loss.detach()) * min(preset.batch, len(order) - s)
        scores = evaluate(model, val, loss=preset.loss)
        scores.update(epoch=epoch + 1, train_loss=total / len(order))
        history.append(scores)
        if best is None or scores["loss"] < best["loss"]:
            best = {**scores, "state": {k: v.clone() for k, v in model.state_dict().items()}}
        state = {"model": model.state_dict(), "optimiser": optimiser.state_dict(),
                 "history": history, "best": best, "epoch": epoch + 1,
                 "preset": asdict(preset), "data": str(data), "version": FILE_VERSION,
                 "rng": torch.get_rng_state()}
        atomic_write(checkpoint, lambda f, state=state: torch.save(state, f))
        bar.set_postfix(val_mm=f"{scores['rollout_pos_err_mm']:.2f}")
        bar.update(1)
    bar.close()
    model.load_state_dict(best["state"])
    model.eval()
    report = {k: v for k, v in best.items() if k != "state"}
    report.update(preset=preset.name, seed=seed, train_windows=len(train),
                  train_windows_all=len(every),
                  validation_windows=len(val), train_trajectories=len(train_traj),
                  validation_trajectories=len(val_traj), history=history,
                  seconds=time.perf_counter() - t0)
    model.save(out, report)
    return model, report


def push_data_config(preset: TrainPreset, seed: int, trajectories: int | None = None):
    """The preset's push data recipe (``trajectories`` for another count of the same)."""
    from osf_sim_bridge.datagen import PushDataConfig

    return PushDataConfig(trajectories or preset.trajectories, preset.steps, seed=seed,
                          world=preset.world, scene=preset.scene, pushes=preset.pushes)


def train_dynamics(preset: TrainPreset, cache: Path, seed: int = 0, progress: bool = True
                   ) -> tuple[PropNetDynamics, dict]:
    """Generate the push data if missing, then fit and save the model."""
    from osf_sim_bridge.datagen import generate_push_data

    data = data_dir(cache, preset, seed)
    generate_push_data(data, push_data_config(preset, seed), progress=progress)
    return fit(preset, data, model_path(cache, preset.name), seed, progress)


def main(argv=None) -> int:
    from osf_common.cache import default_cache_dir
    from osf_common.shards import DatasetError

    p = argparse.ArgumentParser(description="Train the PropNet dynamics on random pushes "
                                "(generated if missing); resumable.")
    p.add_argument("--preset", default="full", choices=sorted(PRESETS))
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--cache", type=Path, default=None, help="default: $OSF_PUSH_CACHE")
    args = p.parse_args(argv)
    try:
        _, report = train_dynamics(PRESETS[args.preset], args.cache or default_cache_dir(),
                                   args.seed)
    except (DatasetError, ValueError) as err:
        print(f"train_dynamics: {err}", file=sys.stderr)
        return 2
    print(f"train_dynamics: 3-step rollout error {report['rollout_pos_err_mm']:.2f} mm "
          f"(no motion: {report['no_motion_pos_err_mm']:.2f} mm) in {report['seconds']:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
