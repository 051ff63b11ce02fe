"""``protocol.toml``: the phases of a trial, what each display shows, and the schedule of sides.

A protocol names its stimuli once (``[stimulus.NAME]``) and its phases in order (``[[phase]]``); each
phase says which stimulus each display shows, by name (a display it does not name is blank). ``swap =
true`` on a phase shows the previous phase's stimuli on the other displays (two displays exchange; more
rotate by one). ``[protocol] repetitions`` runs the phases after the first ``repeat_from`` ones (the
acclimation) that many times in a row. The schedule (:func:`schedule`) has one row per trial: whether
that trial's sides are mirrored (the stimuli of every phase exchanged between the displays), balanced
across the trials (half each way, the order shuffled by ``[protocol] seed``), with the trial's metadata
(``[[trial]]`` tables, in order, over ``[metadata]``).

``--seconds S`` scales every phase so the whole trial takes S (:func:`timeline`). Times are seconds from
the trial's start, the exposure of its first camera frame.

A stimulus is one of:

- ``kind = "behaviour"``: a virtual fish doing ``behaviour`` (one of the animator's), with optional
  ``motion`` (a ``vfish learn`` motion file) and ``look`` (the name of a ``[look.NAME]``);
- ``kind = "playback"``: the virtual fish of an earlier session (``session``, its stimulus.csv; optionally ``look``);
- ``kind = "static"``: a fish that holds still (optionally ``look``);
- ``kind = "blank"``: nothing on the screen.

A look (``[look.NAME]``) is what a display draws for the virtual fish: ``texture`` (a side-view fish image,
cropped to the fish, snout at the ``snout_side`` edge; a path from the protocol's folder; empty: the
display's own ``[display] texture``), ``tint`` ([r, g, b], 0-4: the texture's colours times these) and
``length_mm`` (the body length drawn; empty: ``[fish] length_mm``; the motion, its speeds in body lengths,
stays the animator's). A stimulus without a look shows the display's own. When a phase starts, the trials
node tells each display the look of its stimulus (``control.look``); every display loads each of the
protocol's looks once, when the trial starts.

Zones (``[[zone]]``, tank mm): ``rect = [x0, y0, x1, y1]`` or ``polygon = [[x, y], ...]``, with the
``display`` whose stimulus it is the choice zone of (empty: a neutral zone). Without zones the default
is a choice zone one body length (``[fish] length_mm``) deep in front of each display's glass and a
neutral zone for the rest of the tank (:func:`trials.zones.default_zones`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rig.errors import VfishError
from rig.tomlfile import read_toml

KINDS = ("behaviour", "playback", "static", "blank")
#: the keys of a [look.NAME] table
LOOK_KEYS = ("texture", "snout_side", "tint", "length_mm")
#: the animator's behaviours (kept in step with animator.config.BEHAVIOURS by a test)
BEHAVIOURS = ("cruise", "approach", "follow", "court", "avoid", "playback", "static", "hover")


class ProtocolError(VfishError, ValueError):
    """A protocol file is wrong: the message names the file, the table and key, and what was expected."""


@dataclass(frozen=True)
class Stimulus:
    name: str
    kind: str
    behaviour: str = ""
    motion: str = ""
    look: str = ""
    session: str = ""

    def command(self) -> dict:
        """What the animator is told for a display that shows this stimulus (``control.show`` args; the
        look goes to the display, :meth:`Protocol.look_command`)."""
        out = {"stimulus": self.name, "kind": self.kind}
        if self.kind == "behaviour":
            out["behaviour"] = self.behaviour
        elif self.kind == "static":
            out["behaviour"] = "static"
        elif self.kind == "playback":
            out["behaviour"] = "playback"
            out["session"] = self.session
        if self.motion:
            out["motion"] = self.motion
        return out


BLANK = Stimulus("blank", "blank")


@dataclass(frozen=True)
class Look:
    """A ``[look.NAME]``: what a display draws for the virtual fish (see the module docstring)."""

    name: str
    texture: str = ""  # absolute path; empty: the display's own
    snout_side: str = "left"
    tint: tuple = (1.0, 1.0, 1.0)
    length_mm: float = 0.0  # 0: [fish] length_mm

    def spec(self) -> dict:
        """The look as ``control.look`` carries it (what the display loads)."""
        return {"texture": self.texture, "snout_side": self.snout_side, "tint": list(self.tint), "length_mm": self.length_mm}


@dataclass(frozen=True)
class Phase:
    name: str
    seconds: float
    show: dict  # display -> stimulus name (written layout, before swaps and the schedule's mirroring)
    swap: bool = False


@dataclass(frozen=True)
class ZoneSpec:
    name: str
    points: tuple  # polygon vertices (x, y) in tank mm
    display: str = ""


@dataclass
class Protocol:
    """A parsed ``protocol.toml`` (see the module docstring)."""

    name: str
    displays: list
    stimuli: dict
    phases: list
    seed: int = 1
    trials: int = 2
    repetitions: int = 1
    repeat_from: int = 1
    preference: tuple = ()
    zones: list = field(default_factory=list)
    metadata: dict = field(default_factory=dict)
    trial_metadata: list = field(default_factory=list)
    source: str = "protocol.toml"
    looks: dict = field(default_factory=dict)  # name -> Look

    def stimulus(self, name: str | None) -> Stimulus:
        return BLANK if not name else self.stimuli[name]

    def look_command(self, stimulus: str) -> dict | None:
        """``control.look`` args for a display that shows ``stimulus``: its look (``""``: the display's
        own) and every look of the protocol, for the display to load those it has not; None for a
        blank stimulus or a protocol without looks (the displays keep their own)."""
        s = self.stimulus(stimulus)
        if not self.looks or s.kind == "blank":
            return None
        return {"look": s.look, "looks": self.look_specs()}

    def look_specs(self) -> dict:
        return {name: look.spec() for name, look in self.looks.items()}


@dataclass(frozen=True)
class PhaseRun:
    """One phase of one trial as run: ``index`` in the trial, times (s from the start), what each display
    shows (display -> stimulus name, ``"blank"`` for none)."""

    index: int
    name: str
    t0: float
    t1: float
    show: dict

    @property
    def seconds(self) -> float:
        return self.t1 - self.t0


# -- parsing ---------------------------------------------------------------------------------

def _get(table, key, kind, where, default=None, required=False):
    if key not in table:
        if required:
            raise ProtocolError(f"{where} {key}: missing")
        return default
    value = table[key]
    ok = {str: isinstance(value, str), int: isinstance(value, int) and not isinstance(value, bool),
          float: isinstance(value, (int, float)) and not isinstance(value, bool),
          bool: isinstance(value, bool), list: isinstance(value, list), dict: isinstance(value, dict)}[kind]
    if not ok:
        name = {str: "a string", int: "an integer", float: "a number", bool: "true or false", list: "a list", dict: "a table"}[kind]
        raise ProtocolError(f"{where} {key}: expected {name}, got {value!r}")
    return float(value) if kind is float else value


def _known(table, keys, where):
    for key in table:
        if key not in keys:
            raise ProtocolError(f"{where} {key}: unknown key (known keys: {', '.join(keys)})")


def parse_protocol(tables: dict, source: str = "protocol.toml") -> Protocol:
    """Validate the tables of a protocol file and build the :class:`Protocol`."""
    _known(tables, ("protocol", "metadata", "look", "stimulus", "phase", "zone", "trial"), f"{source}:")
    head = _get(tables, "protocol", dict, f"{source}:", {})
    w = f"{source}: [protocol]"
    _known(head, ("name", "displays", "seed", "trials", "repetitions", "repeat_from", "preference"), w)
    displays = _get(head, "displays", list, w, ["left", "right"])
    if not displays or not all(isinstance(d, str) and d for d in displays) or len(set(displays)) != len(displays):
        raise ProtocolError(f"{w} displays: expected a list of distinct display names, got {displays!r}")
    trials = _get(head, "trials", int, w, 2)
    reps = _get(head, "repetitions", int, w, 1)
    repeat_from = _get(head, "repeat_from", int, w, 1)
    if trials < 1:
        raise ProtocolError(f"{w} trials: expected at least 1, got {trials}")
    if reps < 1:
        raise ProtocolError(f"{w} repetitions: expected at least 1, got {reps}")
    looks = parse_looks(_get(tables, "look", dict, f"{source}:", {}), source)
    stimuli = {}
    for name, t in _get(tables, "stimulus", dict, f"{source}:", {}).items():
        ws = f"{source}: [stimulus.{name}]"
        if not isinstance(t, dict):
            raise ProtocolError(f"{ws}: expected a table")
        _known(t, ("kind", "behaviour", "motion", "look", "session"), ws)
        kind = _get(t, "kind", str, ws, required=True)
        if kind not in KINDS:
            raise ProtocolError(f"{ws} kind: expected one of {', '.join(KINDS)}, got {kind!r}")
        behaviour = _get(t, "behaviour", str, ws, "")
        if kind == "behaviour" and behaviour not in BEHAVIOURS:
            raise ProtocolError(f"{ws} behaviour: expected one of {', '.join(BEHAVIOURS)}, got {behaviour!r}")
        session = _get(t, "session", str, ws, "")
        if kind == "playback" and not session:
            raise ProtocolError(f"{ws} session: a playback needs the session folder it replays")
        if name == "blank" and kind != "blank":
            raise ProtocolError(f"{ws}: the name blank is kept for the empty screen")
        look = _get(t, "look", str, ws, "")
        if look and kind == "blank":
            raise ProtocolError(f"{ws} look: a blank stimulus shows no fish, so it has no look")
        if look and look not in looks:
            known = f"known: {', '.join(looks)}" if looks else "the protocol has no [look.NAME]"
            raise ProtocolError(f"{ws} look: no look {look!r} ({known})")
        stimuli[name] = Stimulus(name, kind, behaviour, _get(t, "motion", str, ws, ""), look, session)
    stimuli.setdefault("blank", BLANK)
    phases = []
    raw_phases = _get(tables, "phase", list, f"{source}:", [])
    if not raw_phases:
        raise ProtocolError(f"{source}: no [[phase]]: a protocol needs at least one phase")
    for i, t in enumerate(raw_phases, 1):
        wp = f"{source}: [[phase]] {i}"
        if not isinstance(t, dict):
            raise ProtocolError(f"{wp}: expected a table")
        _known(t, ("name", "seconds", "show", "swap"), wp)
        seconds = _get(t, "seconds", float, wp, required=True)
        if not (seconds > 0 and math.isfinite(seconds)):
            raise ProtocolError(f"{wp} seconds: expected a positive number, got {seconds!r}")
        show = _get(t, "show", dict, wp, {})
        swap = _get(t, "swap", bool, wp, False)
        if swap and show:
            raise ProtocolError(f"{wp}: give show or swap = true (the previous phase's stimuli on the other displays), not both")
        if swap and not phases:
            raise ProtocolError(f"{wp} swap: the first phase has no previous phase to swap")
        for d, s in show.items():
            if d not in displays:
                raise ProtocolError(f"{wp} show: no display {d!r} in [protocol] displays ({', '.join(displays)})")
            if not isinstance(s, str) or s not in stimuli:
                raise ProtocolError(f"{wp} show.{d}: no stimulus {s!r} (known: {', '.join(stimuli)})")
        phases.append(Phase(_get(t, "name", str, wp, f"phase {i}"), seconds, dict(show), swap))
    names = [p.name for p in phases]
    if len(set(names)) != len(names):
        raise ProtocolError(f"{source}: [[phase]] name: every phase needs a name of its own")
    if not 0 <= repeat_from < len(phases) and reps > 1:
        raise ProtocolError(f"{w} repeat_from: expected 0 to {len(phases) - 1}, got {repeat_from}")
    pref = tuple(_get(head, "preference", list, w, []))
    if pref and (len(pref) != 2 or any(p not in stimuli for p in pref)):
        raise ProtocolError(f"{w} preference: expected the two stimulus names of the index's A and B, got {list(pref)!r}")
    zones = []
    for i, t in enumerate(_get(tables, "zone", list, f"{source}:", []), 1):
        wz = f"{source}: [[zone]] {i}"
        if not isinstance(t, dict):
            raise ProtocolError(f"{wz}: expected a table")
        _known(t, ("name", "rect", "polygon", "display"), wz)
        name = _get(t, "name", str, wz, required=True)
        display = _get(t, "display", str, wz, "")
        if display and display not in displays:
            raise ProtocolError(f"{wz} display: no display {display!r} in [protocol] displays")
        if ("rect" in t) == ("polygon" in t):
            raise ProtocolError(f"{wz}: give rect = [x0, y0, x1, y1] or polygon = [[x, y], ...] (tank mm)")
        try:
            if "rect" in t:
                x0, y0, x1, y1 = (float(v) for v in t["rect"])
                if not (x1 > x0 and y1 > y0):
                    raise ValueError
                points = ((x0, y0), (x1, y0), (x1, y1), (x0, y1))
            else:
                points = tuple((float(x), float(y)) for x, y in t["polygon"])
                if len(points) < 3:
                    raise ValueError
        except (TypeError, ValueError):
            key = "rect" if "rect" in t else "polygon"
            raise ProtocolError(f"{wz} {key}: expected " + ("[x0, y0, x1, y1] with x1 > x0 and y1 > y0" if key == "rect"
                                                             else "three or more [x, y] points") + " in tank mm") from None
        if not np.all(np.isfinite(points)):
            raise ProtocolError(f"{wz}: expected finite coordinates")
        zones.append(ZoneSpec(name, points, display))
    if len({z.name for z in zones}) != len(zones):
        raise ProtocolError(f"{source}: [[zone]] name: every zone needs a name of its own")
    metadata = _get(tables, "metadata", dict, f"{source}:", {})
    trial_meta = _get(tables, "trial", list, f"{source}:", [])
    for i, t in enumerate(trial_meta, 1):
        if not isinstance(t, dict):
            raise ProtocolError(f"{source}: [[trial]] {i}: expected a table")
    for where, table in [(f"{source}: [metadata]", metadata)] + [(f"{source}: [[trial]] {i}", t) for i, t in enumerate(trial_meta, 1)]:
        for k, v in table.items():
            if not isinstance(v, (str, int, float, bool)):
                raise ProtocolError(f"{where} {k}: expected a string or a number, got {v!r}")
    return Protocol(_get(head, "name", str, w, Path(source).stem), list(displays), stimuli, phases,
                    _get(head, "seed", int, w, 1), trials, reps, repeat_from, pref, zones, dict(metadata), list(trial_meta), source,
                    looks)


def parse_looks(tables: dict, source: str = "protocol.toml") -> dict:
    """The ``[look.NAME]`` tables of a protocol as :class:`Look` (texture paths from the protocol's folder)."""
    looks = {}
    for name, t in tables.items():
        wl = f"{source}: [look.{name}]"
        if not isinstance(t, dict):
            raise ProtocolError(f"{wl}: expected a table")
        _known(t, LOOK_KEYS, wl)
        texture = _get(t, "texture", str, wl, "")
        if texture:
            path = (Path(source).parent / texture).resolve()
            if not path.is_file():
                raise ProtocolError(f"{wl} texture: no such image file {str(path)!r}")
            texture = str(path)
        side = _get(t, "snout_side", str, wl, "left")
        if side not in ("left", "right"):
            raise ProtocolError(f"{wl} snout_side: expected left or right, got {side!r}")
        tint = _get(t, "tint", list, wl, [1.0, 1.0, 1.0])
        if len(tint) != 3 or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and 0 <= v <= 4 for v in tint):
            raise ProtocolError(f"{wl} tint: expected [r, g, b], each 0 to 4 (the texture's colours times these), got {tint!r}")
        length = _get(t, "length_mm", float, wl, 0.0)
        if "length_mm" in t and not (1.0 <= length <= 1000.0):
            raise ProtocolError(f"{wl} length_mm: expected 1 to 1000 (mm), got {length!r}")
        looks[name] = Look(name, texture, side, tuple(float(v) for v in tint), length)
    return looks


