"""The webcam model the bridge puts between its renders and the perception graph."""

import numpy as np
import pytest

from osf_sim_bridge.webcam import Webcam, WebcamConfig

GREY = np.full((60, 80, 3), 120, dtype=np.uint8)


def test_off_by_default_the_render_passes_unchanged():
    cam = Webcam("cam0", WebcamConfig())
    assert not cam.config.active
    rgb, delay = cam.capture(GREY, 0.0)
    assert rgb is GREY and delay == 0.0


def test_noise_has_its_spread_is_seeded_and_differs_between_cameras():
    config = WebcamConfig(noise_std=3.0, seed=4)
    a = Webcam("cam0", config).capture(GREY, 0.0)[0]
    assert a.dtype == np.uint8 and a.shape == GREY.shape
    assert np.std(a.astype(float) - GREY) == pytest.approx(3.0, rel=0.1)
    np.testing.assert_array_equal(a, Webcam("cam0", config).capture(GREY, 0.0)[0])
    assert not np.array_equal(a, Webcam("cam1", config).capture(GREY, 0.0)[0])
    assert not np.array_equal(a, Webcam("cam0", WebcamConfig(noise_std=3.0, seed=5))
                              .capture(GREY, 0.0)[0])


def test_exposure_and_white_balance_drift_slowly_about_their_spread():
    cam = Webcam("cam0", WebcamConfig(exposure_drift=0.05, white_balance_drift=0.02,
                                      drift_time=20.0))
    means = np.array([cam.capture(GREY, 0.2 * k)[0].reshape(-1, 3).mean(0)
                      for k in range(3000)]) / 120.0
    brightness = np.log(means.mean(1))
    # The exposure's spread over 10 minutes, about its 5 %; frame to frame it barely moves.
    assert 0.025 < brightness.std() < 0.08
    assert np.diff(brightness).std() < 0.25 * brightness.std()
    # Each channel wanders on its own.
    balance = np.log(means / means.mean(1, keepdims=True))
    assert np.all(balance.std(0) > 0.005)
    assert abs(np.corrcoef(balance[:, 0], balance[:, 2])[0, 1]) < 0.9


def test_frames_are_dropped_at_their_rate_and_come_late_by_the_latency():
    cam = Webcam("cam2", WebcamConfig(drop_rate=0.2, latency=0.12, latency_jitter=0.03,
                                      seed=1))
    shots = [cam.capture(GREY, 0.1 * k) for k in range(2000)]
    dropped = np.mean([rgb is None for rgb, _ in shots])
    assert dropped == pytest.approx(0.2, abs=0.03)
    delays = np.array([d for _, d in shots])
    assert delays.min() >= 0.12
    assert delays.mean() == pytest.approx(0.12 + 0.03 * np.sqrt(2 / np.pi), abs=0.003)


@pytest.mark.parametrize("field, value", [("noise_std", -1.0), ("drop_rate", 1.0),
                                          ("latency", float("nan")), ("drift_time", 0.0)])
def test_bad_settings_are_named(field, value):
    with pytest.raises(ValueError, match=field):
        WebcamConfig(**{field: value})
