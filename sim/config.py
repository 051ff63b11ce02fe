"""[sim]: the synthetic fish and camera: every difficulty knob of the synthetic frames.

The defaults are realistic and stay realistic (sensor noise, semi-transparent fins, a distractor,
wall reflections, turns and pauses with one long rest): tracking accuracy elsewhere is reported at
them. Frame size, rate and seed come from ``[capture]`` (or the ``vfish synth`` flags); the bone chain
from ``[fish]``.

Lengths are in pixels or body lengths (BL), times in seconds, frequencies in Hz, angles in degrees
where the key says so. Grey levels are 8-bit (0-255). The scene is backlit: a dark fish on a bright
tank, like real top-view data.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from rig.config import meta as _meta


AUTO_LENGTH_PX = 200.0  # the fish length at 1280x1024 when [sim] fish_length_px is 0


def fish_length_for(width: int, height: int, sim) -> float:
    """The fish length in pixels for a frame size: ``[sim] fish_length_px``, or scaled from 200 px at 1280x1024."""
    if 0 < sim.fish_length_px < 10:
        raise ValueError(f"fish_length_px: expected 0 (auto) or at least 10 px, got {sim.fish_length_px:g}")
    if sim.fish_length_px > 0:
        return float(sim.fish_length_px)
    return round(AUTO_LENGTH_PX * min(width / 1280.0, height / 1024.0), 2)


@dataclass
class SimConfig:
    """[sim]: the synthetic fish and camera (difficulty of the synthetic frames)."""

    # --- the fish ------------------------------------------------------------------------------
    fish_length_px: float = field(
        default=0.0,
        metadata=_meta("fish length in the image, snout to caudal-fin trailing edge (px); 0: 200 px at 1280x1024, "
                       "scaled with the frame", min=0.0, max=4000.0),
    )
    body_width: float = field(
        default=0.13, metadata=_meta("widest body width (across the head) as a fraction of body length", min=0.03, max=0.4)
    )
    fish_contrast: float = field(
        default=0.68, metadata=_meta("share of the backlight the body core absorbs (0: invisible, 1: black)", min=0.02, max=1.0)
    )
    fin_opacity: float = field(
        default=0.3, metadata=_meta("pectoral-fin opacity relative to the body (truth area counts fins >= 0.5)", min=0.0, max=1.0)
    )
    caudal_opacity: float = field(
        default=0.55, metadata=_meta("caudal-fin opacity relative to the body (truth area counts it when >= 0.5)", min=0.05, max=1.0)
    )
    caudal_spread: float = field(
        default=0.9, metadata=_meta("caudal-fin trailing-edge width relative to the widest body width (broad fins of adults: 1.2-1.5)",
                                    min=0.3, max=2.0)
    )
    polarity: str = field(
        default="dark", metadata=_meta("dark fish on a bright (backlit) tank, or bright fish on a dark tank (the frame inverted)",
                                       choices=["dark", "bright"])
    )
    # --- the camera ----------------------------------------------------------------------------
    noise_sigma: float = field(default=4.0, metadata=_meta("sensor noise, standard deviation (grey levels)", min=0.0, max=40.0))
    blur_sigma: float = field(
        default=0.8,
        metadata=_meta("optical blur of the fish, Gaussian sigma (px), on top of the pixel footprint", min=0.0, max=5.0),
    )
    background_level: float = field(
        default=190.0, metadata=_meta("grey level of the backlit tank at the image centre", min=20.0, max=255.0)
    )
    illumination_gradient: float = field(
        default=0.15, metadata=_meta("fraction by which the light falls off toward the image corners", min=0.0, max=0.8)
    )
    tank_margin: float = field(
        default=0.05, metadata=_meta("gap between the tank walls and the image edges, fraction of the image size", min=0.0, max=0.3)
    )
    distractor: bool = field(default=True, metadata=_meta("a second, drifting dark blob (debris) in the tank"))
    distractor_size: float = field(
        default=0.16, metadata=_meta("distractor length as a fraction of the fish length", min=0.02, max=1.0)
    )
    distractor_contrast: float = field(
        default=0.45, metadata=_meta("distractor darkness relative to the fish body", min=0.0, max=1.5)
    )
    reflections: bool = field(default=True, metadata=_meta("faint mirror images of the fish in the tank walls"))
    reflection_strength: float = field(
        default=0.25, metadata=_meta("darkness of a wall reflection relative to the fish", min=0.0, max=1.0)
    )
    flow: float = field(
        default=0.0, metadata=_meta("moving water: amplitude of the drifting caustic ripples (grey levels; 0: still water)", min=0.0, max=60.0)
    )
    flow_speed: float = field(default=0.5, metadata=_meta("drift of the ripples (body lengths/s)", min=0.0, max=20.0))
    splash_at_s: float = field(
        default=-1.0, metadata=_meta("a splash beside the fish at this time (s; negative: none): bright and dark blobs that spread, drift and fade",
                                     min=-1.0, max=1e6)
    )
    splash_s: float = field(default=1.5, metadata=_meta("how long a splash lasts (s)", min=0.05, max=60.0))
    overlay: bool = field(
        default=False, metadata=_meta("burned-in overlays: a frame counter and a clock (top left, changing every frame) and a logo (bottom right)")
    )
    # --- the body wave -------------------------------------------------------------------------
    wave: str = field(
        default="travelling",
        metadata=_meta("body-wave model: standing y=P(x)sin(2 pi f t) (the paper) or travelling A(x)sin(kx-wt)",
                       choices=["standing", "travelling"]),
    )
    freq_hz: float = field(default=4.0, metadata=_meta("tail-beat frequency (Hz)", min=0.1, max=60.0))
    amplitude: float = field(
        default=0.1, metadata=_meta("tail-tip lateral amplitude while swimming (body lengths)", min=0.0, max=0.35)
    )
    wavelength: float = field(
        default=1.0, metadata=_meta("travelling wave: body-wave wavelength (body lengths)", min=0.2, max=10.0)
    )
    travelling_r: float = field(
        default=1.0, metadata=_meta("travelling wave: travelling part r, 0 standing to 1 travelling", min=0.0, max=1.0)
    )
    # --- swimming ------------------------------------------------------------------------------
    swim_speed: float = field(default=1.5, metadata=_meta("mean swimming speed during runs (body lengths/s)", min=0.0, max=20.0))
    turn_rate_hz: float = field(default=0.6, metadata=_meta("turns per second of swimming", min=0.0, max=10.0))
    turn_angle_deg: float = field(default=60.0, metadata=_meta("mean turn angle (degrees)", min=0.0, max=180.0))
    pause_rate_hz: float = field(default=0.2, metadata=_meta("pauses per second of swimming", min=0.0, max=10.0))
    pause_s: float = field(default=0.8, metadata=_meta("mean pause duration (s)", min=0.05, max=60.0))
    rest_at_s: float = field(
        default=6.0, metadata=_meta("start of the one long rest (s from the start; negative: none)", min=-1.0, max=1e6)
    )
    rest_s: float = field(default=3.0, metadata=_meta("duration of the long rest (s)", min=0.0, max=3600.0))
    burst_speed: float = field(default=0.0, metadata=_meta("speed of the burst runs (body lengths/s; 0: no bursts); vfish bench latency sets 8", min=0.0, max=20.0))
    panel_lag_ms: float = field(default=8.0, metadata=_meta("the simulated monitor's lag from the refresh to light on its photodiode (ms; vfish bench photon)", min=0.0, max=200.0))
    burst_share: float = field(default=0.4, metadata=_meta("share of the runs that are bursts at burst_speed", min=0.0, max=1.0))
    # --- a preference (sim/preference.py) ----------------------------------------------------------
    prefers: str = field(default="", metadata=_meta("the stimulus the sim fish prefers in `vfish trial --sim` (a protocol's stimulus name; empty: none)"))
    prefer_walls: str = field(
        default="", metadata=_meta("where the preferred stimulus is over time, \"T:WALL, ...\" (s from the camera's start; top, bottom, "
                                   "left, right or none); vfish trial --sim writes it from the protocol"))

    def __post_init__(self):
        if self.prefer_walls:
            from sim.preference import parse_walls

            parse_walls(self.prefer_walls)
