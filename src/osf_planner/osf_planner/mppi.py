"""Model-predictive path integral control over pusher velocities (appendix section 5).

Each plan: draw ``samples`` action sequences around the current mean plan with correlated
Gaussian noise, roll them all out through the dynamics in one batch, weight each by
exp(-gamma * normalised cost), and take the weighted mean as the new plan. After an action is
executed the plan is shifted by one step (the remaining plan warm-starts the next), as the
appendix replans after every action.

Noise: N(0, sigma^2) per action dimension with sigma^2 = 0.04, correlated between consecutive
steps with coefficient beta (the correlated sampler of Nagabandi et al.): an AR(1) process
n_t = beta * n_{t-1} + sqrt(1 - beta^2) * e_t, which keeps the variance at sigma^2 and makes
corr(n_t, n_{t-1}) = beta exactly. Costs are normalised over the samples before the
exponential, so gamma means the same whatever the cost's units (the appendix gives gamma, not the
cost's scale): ours maps the best sample to 0 and the median one to 1, since mapping the worst
to 1 (``cost_scale="range"``) lets a few disastrous samples flatten the weights. The appendix
makes one update per replan; ``iterations`` (ours) makes more, each from the last's mean. The
measured effect of both is in benchmarks/README.md.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import torch


@dataclass(frozen=True)
class MPPIConfig:
    horizon: int = 30              # appendix section 5
    samples: int = 800             # appendix section 5: 800 for 3 objects, 400 for 2 and 4
    gamma: float = 10.0            # appendix section 5
    noise_variance: float = 0.04   # appendix section 5
    beta: float = 0.5              # appendix section 5
    action_limit: float = 0.3      # m/s per axis: the velocities the dynamics were trained on
    action_dims: int = 2
    cost_scale: str = "median"     # what gamma's costs are divided by: "median" (median - min)
                                   # or "range" (max - min); see MPPI.weights
    iterations: int = 2            # MPPI updates per replan, each from the last's mean (ours)
    scene_samples: int = 0         # ours: at most this many samples in the updates a replan
                                   # makes from its scene after one looked ahead; 0 = samples
    ahead_chunk: int = 100         # ours: a look-ahead rolls out this many sequences between
                                   # looks for its scene, which cuts it short

    def __post_init__(self):
        if self.horizon < 1 or self.samples < 2 or self.iterations < 1:
            raise ValueError("MPPI needs horizon >= 1, samples >= 2 and iterations >= 1")
        if not 0.0 <= self.beta < 1.0:
            raise ValueError(f"beta must lie in [0, 1), got {self.beta}")
        if self.noise_variance <= 0 or self.gamma <= 0 or self.action_limit <= 0:
            raise ValueError("noise_variance, gamma and action_limit must be positive")
        if self.scene_samples == 1 or self.scene_samples < 0:
            raise ValueError(f"scene_samples must be 0 (= samples) or at least 2, got "
                             f"{self.scene_samples}")
        if self.ahead_chunk < 2:
            raise ValueError(f"ahead_chunk must be at least 2, got {self.ahead_chunk}")
        if self.cost_scale not in ("range", "median"):
            raise ValueError(f"cost_scale must be 'range' or 'median', got {self.cost_scale!r}")


def samples_for(objects: int) -> int:
    """The appendix's sample count: 800 for 3 objects, 400 for 2 and 4."""
    return 800 if objects == 3 else 400


def correlated_noise(samples: int, horizon: int, dims: int, variance: float, beta: float,
                     generator: torch.Generator) -> torch.Tensor:
    """(samples, horizon, dims) AR(1) noise of variance ``variance``, lag-1 correlation beta."""
    e = torch.randn(samples, horizon, dims, generator=generator) * math.sqrt(variance)
    out = torch.empty_like(e)
    out[:, 0] = e[:, 0]
    keep = math.sqrt(1.0 - beta ** 2)
    for t in range(1, horizon):
        out[:, t] = beta * out[:, t - 1] + keep * e[:, t]
    return out


class MPPI:
    """The planner's state is its mean plan (horizon, dims)."""

    def __init__(self, config: MPPIConfig | None = None, seed: int = 0):
        self.config = config or MPPIConfig()
        self.generator = torch.Generator().manual_seed(seed)
        self.mean = torch.zeros(self.config.horizon, self.config.action_dims)

    def reset(self) -> None:
        self.mean.zero_()

    @torch.no_grad()
    def plan(self, rollout_cost: Callable[[torch.Tensor], torch.Tensor],
             samples: int | None = None, stop: Callable[[], bool] | None = None
             ) -> torch.Tensor:
        """Update and return the mean plan from ``samples`` (default the config's) sequences;
        ``rollout_cost`` maps (S, H, D) actions to (S,). With ``stop``, the sequences are
        rolled out ``ahead_chunk`` at a time and the update is made from those rolled out when
        ``stop()`` turns true (ours: a look-ahead cut short when its scene comes)."""
        c = self.config
        noise = correlated_noise(samples or c.samples, c.horizon, c.action_dims,
                                 c.noise_variance, c.beta, self.generator)
        actions = (self.mean[None] + noise).clamp(-c.action_limit, c.action_limit)
        actions[0] = self.mean.clamp(-c.action_limit, c.action_limit)  # the plan itself
        if stop is None:
            costs = rollout_cost(actions)
        else:
            chunk = c.ahead_chunk
            parts = [rollout_cost(actions[:chunk])]
            while len(parts) * chunk < len(actions) and not stop():
                parts.append(rollout_cost(actions[len(parts) * chunk:(len(parts) + 1) * chunk]))
            costs = torch.cat(parts)
            actions = actions[:len(costs)]
        finite = torch.isfinite(costs)
        if not finite.any():
            raise FloatingPointError("every MPPI rollout's cost is NaN or infinite")
        costs = torch.where(finite, costs, costs[finite].max())
        weights = self.weights(costs)
        self.mean = (weights[:, None, None] * actions).sum(0)
        self.last_costs = costs
        return self.mean.clone()

    def weights(self, costs: torch.Tensor) -> torch.Tensor:
        """softmax(-gamma * (cost - min) / scale). With scale the range, a few disastrous
        samples stretch it and the hundreds of middling ones outweigh the good few: the mean
        plan barely moves. Scaled by median - min, the better half of the samples spans
        [0, 1] whatever the worst do."""
        low = costs.min()
        top = costs.max() if self.config.cost_scale == "range" else costs.median()
        return torch.softmax(-self.config.gamma * (costs - low) / (top - low).clamp(min=1e-12), 0)

    def shift(self) -> None:
        """Drop the executed first action; the remaining plan warm-starts the next."""
        self.mean = torch.cat([self.mean[1:], torch.zeros(1, self.config.action_dims)])
