"""The rig's configuration: one TOML file, one typed section per package.

Each package owns its section as a dataclass in ``<pkg>/config.py``; ``rig`` owns ``[fish]``, ``[rig]``
and ``[record]``. Sections are found by dotted name (:data:`SECTIONS`), imported only when needed, so
``rig`` imports none of the other packages at import time.

A section dataclass declares, for each field, a default and optionally in ``field(metadata=...)``:

- ``help``: one line for ``vfish config show`` and the example config;
- ``min`` / ``max``: an inclusive numeric range;
- ``choices``: the allowed values.

Every key has a default, so an empty file (or none) is a valid config. Unknown sections or keys, wrong
types and out-of-range values raise :class:`ConfigError` naming the file, the key and what was expected.

Over 400 lines because loading, the type and range checks and the TOML writer all work from the same
field metadata; split, each would reach into the others.
"""

from __future__ import annotations

import dataclasses
import importlib
import os
import re
import typing
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rig import body
from rig.errors import VfishError
from rig.tomlfile import read_toml

#: section name -> "module:DataclassName"
SECTIONS = {
    "fish": "rig.config:FishConfig",
    "rig": "rig.config:RigConfig",
    "record": "rig.config:RecordConfig",
    "capture": "capture.config:CaptureConfig",
    "sim": "sim.config:SimConfig",
    "tracker": "tracker.config:TrackerConfig",
    "animator": "animator.config:AnimatorConfig",
    "display": "display.config:DisplayConfig",
    "console": "console.config:ConsoleConfig",
    "trials": "trials.config:TrialsConfig",
}


#: what a display name may be ([rig] displays): it names a node, a config table, topics and a unit
DISPLAY_NAME = re.compile(r"[A-Za-z][A-Za-z0-9_-]{0,31}")
#: sections with named tables per display, ``[display.NAME]`` over ``[display]``
NAMED_SECTIONS = ("display", "animator")

#: camera frame sizes the rig accepts, pixels each way: the [capture] keys, the sim camera and every
#: command's ``--size``
FRAME_SIZE_RANGE = (16, 16384)


class ConfigError(VfishError, ValueError):
    """A config file, section or key is wrong; the message names which and what was expected."""


def meta(help, **kw):
    """Field metadata of a config key: its help line and, optionally, min/max/choices."""
    return dict(help=help, **kw)


_meta = meta


@dataclass
class FishConfig:
    """[fish]: the bone chain that tracker, sim truth, animator and display all share."""

    length_mm: float = field(default=40.0, metadata=_meta("body length of the fish, snout to tail tip (mm)", min=1.0, max=1000.0))
    n_bones: int = field(default=8, metadata=_meta("number of bones N in the chain", min=1, max=64))
    bone_fractions: list[float] = field(
        default_factory=list,
        metadata=_meta("bone lengths as fractions of body length, head first (empty: N equal bones)"),
    )

    def __post_init__(self):
        if self.bone_fractions:
            if len(self.bone_fractions) != self.n_bones:
                raise ValueError(
                    f"bone_fractions: expected {self.n_bones} values (n_bones), got {len(self.bone_fractions)}"
                )
            if any(f <= 0 for f in self.bone_fractions):
                raise ValueError("bone_fractions: expected positive values")

    @property
    def fractions(self) -> np.ndarray:
        """Bone-length fractions, normalised to sum to 1, shape (N,)."""
        return body.bone_fractions(self.n_bones, self.bone_fractions or None)


