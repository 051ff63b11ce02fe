"""[trials]: which trial of which protocol the trials node runs (``vfish trial`` sets them)."""

from __future__ import annotations

from dataclasses import dataclass, field

from rig.config import meta as _meta


@dataclass
class TrialsConfig:
    """[trials]: the trial the trials node carries out."""

    protocol: str = field(default="", metadata=_meta("the protocol file (protocol.toml) of the trial"))
    trial: int = field(default=1, metadata=_meta("the row of the protocol's schedule to run", min=1, max=100000))
    seconds: float = field(default=0.0, metadata=_meta("scale every phase so the trial takes this long (s; 0: the protocol's durations)", min=0.0, max=1e7))
    start_after_s: float = field(
        default=5.0, metadata=_meta("the trial starts at the first frame with the fish found this long or more after the camera's first frame, once the tracker is steady (s)", min=0.0, max=3600.0))
    out_dir: str = field(default="", metadata=_meta("where the trial's files go (empty: the folder of the config file, the session)"))
