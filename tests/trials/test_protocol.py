"""trials.protocol: protocol.toml, the balanced schedule of sides, a trial's timeline."""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest

from trials.protocol import BEHAVIOURS, ProtocolError, load_protocol, parse_protocol, preference_pair, schedule, timeline

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "binary_choice.toml"

BASE = """
[protocol]
displays = ["left", "right"]
trials = 4
seed = 7
[stimulus.a]
kind = "behaviour"
behaviour = "court"
[stimulus.b]
kind = "static"
[[phase]]
name = "acclimation"
seconds = 10
[[phase]]
name = "one"
seconds = 20
show = { left = "a", right = "b" }
[[phase]]
name = "two"
seconds = 20
swap = true
"""


def parse(text=BASE):
    return parse_protocol(tomllib.loads(text), "p.toml")


def test_the_example_parses_and_names_its_pair():
    p = load_protocol(EXAMPLE)
    assert p.displays == ["left", "right"] and p.trials == 8
    assert preference_pair(p) == ("courting", "still")
    assert [ph.name for ph in p.phases] == ["acclimation", "choice 1", "choice 2"]


def test_the_animators_behaviours_are_the_protocols():
    from animator.config import BEHAVIOURS as ANIMATOR

    assert tuple(ANIMATOR) == BEHAVIOURS


def test_schedule_is_balanced_and_seeded():
    p = parse()
    rows = schedule(p)
    assert [r["trial"] for r in rows] == [1, 2, 3, 4]
    assert sum(r["mirrored"] for r in rows) == 2
    assert rows == schedule(parse())
    other = parse(BASE.replace("seed = 7", "seed = 8").replace("trials = 4", "trials = 40"))
    assert sum(r["mirrored"] for r in schedule(other)) == 20


def test_timeline_scales_swaps_and_mirrors():
    p = parse()
    rows = schedule(p)
    plain = next(r["trial"] for r in rows if not r["mirrored"])
    mirrored = next(r["trial"] for r in rows if r["mirrored"])
    t = timeline(p, plain, seconds=25.0)
    assert [(ph.t0, ph.t1) for ph in t] == [(0.0, 5.0), (5.0, 15.0), (15.0, 25.0)]
    assert [ph.show for ph in t] == [{"left": "blank", "right": "blank"}, {"left": "a", "right": "b"}, {"left": "b", "right": "a"}]
    m = timeline(p, mirrored)
    assert [(ph.t0, ph.t1) for ph in m] == [(0.0, 10.0), (10.0, 30.0), (30.0, 50.0)]
    assert [ph.show for ph in m][1:] == [{"left": "b", "right": "a"}, {"left": "a", "right": "b"}]


def test_repetitions_repeat_the_phases_after_acclimation():
    p = parse(BASE.replace("seed = 7", "seed = 7\nrepetitions = 2"))
    t = timeline(p, 1)
    assert [ph.name for ph in t] == ["acclimation", "one #1", "two #1", "one #2", "two #2"]
    assert t[-1].t1 == 90.0


def test_metadata_per_trial_over_the_defaults():
    p = parse(BASE + '\n[metadata]\nfish_id = ""\nspecies = "molly"\n[[trial]]\nfish_id = "F7"\n')
    rows = schedule(p)
    assert rows[0]["fish_id"] == "F7" and rows[0]["species"] == "molly" and rows[1]["fish_id"] == ""


def test_zones_rect_and_polygon():
    p = parse(BASE + '\n[[zone]]\nname = "l"\ndisplay = "left"\nrect = [0, 0, 40, 100]\n[[zone]]\nname = "m"\npolygon = [[50, 0], [90, 0], [70, 50]]\n')
    assert p.zones[0].points == ((0.0, 0.0), (40.0, 0.0), (40.0, 100.0), (0.0, 100.0)) and p.zones[0].display == "left"
    assert p.zones[1].display == "" and len(p.zones[1].points) == 3