@dataclass
class RigConfig:
    """[rig]: where the nodes meet. Endpoints left empty become ipc sockets in the runtime directory."""

    #: keys that went, and what a config that still has one is told
    REMOVED = {"catch_up_frames": "removed: the tracker always takes the newest frame (frames it skips are "
                                  "counted; vfish track on the recording gives every frame)"}

    runtime_dir: str = field(
        default="", metadata=_meta("folder for the ipc sockets, one rig at a time: a second rig with the same folder is refused "
                                   "(empty: $RUNTIME_DIRECTORY, $XDG_RUNTIME_DIR/vfish or /tmp/vfish-UID)")
    )
    state_dir: str = field(
        default="", metadata=_meta("folder for state that outlives a restart, such as the console's token "
                                   "(empty: $STATE_DIRECTORY, $XDG_STATE_HOME/vfish or ~/.local/state/vfish)")
    )
    capture_endpoint: str = field(default="", metadata=_meta("where the capture node publishes frame and stats"))
    tracker_endpoint: str = field(default="", metadata=_meta("where the tracker node publishes pose and stats"))
    animator_endpoint: str = field(default="", metadata=_meta("where the animator node publishes stimulus and stats"))
    display_endpoint: str = field(default="", metadata=_meta("where the display node publishes shown and stats"))
    control_endpoint: str = field(default="", metadata=_meta("where `vfish control` publishes commands to the nodes"))
    trials_endpoint: str = field(default="", metadata=_meta("where the trials node publishes its commands to the nodes and its stats"))
    calibration: str = field(default="calibration.toml", metadata=_meta("the calibration file (vfish calibrate): camera pixels -> tank mm, the tank, where each display stands; vfish sim writes its own"))
    nodes: list[str] = field(
        default_factory=lambda: ["capture", "tracker", "animator", "display"],
        metadata=_meta("the nodes of this rig, from: capture, tracker, animator, display, trials (vfish trial adds it)"),
    )
    displays: list[str] = field(
        default_factory=lambda: ["main"],
        metadata=_meta("the displays, one display node display.NAME each (e.g. [\"left\", \"right\"]); [display.NAME] and "
                       "[animator.NAME] override [display] and [animator] for one of them. With several, display_endpoint's "
                       "ipc path gets .NAME before .sock and a tcp port counts up from the first display's"),
    )
    allow_remote: bool = field(
        default=False, metadata=_meta("allow endpoints on non-loopback interfaces (a warning is logged)")
    )
    hwm: int = field(default=4, metadata=_meta("send/receive high-water mark of data sockets (messages)", min=1, max=10000))
    ready_timeout_s: float = field(
        default=20.0, metadata=_meta("how long a publisher waits for its subscribers before starting", min=0.0, max=600.0)
    )
    stats_interval_s: float = field(default=1.0, metadata=_meta("how often each node publishes stats (s)", min=0.05, max=60.0))
    restart_limit: int = field(default=3, metadata=_meta("restarts in a row of a node that dies before the launcher gives up (a node that ran 60 s counts from zero)", min=0, max=1000))
    restart_backoff_s: float = field(default=0.5, metadata=_meta("first restart delay; doubles with each restart in a row, at most 30 s (s)", min=0.0, max=60.0))
    log_level: str = field(default="info", metadata=_meta("log level of the nodes", choices=["debug", "info", "warning", "error"]))

    def __post_init__(self):
        known = ("capture", "tracker", "animator", "display", "trials")
        for n in self.nodes:
            if n not in known:
                raise ValueError(f"nodes: unknown node {n!r}, expected some of {', '.join(known)}")
        if not self.displays:
            raise ValueError("displays: expected at least one display name")
        for n in self.displays:
            if not DISPLAY_NAME.fullmatch(n):
                raise ValueError(f"displays: {n!r} is not a display name (letters, digits, - and _, starting with a letter)")
        if len(set(self.displays)) != len(self.displays):
            raise ValueError("displays: a name appears twice")

    def resolved_runtime_dir(self) -> Path:
        if self.runtime_dir:
            return Path(self.runtime_dir)
        if os.environ.get("RUNTIME_DIRECTORY"):
            return Path(os.environ["RUNTIME_DIRECTORY"].split(":")[0])
        if os.environ.get("XDG_RUNTIME_DIR"):
            return Path(os.environ["XDG_RUNTIME_DIR"]) / "vfish"
        return Path(f"/tmp/vfish-{os.getuid()}")

    def resolved_state_dir(self) -> Path:
        """Where state that must outlive a restart lives (the console's token): ``state_dir``, else
        ``$STATE_DIRECTORY`` (systemd's ``StateDirectory=``), ``$XDG_STATE_HOME/vfish``, ``~/.local/state/vfish``."""
        if self.state_dir:
            return Path(self.state_dir)
        if os.environ.get("STATE_DIRECTORY"):
            return Path(os.environ["STATE_DIRECTORY"].split(":")[0])
        if os.environ.get("XDG_STATE_HOME"):
            return Path(os.environ["XDG_STATE_HOME"]) / "vfish"
        return Path.home() / ".local" / "state" / "vfish"

    def endpoint(self, node: str) -> str:
        """The endpoint a node (``capture``, ``tracker``, ``animator``, ``display.NAME``, ``control``) binds.

        With one display, ``display.NAME`` (and plain ``display``) binds ``display_endpoint``; with
        several, display number i of ``displays`` binds its ipc path with ``.NAME`` before ``.sock``, or
        its tcp port plus i.
        """
        kind, _, display = node.partition(".")
        if kind == "display":
            if display and display not in self.displays:
                raise KeyError(f"no display {display!r} in [rig] displays")
            value = self.display_endpoint or f"ipc://{self.resolved_runtime_dir() / 'display.sock'}"
            if len(self.displays) == 1 or not display:
                return value
            if value.startswith("tcp://"):
                host, _, port = value[len("tcp://"):].rpartition(":")
                return f"tcp://{host}:{int(port) + self.displays.index(display)}"
            root, dot, ext = value.rpartition(".")
            return f"{root}.{display}.{ext}" if dot and "/" not in ext else f"{value}.{display}"
        value = getattr(self, f"{node}_endpoint", None)
        if value is None:
            raise KeyError(f"no endpoint for node {node!r}")
        if value:
            return value
        return f"ipc://{self.resolved_runtime_dir() / (node + '.sock')}"


