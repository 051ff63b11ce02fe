"""The latency bench's figures from recorded stimuli: pipeline once per frame; prediction and lag in mm."""

import numpy as np
import pytest

from rig.bench_tap import pipeline_ms, prediction_errors
from sim.camera import SimCamera
from sim.config import SimConfig

MS = 1_000_000


def stim(frame, exposure, received=None, t_show=0, live=None, epoch=0):
    t = {"exposure": exposure}
    if received is not None:
        t["received"] = received
    return {"topic": "stimulus.main", "seq": 0, "epoch": epoch, "frame": frame, "t": t, "t_show": t_show, "live": live}


def test_pipeline_is_counted_once_per_camera_frame_and_epoch():
    stimuli = [stim(1, 0, 3 * MS), stim(1, 0, 3 * MS), stim(2, 5 * MS, 9 * MS), stim(1, 0, 2 * MS, epoch=1),
               stim(3, 10 * MS)]  # no received: not counted
    np.testing.assert_allclose(pipeline_ms(stimuli), [3.0, 4.0, 2.0])


def test_prediction_and_lag_against_the_sim_truth():
    camera = SimCamera(320, 256, fps=100.0, seed=3, sim=SimConfig(burst_speed=6.0, noise_sigma=0.0, distractor=False))
    length_px = camera.sim.fish_length_px
    t0 = 7 * 10**9  # the monotonic time of frame 0's exposure
    stimuli = []
    for frame in range(50, 1000, 19):  # 0.5 to 10 s: swimming, and the long rest at 6 s
        exposure = t0 + frame * 10 * MS
        t_show = exposure + 15 * MS
        seen = camera.truth(frame).head
        truth = camera.truth_at((t_show - t0) / 1e9).head
        # a perfect prediction, and one 2 px off to the right
        live = {"head": seen.tolist(), "predicted": (truth + [2.0 * (frame % 2), 0.0]).tolist()}
        stimuli.append(stim(frame, exposure, t_show=t_show, live=live))
    stimuli.append(stim(-1, t0, t_show=t0, live=None))  # before any fish: not considered
    err = prediction_errors(stimuli, camera, length_mm=40.0)
    mm_per_px = 40.0 / length_px
    assert err["mm_per_px"] == pytest.approx(mm_per_px) and err["considered"] == len(stimuli) - 1
    speeds = np.array([camera.path.state_at((s["t_show"] - t0) / 1e9).speed / length_px for s in stimuli[:-1]])
    fast = speeds > 1.0
    assert 0 < fast.sum() < fast.size and err["prediction_mm"].size == fast.sum()  # only where the fish swims > 1 BL/s
    expected_pred = [2.0 * mm_per_px * (s["frame"] % 2) for s, f in zip(stimuli, fast) if f]
    np.testing.assert_allclose(err["prediction_mm"], expected_pred, atol=1e-9)
    expected_lag = [np.hypot(*(np.asarray(s["live"]["head"]) - camera.truth_at((s["t_show"] - t0) / 1e9).head)) * mm_per_px
                    for s, f in zip(stimuli, fast) if f]
    np.testing.assert_allclose(err["lag_mm"], expected_lag)
    assert np.all(err["lag_mm"] > 0) and np.all(err["speed_bl_s"] > 1.0)
