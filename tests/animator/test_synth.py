"""Learning from the simulator's ground truth (sim.camera.SimCamera.truth): known parameters in,
frequency, envelope and travelling index out."""

import numpy as np
import pytest

from animator import fit
from animator.config import AnimatorConfig
from rig.motion import MotionFile
from tests.animator.helpers import table_from_poses

camera = pytest.importorskip("sim.camera")
from sim.config import SimConfig  # noqa: E402


def learn_from_truth(wave, r, freq, fps, seconds=12.0, seed=2):
    cam = camera.SimCamera(width=1280, height=1024, fps=fps, seed=seed, sim=SimConfig(wave=wave, freq_hz=freq, travelling_r=r))
    rows = [(i, i / fps, cam.truth(i)) for i in range(int(seconds * fps))]
    return cam, fit.learn(table_from_poses(rows, n_bones=cam.fish.n_bones, sidecar=cam.sidecar()), AnimatorConfig())


def check(cam, res):
    assert res, res.reason
    m = res.motion
    f = cam.wave.freq_hz
    assert abs(m["freq_hz"] - f) / f < 0.02
    grid = np.array([cam.wave.lateral(fit.X, i / 256 / f) for i in range(256)])
    assert np.abs(MotionFile(m).envelope() - np.abs(grid).max(axis=0)).max() < 0.05
    return m


@pytest.mark.parametrize("wave, r, freq", [("travelling", 1.0, 4.0), ("standing", 1.0, 3.0)])
def test_sim_truth(wave, r, freq):
    cam, res = learn_from_truth(wave, r, freq, 100.0)
    m = check(cam, res)
    fitq = m["fit"]
    if wave == "travelling":
        assert m["model"] == "travelling" and fitq["r2_travelling"] > fitq["r2_standing"]
        assert abs(fitq["travelling_index_travelling"] - cam.travelling_index) < 0.1
    else:
        assert fitq["travelling_index"] < 0.1


@pytest.mark.slow
def test_sim_truth_partly_travelling_fast_beat():
    cam, res = learn_from_truth("travelling", 0.5, 6.0, 200.0)
    m = check(cam, res)
    assert m["model"] == "travelling"
    assert abs(m["fit"]["travelling_index_travelling"] - cam.travelling_index) < 0.1


@pytest.mark.slow
def test_sim_tracked_in_memory():
    """sim camera -> tracker (in memory, no video codec) -> learn: the whole chain on rendered pixels."""
    pipeline = pytest.importorskip("tracker.pipeline")
    fps, seconds = 100.0, 10.0
    sim = SimConfig(wave="travelling", freq_hz=4.0, rest_at_s=-1.0, pause_rate_hz=0.0)
    cam = camera.SimCamera(width=800, height=640, fps=fps, seed=3, sim=sim)
    tracker = pipeline.Tracker(fish=cam.fish, frame_shape=cam.shape)
    rows = [(i, i / fps, tracker.track(cam.render(i))) for i in range(int(seconds * fps))]
    res = fit.learn(table_from_poses(rows, n_bones=cam.fish.n_bones), AnimatorConfig())
    m = check(cam, res)
    assert m["model"] == "travelling"
    assert abs(m["fit"]["travelling_index_travelling"] - cam.travelling_index) < 0.1
