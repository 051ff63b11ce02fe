"""Learning from the simulator's ground truth (sim.camera.SimCamera.truth, what `vfish synth` writes):
a constant tail beat with turns in, the frequency, the held-out R^2 of the model that matches the wave
and the travelling index out; and the virtual fish of that motion, scored by the same code as its
source (issue 21's targets)."""

import dataclasses

import numpy as np
import pytest

from animator import fit
from animator.animate import animate
from animator.config import AnimatorConfig
from animator.models import BODY_X
from animator.score import compare, score_poses, within_targets
from rig.motion import MotionFile
from tests.animator.helpers import table_from_poses

camera = pytest.importorskip("sim.camera")
from sim.config import SimConfig  # noqa: E402


def truth_table(wave, freq, fps=100.0, seconds=8.0, seed=2, r=1.0, swimming=True):
    sim = SimConfig(wave=wave, freq_hz=freq, travelling_r=r)
    if swimming:  # turns, no pauses and no rest: a constant tail beat
        sim = dataclasses.replace(sim, pause_rate_hz=0.0, rest_at_s=-1.0)
    cam = camera.SimCamera(width=640, height=512, fps=fps, seed=seed, sim=sim)
    rows = [(i, i / fps, cam.truth(i)) for i in range(int(seconds * fps))]
    return cam, table_from_poses(rows, n_bones=cam.fish.n_bones, sidecar=cam.sidecar())


@pytest.mark.parametrize("wave, freq", [("travelling", 3.5), ("standing", 3.5), ("travelling", 8.0), ("standing", 8.0)])
def test_constant_beat_with_turns(wave, freq):
    cam, table = truth_table(wave, freq)
    res = fit.learn(table, AnimatorConfig())
    assert res, res.reason
    m, q = res.motion, res.motion["fit"]
    assert abs(m["freq_hz"] - freq) / freq < 0.01
    assert q["turning_share"] > 0.2  # the turns are learned from, not left out
    assert q["beats"] >= 0.8 * 8.0 * freq
    assert q[f"r2_{wave}"] >= 0.9
    assert m["model"] == wave or wave == "standing"  # a standing wave is a travelling one with TI 0
    assert abs(q["travelling_index"] - cam.travelling_index) < 0.1
    grid = np.array([cam.wave.lateral(BODY_X, i / 256 / freq) for i in range(256)])
    assert np.abs(MotionFile(m).envelope() - np.abs(grid).max(axis=0)).max() < 0.02
    # the stride: the sim swims at about 1.5 body lengths/s whatever its beat
    assert 0.7 < m["parameters"]["stride_bl"] * freq < 1.6


@pytest.mark.parametrize("wave, freq", [("travelling", 3.5), ("standing", 8.0)])
def test_the_virtual_fish_swims_as_its_source(wave, freq):
    cam, table = truth_table(wave, freq)
    cfg = AnimatorConfig()
    res = fit.learn(table, cfg)
    assert res, res.reason
    rows = animate(MotionFile(res.motion), cfg, cam.fish, seconds=8.0, fps=100.0, seed=3)
    virtual = table_from_poses(rows, n_bones=cam.fish.n_bones)
    diff = compare(score_poses(table, cfg), score_poses(virtual, cfg))
    assert all(within_targets(diff).values()), diff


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
    assert res, res.reason
    m = res.motion
    assert abs(m["freq_hz"] - 4.0) / 4.0 < 0.01
    assert m["model"] == "travelling" and m["fit"]["r2_travelling"] > 0.8
    assert abs(m["fit"]["travelling_index"] - cam.travelling_index) < 0.15