@dataclass
class RecordConfig:
    """[record]: lossless recording of the camera frames inside the capture process."""

    enabled: bool = field(default=False, metadata=_meta("record the camera frames (also: --record DIR)"))
    dir: str = field(default="", metadata=_meta("where recordings go (empty: inside the session folder)"))
    mode: str = field(default="roi", metadata=_meta("roi: the fish's crop every frame plus a whole keyframe every keyframe_s "
                                                    "and when the crop is lost; full: every frame whole", choices=["roi", "full"]))
    codec: str = field(default="auto", metadata=_meta("auto: FFV1 if it keeps up, else raw if the disk does, else refuse",
                                                      choices=["auto", "ffv1", "raw"]))
    keyframe_s: float = field(default=1.0, metadata=_meta("roi mode: a whole frame at least this often (s)", min=0.1, max=3600.0))
    roi_px: int = field(default=320, metadata=_meta("roi mode: side of the square crop around the fish (px)", min=16, max=16384))
    allow_drops: bool = field(default=False, metadata=_meta("record what the writer can when it cannot hold the rate "
                                                            "(drops counted) instead of refusing or stopping"))
    threads: int = field(default=0, metadata=_meta("encoding threads (0: one per core)", min=0, max=256))
    rotate_mb: int = field(default=2000, metadata=_meta("start a new file after this many MB", min=1, max=10_000_000))
    rotate_s: float = field(default=600.0, metadata=_meta("start a new file after this many seconds", min=1.0, max=86400.0))
    queue_frames: int = field(default=0, metadata=_meta("most frames the writer may hold (0: what it drains in 0.5 s)", min=0, max=100000))
    min_free_mb: int = field(default=500, metadata=_meta("stop recording when less disk than this is left (MB)", min=0, max=10_000_000))
    planned_s: float = field(default=0.0, metadata=_meta("how long a recording is meant to run (s): one that will not fit "
                                                         "on the disk is refused at its start (0: not known, warn when "
                                                         "the space lasts under 10 min; vfish sim/run --seconds sets it)",
                                                         min=0.0, max=31_536_000.0))


# --------------------------------------------------------------------------------------------


def _type_name(tp) -> str:
    origin = typing.get_origin(tp)
    if origin is list:
        (arg,) = typing.get_args(tp) or (object,)
        return "a list of " + {int: "integers", float: "numbers", str: "strings", bool: "booleans"}.get(arg, str(arg))
    return {int: "an integer", float: "a number", str: "a string", bool: "true or false"}.get(tp, str(tp))


