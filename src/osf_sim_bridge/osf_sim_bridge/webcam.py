"""What a webcam in a real room does to the renders: pixel noise, exposure and white balance that
drift, frames that come late (with jitter) or not at all.

The rendered image is the scene as the model sees it; a real camera adds these, and the
perception graph must hold up to them (issue 46, point 4). Each camera has its own generator,
seeded from the rig's seed and the camera's name, so a run repeats and cameras differ. The
drifts are Ornstein-Uhlenbeck processes on log-gains (they wander about 1 with a stationary
spread and a time constant, as auto exposure and auto white balance hunt), advanced by the
frames' own times. Everything is off at its defaults.
"""

from __future__ import annotations

import math
import zlib
from dataclasses import dataclass, replace

import numpy as np


@dataclass(frozen=True)
class WebcamConfig:
    noise_std: float = 0.0            # 8-bit levels: Gaussian noise per pixel and channel
    exposure_drift: float = 0.0       # stationary spread of the log gain (0.05: about 5 %)
    white_balance_drift: float = 0.0  # the same, each channel on its own
    drift_time: float = 20.0          # s: how long a drift takes to wander and come back
    drop_rate: float = 0.0            # chance that a frame is lost
    latency: float = 0.0              # s from exposure to delivery
    latency_jitter: float = 0.0       # s: spread of that (half-normal, added)
    seed: int = 0

    def __post_init__(self):
        for name in ("noise_std", "exposure_drift", "white_balance_drift", "latency",
                     "latency_jitter"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"webcam {name} must be a finite number >= 0, got {value}")
        if not 0 <= self.drop_rate < 1:
            raise ValueError(f"webcam drop_rate must be in [0, 1), got {self.drop_rate}")
        if not self.drift_time > 0:
            raise ValueError(f"webcam drift_time must be positive, got {self.drift_time}")

    @property
    def active(self) -> bool:
        return any((self.noise_std, self.exposure_drift, self.white_balance_drift,
                    self.drop_rate, self.latency, self.latency_jitter))


class Webcam:
    """One camera's disturbances; ``capture`` each render in time order."""

    def __init__(self, name: str, config: WebcamConfig):
        self.name, self.config = name, config
        self._rng = np.random.default_rng([config.seed, zlib.crc32(name.encode())])
        self._log_gain = np.zeros(4)   # exposure, then red, green, blue
        self._time: float | None = None

    def capture(self, rgb: np.ndarray, t: float) -> tuple[np.ndarray | None, float]:
        """The frame the camera delivers of ``rgb`` (H, W, 3) uint8 exposed at ``t`` s (None:
        dropped), and the delay after ``t`` at which it arrives."""
        cfg, rng = self.config, self._rng
        self._drift(t)
        delay = cfg.latency + abs(rng.normal(0.0, cfg.latency_jitter)) \
            if cfg.latency_jitter else cfg.latency
        if cfg.drop_rate and rng.random() < cfg.drop_rate:
            return None, delay
        if not (cfg.noise_std or cfg.exposure_drift or cfg.white_balance_drift):
            return rgb, delay
        gains = np.exp(self._log_gain[0] + self._log_gain[1:])
        out = rgb.astype(np.float32) * gains.astype(np.float32)
        if cfg.noise_std:
            out += rng.normal(0.0, cfg.noise_std, size=out.shape).astype(np.float32)
        return np.clip(np.rint(out), 0, 255).astype(np.uint8), delay

    def _drift(self, t: float) -> None:
        cfg = self.config
        spread = np.array([cfg.exposure_drift, *([cfg.white_balance_drift] * 3)])
        if self._time is None:   # the first frame: anywhere in the stationary spread
            self._log_gain = self._rng.normal(0.0, 1.0, 4) * spread
        else:
            decay = math.exp(-max(t - self._time, 0.0) / cfg.drift_time)
            self._log_gain = self._log_gain * decay + self._rng.normal(0.0, 1.0, 4) * spread \
                * math.sqrt(1.0 - decay ** 2)
        self._time = t


def still_picture(name: str, config: WebcamConfig, rgb: np.ndarray) -> np.ndarray:
    """One picture taken and kept (a board photo, a latched empty-table capture): through the
    camera's noise and a draw of its drifts, never lost."""
    return Webcam(name, replace(config, drop_rate=0.0)).capture(rgb, 0.0)[0]
