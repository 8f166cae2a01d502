"""The light, by CMA-ES over KiloOSF renders at known object poses (appendix sections 3.2, 7).

Two parameterisations:
- ``sim``: the light position in [-1, 1] x [-1, 1] x [0, 1], used as a direction (a distant
  light, as the simulator's); 3 iterations x 50, sigma 0.8.
- ``real``: 7 numbers, position and look-at scaled by 10 and intensity by 3/20 so their spreads
  match, bounds [-20, 20]^2 x [0, 40] x [-20, 20]^3 x [0, 20], start [0, 0, 20, 0, 0, 0, 15];
  a spotlight at the position aimed at the look-at point; 50 iterations x 15, sigma 7.5. The
  scaled intensity 15 means "as in training" here (1.0).
Both minimise the appearance MSE of renders over the observed object pixels.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np
from cmaes import CMA

from osf_perception.estimation.pose import ObservedViews, render_error
from osf_perception.kiloosf.renderer import RenderLight, RenderSettings, trace_views

MODELS = ("sim", "real")
SIM_BOUNDS = np.array([[-1.0, 1.0], [-1.0, 1.0], [0.0, 1.0]])                 # appendix 3.2
REAL_BOUNDS = np.array([[-20, 20], [-20, 20], [0, 40], [-20, 20], [-20, 20], [-20, 20],
                        [0, 20]], dtype=np.float64)                             # appendix 7
REAL_START = np.array([0, 0, 20, 0, 0, 0, 15], dtype=np.float64)               # appendix 7
POSITION_SCALE, INTENSITY_SCALE = 10.0, 3.0 / 20.0


@dataclass(frozen=True)
class LightSearch:
    model: str
    sigma: float
    population: int
    iterations: int

    def __post_init__(self):
        if self.model not in MODELS:
            raise ValueError(f"light model must be one of {MODELS}, got {self.model!r}")


SIM_LIGHT = LightSearch("sim", sigma=0.8, population=50, iterations=3)     # appendix 3.2
REAL_LIGHT = LightSearch("real", sigma=7.5, population=15, iterations=50)  # appendix 7
# Each model with its own search: a real rig's spotlight needs the real settings, not the
# simulated light's sigma 0.8 over 3 iterations.
LIGHT_SEARCHES = {"sim": SIM_LIGHT, "real": REAL_LIGHT}


@dataclass
class LightFit:
    light: RenderLight
    loss: float
    seconds: float
    history: list[float]


def params_to_light(x: np.ndarray, model: str) -> RenderLight:
    x = np.asarray(x, dtype=np.float64)
    if model == "sim":
        d = x if np.linalg.norm(x) > 1e-9 else np.array([0.0, 0.0, 1.0])
        return RenderLight(direction=tuple(float(v) for v in d))
    position, look_at = x[:3] / POSITION_SCALE, x[3:6] / POSITION_SCALE
    # The appendix's scaled intensity 15 (its start) stands for the training light's 1.0.
    intensity = float(x[6] / INTENSITY_SCALE / (REAL_START[6] / INTENSITY_SCALE))
    return RenderLight(direction=tuple(float(v) for v in position - look_at),
                       position=tuple(float(v) for v in position),
                       look_at=tuple(float(v) for v in look_at), intensity=intensity)


def estimate_light(models, poses: np.ndarray, obs: ObservedViews, search: LightSearch,
                   seed: int = 0, settings: RenderSettings | None = None) -> LightFit:
    """CMA-ES over the light with the objects held at ``poses`` (N, 7)."""
    if obs.rgb is None:
        raise ValueError("light estimation needs observed images")
    t0 = time.perf_counter()
    box = SIM_BOUNDS if search.model == "sim" else REAL_BOUNDS
    mean = box.mean(axis=1) if search.model == "sim" else REAL_START.copy()
    opt = CMA(mean=mean, sigma=search.sigma, bounds=box, seed=seed,
              population_size=search.population)
    settings = settings or RenderSettings()
    # The poses are held: the rays are traced once and shaded under each candidate light.
    trace = trace_views(models, np.asarray(poses, dtype=np.float64)[None], obs.cameras,
                        settings)
    objects_only = replace(obs, background=None)   # the MSE over the object pixels only
    best_x, best_loss, history = mean, np.inf, []
    for _ in range(search.iterations):
        xs = [opt.ask() for _ in range(opt.population_size)]
        losses = [float(render_error(trace.shade(params_to_light(x, search.model)),
                                     objects_only, settings)[0]) for x in xs]
        opt.tell(list(zip(xs, losses, strict=True)))
        i = int(np.argmin(losses))
        if losses[i] < best_loss:
            best_x, best_loss = xs[i], losses[i]
        history.append(best_loss)
    return LightFit(params_to_light(best_x, search.model), best_loss,
                    time.perf_counter() - t0, history)