def _coerce(value, tp, where):
    """Check a TOML value against a field type; ints are accepted for floats."""
    origin = typing.get_origin(tp)
    if origin is list:
        (arg,) = typing.get_args(tp) or (object,)
        if not isinstance(value, list):
            raise ConfigError(f"{where}: expected {_type_name(tp)}, got {value!r}")
        return [_coerce(v, arg, f"{where}[{i}]") for i, v in enumerate(value)]
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: expected true or false, got {value!r}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: expected an integer, got {value!r}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where}: expected a number, got {value!r}")
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: expected a string, got {value!r}")
        return value
    raise ConfigError(f"{where}: unsupported field type {tp!r}")


def section_class(name: str):
    """Import the dataclass of a config section by its dotted name in :data:`SECTIONS`."""
    target = SECTIONS[name]
    module, _, attr = target.partition(":")
    return getattr(importlib.import_module(module), attr)


def file_keys(cls, values: dict) -> tuple[dict, dict]:
    """``values`` of a section split into its config-file keys and the fields that are no keys any more
    (``REMOVED``: a value the code sets, such as the monitor's mm from the calibration)."""
    removed = getattr(cls, "REMOVED", {})
    return {k: v for k, v in values.items() if k not in removed}, {k: v for k, v in values.items() if k in removed}


def build_section(name: str, table: dict, source: str = "<config>", cls=None, kept: dict | None = None):
    """Validate one TOML table against its section dataclass (default: that of ``name``) and build it;
    ``kept``: fields that are no config keys (:func:`file_keys`), passed on unchecked."""
    cls = section_class(name) if cls is None else cls
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    removed = getattr(cls, "REMOVED", {})
    values = {}
    for key, value in table.items():
        where = f"{source}: [{name}] {key}"
        if key in removed:  # gone from the file, whether or not the code still keeps a field of the name
            raise ConfigError(f"{where}: {removed[key]}")
        if key not in fields:
            known = ", ".join(sorted(k for k in fields if k not in removed))
            raise ConfigError(f"{where}: unknown key (known keys: {known})")
        meta = fields[key].metadata
        v = _coerce(value, hints[key], where)
        if "choices" in meta and v not in meta["choices"]:
            raise ConfigError(f"{where}: expected one of {', '.join(map(repr, meta['choices']))}, got {v!r}")
        lo, hi = meta.get("min"), meta.get("max")
        for item in v if isinstance(v, list) else [v]:
            if isinstance(item, (int, float)) and not isinstance(item, bool):
                if (lo is not None and item < lo) or (hi is not None and item > hi):
                    raise ConfigError(f"{where}: expected a value in [{lo}, {hi}], got {item!r}")
        values[key] = v
    try:
        return cls(**values, **(kept or {}))
    except (ValueError, TypeError) as exc:
        raise ConfigError(f"{source}: [{name}] {exc}") from None


class Config:
    """The effective rig configuration: one attribute per section (``config.fish``, ``config.tracker``)."""

    def __init__(self, sections: dict, source: str = "<defaults>", named: dict | None = None):
        self._sections = dict(sections)
        self.source = source
        #: (section, display name) -> the keys of ``[section.NAME]`` (validated), applied over ``[section]``
        self._named = dict(named or {})

    def __getattr__(self, name):
        sections = self.__dict__.get("_sections", {})
        if name in sections:
            return sections[name]
        if name in SECTIONS:
            sections[name] = section_class(name)()
            return sections[name]
        raise AttributeError(name)

    def replace(self, section: str, **changes) -> "Config":
        """A copy with some keys of one section changed (validated like the file's keys)."""
        current = getattr(self, section)
        table, kept = file_keys(type(current), {**dataclasses.asdict(current), **changes})
        built = build_section(section, table, self.source, kept=kept)
        return Config({**self._sections, section: built}, self.source, self._named)

    def named(self, section: str, display: str):
        """The section as display ``display`` sees it: ``[section.NAME]``'s keys over ``[section]``
        (``display`` or ``animator``; the plain section where there is no such table)."""
        base = getattr(self, section)
        keys = self._named.get((section, display))
        if not keys:
            return base
        return dataclasses.replace(base, **keys)

    def named_tables(self, section: str) -> dict:
        """``{display name: {key: value}}`` of the ``[section.NAME]`` tables."""
        return {d: dict(keys) for (s, d), keys in self._named.items() if s == section}

    def section_names(self):
        return list(SECTIONS)

    def to_dict(self) -> dict:
        """Every section and key with its effective value (TOML-ready)."""
        out = {name: file_keys(type(getattr(self, name)), dataclasses.asdict(getattr(self, name)))[0] for name in SECTIONS}
        for (section, display), keys in self._named.items():
            out[section][display] = dict(keys)
        return out

    def to_toml(self, with_help: bool = False) -> str:
        return dumps_toml(self, with_help=with_help)


