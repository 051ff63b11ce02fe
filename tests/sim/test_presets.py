"""The sim's presets and the scene features they switch on (bright fish, flow, splash, overlays)."""

import json

import numpy as np
import pytest

from rig.config import FishConfig
from sim import presets, scene
from sim.camera import SimCamera
from sim.config import SimConfig
from sim.synth import main as synth_main
from rig.errors import CommandError

REQUIRED = ["default", "adult", "larva", "bright-fish", "uneven-light", "reflections", "flow", "splash", "resting", "overlay"]


def camera(preset, **kw):
    return SimCamera(320, 256, 200.0, 3, FishConfig(), presets.apply(preset, SimConfig(fish_length_px=60.0, **kw)))


def test_every_required_preset_is_there_and_default_is_the_sim_as_it_is():
    assert set(REQUIRED) <= set(presets.names())
    assert presets.names()[0] == "default"
    assert presets.apply("default", SimConfig()) == SimConfig()
    for name in presets.names():
        assert presets.describe(name)
        presets.apply(name, SimConfig())  # every value is a [sim] key
    with pytest.raises(ValueError, match="unknown preset 'nope'.*default"):
        presets.apply("nope", SimConfig())


def test_presets_change_only_the_look_not_the_truth_of_the_same_path():
    a, b = camera("default"), camera("overlay")
    np.testing.assert_array_equal(a.truth(40).midline, b.truth(40).midline)


def test_a_bright_fish_is_the_negative_of_the_dark_one():
    dark, bright = camera("default"), camera("bright-fish")
    np.testing.assert_array_equal(bright.render(10), 255 - dark.render(10))


def test_the_overlay_changes_every_frame_in_its_corner_and_only_there():
    plain, over = camera("default"), camera("overlay")
    f0, f1 = over.render(5), over.render(6)
    corner = (slice(0, 40), slice(0, 120))
    assert not np.array_equal(f0[corner], f1[corner])  # the counter and the clock tick
    d = over.render(5).astype(int) - plain.render(5).astype(int)
    assert d[corner].min() < -100  # dark text
    rows, cols = np.nonzero(d)
    assert set(zip(rows.tolist(), cols.tolist())) <= {(r, c) for r in range(256) for c in range(320)
                                                     if (r < 40 and c < 120) or (r > 220 and c > 240)}


def test_a_splash_comes_at_its_time_beside_the_fish_and_goes():
    plain = camera("default")
    sp = camera("default", splash_at_s=0.2, splash_s=0.5)
    assert np.array_equal(sp.render(39), plain.render(39))  # before: t = 0.195 s
    during = sp.render(50).astype(int) - plain.render(50).astype(int)
    assert during.max() > 20 and during.min() < -20  # bright and dark blobs
    assert np.array_equal(sp.render(141), plain.render(141))  # after 0.7 s


def test_flow_ripples_drift():
    f = scene.Flow(64, 48, 8.0, 100.0, 20.0, seed=1)
    a = np.full((48, 64), 100, np.uint8)
    b = a.copy()
    f.draw(a, 0.0)
    f.draw(b, 0.5)
    assert 92 <= a.min() < 100 < a.max() <= 108 and not np.array_equal(a, b)


def test_synth_lists_the_presets_and_writes_the_preset_into_the_sidecar(tmp_path, capsys):
    assert synth_main(["--list-presets"]) == 0
    out = capsys.readouterr().out
    assert all(line.split()[0] in presets.names() for line in out.strip().splitlines()) and "overlay" in out
    clip, truth = tmp_path / "c.mkv", tmp_path / "t.csv"
    assert synth_main(["-o", str(clip), "--truth", str(truth), "--preset", "larva", "--seconds", "0.02", "--size", "160x128",
                       "--no-progress"]) == 0
    side = json.loads(truth.with_suffix(".json").read_text())
    assert side["preset"] == "larva" and side["sim"]["body_width"] == 0.09
    assert side["sim"]["fish_length_px"] == pytest.approx(200.0 * 0.125)  # scaled to the frame without --length
    with pytest.raises(CommandError, match="--preset: unknown preset"):
        synth_main(["-o", str(clip), "--truth", str(truth), "--preset", "nope"])
    with pytest.raises(CommandError, match="-o CLIP and --truth CSV are required"):
        synth_main(["--preset", "adult"])
