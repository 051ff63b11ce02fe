"""[display]: the monitor, the view into the virtual tank, the fish's look and its mesh.

Lengths on the monitor and in the virtual tank are millimetres; profile and fin sizes are fractions of
the body length (``[fish] length_mm``), so one profile fits any fish size. Colours are linear RGB in
[0, 1]. The defaults are a 24-inch 16:9 monitor at 1920x1080 and a molly-like fish.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from rig.config import meta as _meta


#: the default side and top profile of the body (molly-like), in body lengths from the snout
DEFAULT_STATIONS = [0.0, 0.012, 0.04, 0.09, 0.16, 0.25, 0.35, 0.45, 0.55, 0.64, 0.72, 0.78]
DEFAULT_TOP = [0.0, 0.022, 0.045, 0.072, 0.097, 0.113, 0.117, 0.108, 0.090, 0.072, 0.058, 0.050]
DEFAULT_BOTTOM = [0.0, 0.020, 0.040, 0.064, 0.088, 0.108, 0.114, 0.104, 0.082, 0.062, 0.050, 0.044]
DEFAULT_WIDTH = [0.0, 0.020, 0.038, 0.054, 0.064, 0.068, 0.066, 0.058, 0.045, 0.032, 0.020, 0.012]


@dataclass
class DisplayConfig:
    """[display]: the monitor, the view into the virtual tank, the fish's look and its mesh."""

    #: keys that went, and what a config that still has one is told; the fields stay, set by the
    #: display node from calibration.toml (one setting per quantity: the rig's millimetres are its)
    REMOVED = dict.fromkeys(("width_mm", "height_mm"), "removed: the visible picture's size is calibration.toml "
                            "[display.NAME] width_mm and height_mm (vfish calibrate display NAME)")

    # --- the monitor and the window
    mode: str = field(default="window", metadata=_meta("window (glfw, on the rig) or headless (EGL, tests and CI)", choices=["window", "headless"]))
    monitor: int = field(default=0, metadata=_meta("which monitor the window goes fullscreen on (glfw order)", min=0, max=16))
    fullscreen: bool = field(default=True, metadata=_meta("fullscreen on the chosen monitor (window mode)"))
    vsync: bool = field(default=True, metadata=_meta("swap once per refresh (window mode)"))
    width_px: int = field(default=1920, metadata=_meta("monitor resolution, horizontal (pixels): the headless size; a fullscreen window takes the monitor's own mode", min=16, max=16384))
    height_px: int = field(default=1080, metadata=_meta("monitor resolution, vertical (pixels): the headless size; a fullscreen window takes the monitor's own mode", min=16, max=16384))
    width_mm: float = field(default=531.3, metadata=_meta("visible width of the monitor's picture (mm); 531.3 is a 24-inch 16:9", min=10.0, max=10000.0))
    height_mm: float = field(default=298.9, metadata=_meta("visible height of the monitor's picture (mm); 298.9 is a 24-inch 16:9", min=10.0, max=10000.0))
    refresh_hz: float = field(default=60.0, metadata=_meta("refresh rate headless (Hz); a window paces on its monitor's mode and measured swaps", min=1.0, max=1000.0))
    latch_margin_ms: float = field(default=1.0, metadata=_meta("least margin between the finish of a render and its refresh (ms): the display latches the newest stimulus render p99 + margin before each refresh, the margin growing by itself after a missed refresh", min=0.0, max=100.0))
    # --- the photodiode marker (vfish bench photon)
    marker: bool = field(default=False, metadata=_meta("draw a square in a corner that turns white and black in turn with each new stimulus, for a photodiode (vfish bench photon)"))
    marker_px: int = field(default=32, metadata=_meta("side of the photodiode marker (pixels)", min=1, max=4096))
    marker_corner: str = field(default="bottom-left", metadata=_meta("corner of the photodiode marker", choices=["top-left", "top-right", "bottom-left", "bottom-right"]))
    # --- the view
    viewing_distance_mm: float = field(default=250.0, metadata=_meta("distance of the perspective camera (the live fish's eye) in front of the glass (mm)", min=10.0, max=10000.0))
    tank_depth_mm: float = field(default=1000.0, metadata=_meta("how deep the virtual tank reaches behind the glass (far plane, mm)", min=10.0, max=100000.0))
    background_color: list[float] = field(default_factory=lambda: [0.80, 0.84, 0.82], metadata=_meta("background colour (RGB, 0-1), like the tank's back wall", min=0.0, max=1.0))
    background_image: str = field(default="", metadata=_meta("image file shown behind the fish instead of the colour (empty: colour)"))
    water_color: list[float] = field(default_factory=lambda: [0.78, 0.83, 0.82], metadata=_meta("colour the fish fades toward with depth (RGB, 0-1)", min=0.0, max=1.0))
    water_fade_per_mm: float = field(default=0.0006, metadata=_meta("fraction of the fish's colour lost to the water per mm of depth", min=0.0, max=1.0))
    light_dir: list[float] = field(default_factory=lambda: [0.1, 0.8, 0.6], metadata=_meta("direction toward the light (x right, y up, z toward the viewer); tanks are lit from above"))
    ambient: float = field(default=0.55, metadata=_meta("ambient light (0-1)", min=0.0, max=1.0))
    diffuse: float = field(default=0.55, metadata=_meta("diffuse light (0-1)", min=0.0, max=2.0))
    specular: float = field(default=0.12, metadata=_meta("specular highlight strength (0-1)", min=0.0, max=1.0))
    # --- the look
    texture: str = field(default="", metadata=_meta("side-view fish image (PNG), cropped to the fish, snout at the left edge (empty: the shipped molly)"))
    snout_side: str = field(default="left", metadata=_meta("which edge of the texture and silhouette images the snout is at (right: they are mirrored on loading)", choices=["left", "right"]))
    fin_alpha: bool = field(default=True, metadata=_meta("cut fins where the texture's alpha is below 0.5 (fish images with transparency)"))
    # --- the body profile (body lengths from the snout); or silhouette images
    side_silhouette: str = field(default="", metadata=_meta("side-view silhouette PNG of the body without fins, snout left (empty: the profile lists below)"))
    top_silhouette: str = field(default="", metadata=_meta("top-view silhouette PNG of the body without fins, snout left (empty: the width list below)"))
    stations: list[float] = field(default_factory=lambda: list(DEFAULT_STATIONS), metadata=_meta("body stations, snout (0) to the caudal peduncle (body lengths)", min=0.0, max=1.0))
    profile_top: list[float] = field(default_factory=lambda: list(DEFAULT_TOP), metadata=_meta("back above the body axis at each station (body lengths)", min=0.0, max=1.0))
    profile_bottom: list[float] = field(default_factory=lambda: list(DEFAULT_BOTTOM), metadata=_meta("belly below the body axis at each station (body lengths)", min=0.0, max=1.0))
    profile_width: list[float] = field(default_factory=lambda: list(DEFAULT_WIDTH), metadata=_meta("half-width of the body at each station (body lengths)", min=0.0, max=1.0))
    section_exponent: float = field(default=2.4, metadata=_meta("superellipse exponent of the cross-section (2: ellipse; larger: fuller)", min=1.0, max=8.0))
    # --- fins (body lengths)
    caudal_height: float = field(default=0.15, metadata=_meta("half-height of the caudal fin at its widest", min=0.0, max=1.0))
    dorsal_start: float = field(default=0.30, metadata=_meta("where the dorsal fin begins", min=0.0, max=1.0))
    dorsal_end: float = field(default=0.64, metadata=_meta("where the dorsal fin ends", min=0.0, max=1.0))
    dorsal_height: float = field(default=0.11, metadata=_meta("height of the dorsal fin above the back", min=0.0, max=1.0))
    anal_start: float = field(default=0.50, metadata=_meta("where the anal fin begins", min=0.0, max=1.0))
    anal_end: float = field(default=0.64, metadata=_meta("where the anal fin ends", min=0.0, max=1.0))
    anal_height: float = field(default=0.07, metadata=_meta("depth of the anal fin below the belly", min=0.0, max=1.0))
    pectoral_at: float = field(default=0.24, metadata=_meta("where the pectoral fins are rooted", min=0.0, max=1.0))
    pectoral_length: float = field(default=0.12, metadata=_meta("length of a pectoral fin", min=0.0, max=1.0))
    pectoral_width: float = field(default=0.055, metadata=_meta("width of a pectoral fin at its root", min=0.0, max=1.0))
    # --- mesh and skinning
    rings: int = field(default=64, metadata=_meta("cross-sections along the body", min=8, max=1000))
    around: int = field(default=24, metadata=_meta("vertices around each cross-section", min=6, max=256))
    fin_segments: int = field(default=24, metadata=_meta("grid columns along each fin", min=2, max=256))
    skin_sigma: float = field(default=0.6, metadata=_meta("width of a bone's skin weight falloff along the axis (bone lengths)", min=0.05, max=4.0))

    def __post_init__(self):
        n = len(self.stations)
        for name in ("profile_top", "profile_bottom", "profile_width"):
            if len(getattr(self, name)) != n:
                raise ValueError(f"{name}: expected {n} values (one per station), got {len(getattr(self, name))}")
        if n < 3:
            raise ValueError(f"stations: expected at least 3 stations, got {n}")
        if self.stations[0] != 0.0 or any(b <= a for a, b in zip(self.stations, self.stations[1:])):
            raise ValueError("stations: expected increasing values starting at 0.0")
        if self.stations[-1] >= 0.98:
            raise ValueError(f"stations: the last station (caudal peduncle) must lie before 0.98, got {self.stations[-1]}")
        for name in ("background_color", "water_color"):
            if len(getattr(self, name)) != 3:
                raise ValueError(f"{name}: expected 3 values (r, g, b), got {len(getattr(self, name))}")
        if len(self.light_dir) != 3 or sum(v * v for v in self.light_dir) == 0:
            raise ValueError("light_dir: expected 3 values, not all zero")
        if self.dorsal_end <= self.dorsal_start:
            raise ValueError("dorsal_end: expected a value after dorsal_start")
        if self.anal_end <= self.anal_start:
            raise ValueError("anal_end: expected a value after anal_start")

    @property
    def size(self) -> tuple[int, int]:
        """Monitor resolution (width, height) in pixels."""
        return (int(self.width_px), int(self.height_px))

    @property
    def screen_mm(self) -> tuple[float, float]:
        """Visible picture (width, height) in mm."""
        return (float(self.width_mm), float(self.height_mm))