def load_config(path=None, overrides: dict | None = None) -> Config:
    """Load and validate a rig config.

    Parameters
    ----------
    path : str or Path, optional
        A TOML file. ``None`` gives every default.
    overrides : dict, optional
        ``{section: {key: value}}`` applied on top of the file (e.g. from command-line flags).

    Raises
    ------
    ConfigError
        With the file, the key and what was expected.
    """
    tables: dict = {}
    source = "<defaults>"
    if path is not None:
        source = str(path)
        tables = read_toml(path, ConfigError, "no such config file")
    for name, table in (overrides or {}).items():
        tables.setdefault(name, {})
        if not isinstance(tables[name], dict):
            continue
        tables[name] = {**tables[name], **table}
    sections = {}
    per_display = {}
    for name, table in tables.items():
        if name not in SECTIONS:
            raise ConfigError(f"{source}: [{name}]: unknown section (known: {', '.join(SECTIONS)})")
        if not isinstance(table, dict):
            raise ConfigError(f"{source}: {name}: expected a [{name}] table, got {table!r}")
        if name in NAMED_SECTIONS:
            per_display.update({(name, k): v for k, v in table.items() if isinstance(v, dict)})
            table = {k: v for k, v in table.items() if not isinstance(v, dict)}
        sections[name] = build_section(name, table, source)
    displays = sections["rig"].displays if "rig" in sections else RigConfig().displays
    named = {}
    for (name, display), table in per_display.items():
        if display not in displays:
            raise ConfigError(f"{source}: [{name}.{display}]: no display {display!r} in [rig] displays ({', '.join(displays)})")
        base, kept = file_keys(section_class(name), dataclasses.asdict(sections[name]) if name in sections else {})
        built = build_section(f"{name}.{display}", {**base, **table}, source, cls=section_class(name), kept=kept)
        named[(name, display)] = {k: getattr(built, k) for k in table}
    return Config(sections, source, named)


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {v!r} as TOML")


def dumps_toml(config: Config, with_help: bool = False) -> str:
    """The config as TOML text; with ``with_help``, every key preceded by its help line."""
    lines = []
    for name in SECTIONS:
        section = getattr(config, name)
        cls = type(section)
        lines.append(f"[{name}]")
        if with_help and cls.__doc__:
            lines.append(f"# {cls.__doc__.strip().splitlines()[0]}")
        for f in dataclasses.fields(cls):
            if f.name in getattr(cls, "REMOVED", {}):  # set by the code, not a key of the file
                continue
            if with_help and f.metadata.get("help"):
                extra = ""
                if "choices" in f.metadata:
                    extra = f" (one of: {', '.join(map(str, f.metadata['choices']))})"
                elif "min" in f.metadata or "max" in f.metadata:
                    extra = f" (range {f.metadata.get('min')} to {f.metadata.get('max')})"
                lines.append(f"# {f.metadata['help']}{extra}")
            lines.append(f"{f.name} = {_toml_value(getattr(section, f.name))}")
        lines.append("")
        for display, keys in config.named_tables(name).items():
            lines.append(f"[{name}.{display}]")
            lines += [f"{k} = {_toml_value(v)}" for k, v in keys.items()]
            lines.append("")
    return "\n".join(lines)