@pytest.mark.parametrize("edit, message", [
    (lambda t: t.replace("trials = 4", "trial = 4"), r"p.toml: \[protocol\] trial: unknown key"),
    (lambda t: t.replace('kind = "static"', 'kind = "video"'), r"\[stimulus.b\] kind: expected one of behaviour, playback, static, blank"),
    (lambda t: t.replace('behaviour = "court"', 'behaviour = "dance"'), r"\[stimulus.a\] behaviour: expected one of cruise"),
    (lambda t: t.replace('right = "b"', 'right = "c"'), r"\[\[phase\]\] 2 show.right: no stimulus 'c'"),
    (lambda t: t.replace('left = "a"', 'top = "a"'), r"\[\[phase\]\] 2 show: no display 'top'"),
    (lambda t: t.replace("seconds = 10", "seconds = -1"), r"\[\[phase\]\] 1 seconds: expected a positive number"),
    (lambda t: t.replace('name = "acclimation"\nseconds = 10', 'name = "acclimation"\nseconds = 10\nswap = true'),
     r"\[\[phase\]\] 1 swap: the first phase has no previous phase"),
    (lambda t: t.replace('kind = "static"', 'kind = "playback"'), r"\[stimulus.b\] session: a playback needs"),
    (lambda t: t + '\n[[zone]]\nname = "z"\nrect = [10, 0, 5, 5]\n', r"\[\[zone\]\] 1 rect: expected \[x0, y0, x1, y1\]"),
    (lambda t: t + '\n[[zone]]\nname = "z"\n', r"\[\[zone\]\] 1: give rect"),
    (lambda t: t.replace('name = "one"', 'name = "acclimation"'), r"every phase needs a name of its own"),
])
def test_bad_protocols_name_the_key(edit, message):
    with pytest.raises(ProtocolError, match=message):
        parse(edit(BASE))


def test_trial_out_of_the_schedule():
    with pytest.raises(ProtocolError, match=r"no trial 5: the schedule has trials 1 to 4"):
        timeline(parse(), 5)


def test_missing_file():
    with pytest.raises(ProtocolError, match="nope.toml: no such protocol file"):
        load_protocol("nope.toml")


LOOKS = """
[look.orange]
tint = [1.0, 0.7, 0.45]
length_mm = 45
[look.photo]
texture = "male.png"
snout_side = "right"
"""


def test_a_stimulus_names_a_look_of_the_protocol(tmp_path):
    (tmp_path / "male.png").write_bytes(b"")  # only its existence is checked here; the display reads it
    text = LOOKS + BASE.replace('kind = "behaviour"', 'kind = "behaviour"\nlook = "orange"').replace('kind = "static"', 'kind = "static"\nlook = "photo"')
    path = tmp_path / "p.toml"
    path.write_text(text)
    p = load_protocol(path)
    assert p.looks["orange"].spec() == {"texture": "", "snout_side": "left", "tint": [1.0, 0.7, 0.45], "length_mm": 45.0}
    assert p.looks["photo"].spec() == {"texture": str(tmp_path / "male.png"), "snout_side": "right", "tint": [1.0, 1.0, 1.0],
                                       "length_mm": 0.0}  # the texture from the protocol's folder
    assert p.stimuli["a"].look == "orange" and "look" not in p.stimuli["a"].command()  # the look goes to the display
    assert p.look_command("a") == {"look": "orange", "looks": p.look_specs()}
    assert p.look_command("blank") is None
    assert load_protocol(EXAMPLE).look_command("still")["look"] == "plain"


def test_a_stimulus_without_a_look_shows_the_displays_own():
    p = parse(LOOKS.replace('texture = "male.png"\n', "") + BASE)
    assert p.look_command("b") == {"look": "", "looks": p.look_specs()}
    assert parse().look_command("a") is None  # no looks in the protocol: nothing is sent to the displays


@pytest.mark.parametrize("text, match", [
    (BASE.replace('kind = "static"', 'kind = "static"\nlook = "male"'),
     r"^p.toml: \[stimulus.b\] look: no look 'male' \(the protocol has no \[look.NAME\]\)$"),
    (LOOKS.replace('texture = "male.png"\n', "") + BASE.replace('kind = "static"', 'kind = "static"\nlook = "male"'),
     r"^p.toml: \[stimulus.b\] look: no look 'male' \(known: orange, photo\)$"),
    ("[look.x]\ntint = [1, 2]\n" + BASE, r"\[look.x\] tint: expected \[r, g, b\], each 0 to 4"),
    ("[look.x]\nlength_mm = 0\n" + BASE, r"\[look.x\] length_mm: expected 1 to 1000 \(mm\), got 0.0"),
    ("[look.x]\nsnout_side = \"up\"\n" + BASE, r"\[look.x\] snout_side: expected left or right, got 'up'"),
    ("[look.x]\ncolour = [1, 0, 0]\n" + BASE, r"\[look.x\] colour: unknown key \(known keys: texture, snout_side, tint, length_mm\)"),
    ("[look.x]\ntexture = \"nowhere.png\"\n" + BASE, r"\[look.x\] texture: no such image file '.*nowhere.png'"),
    ("[look.x]\n" + BASE + '\n[stimulus.c]\nkind = "blank"\nlook = "x"\n', r"\[stimulus.c\] look: a blank stimulus shows no fish"),
])
def test_bad_looks_are_one_line_errors(text, match):
    with pytest.raises(ProtocolError, match=match):
        parse(text)