def load_protocol(path) -> Protocol:
    return parse_protocol(read_toml(path, ProtocolError, "no such protocol file"), str(path))


# -- the schedule ----------------------------------------------------------------------------

def schedule(protocol: Protocol) -> list[dict]:
    """One row per trial: ``trial`` (1-based), ``mirrored`` (bool: every phase's stimuli on the other
    displays) and the trial's metadata. Half the trials each way (one more unmirrored for an odd
    count), in an order shuffled by ``[protocol] seed``."""
    n = protocol.trials
    flips = np.array([False] * ((n + 1) // 2) + [True] * (n // 2))
    np.random.default_rng([protocol.seed, 0x7121]).shuffle(flips)
    rows = []
    for k in range(n):
        meta = {**protocol.metadata, **(protocol.trial_metadata[k] if k < len(protocol.trial_metadata) else {})}
        rows.append({"trial": k + 1, "mirrored": bool(flips[k]), **meta})
    return rows


def _rotate(show: dict, displays: list) -> dict:
    """The stimuli of ``show`` one display further along ``displays`` (two displays: exchanged)."""
    return {d: show.get(displays[i - 1], "blank") for i, d in enumerate(displays)}


def timeline(protocol: Protocol, trial: int, seconds: float = 0.0) -> list[PhaseRun]:
    """The phases of trial ``trial`` (1-based row of :func:`schedule`) in order, with their times (s from
    the trial's start) and what each display shows; ``seconds`` > 0 scales every phase so the whole
    trial takes that long."""
    rows = schedule(protocol)
    if not 1 <= trial <= len(rows):
        raise ProtocolError(f"{protocol.source}: no trial {trial}: the schedule has trials 1 to {len(rows)} ([protocol] trials)")
    mirrored = rows[trial - 1]["mirrored"]
    head, body = protocol.phases[: protocol.repeat_from], protocol.phases[protocol.repeat_from:]
    phases = [(p, "") for p in head] + [(p, f" #{r + 1}" if protocol.repetitions > 1 else "") for r in range(protocol.repetitions) for p in body]
    total = sum(p.seconds for p, _ in phases)
    scale = seconds / total if seconds > 0 else 1.0
    out, t, previous = [], 0.0, None
    for i, (p, suffix) in enumerate(phases):
        if p.swap:
            show = _rotate(previous, protocol.displays)
        else:
            show = {d: p.show.get(d, "blank") for d in protocol.displays}
            if mirrored:
                show = _rotate(show, protocol.displays)
        previous = show
        out.append(PhaseRun(i, p.name + suffix, t, t + p.seconds * scale, show))
        t += p.seconds * scale
    return out


def preference_pair(protocol: Protocol) -> tuple:
    """The stimuli (A, B) of the preference index: ``[protocol] preference``, else the first two different
    non-blank stimuli of the first phase that shows two, as written."""
    if protocol.preference:
        return tuple(protocol.preference)
    for p in protocol.phases:
        names = [s for s in (p.show.get(d) for d in protocol.displays) if s and protocol.stimuli[s].kind != "blank"]
        if len(set(names)) >= 2:
            return tuple(dict.fromkeys(names))[:2]
    return ()
