"""[animator]: settings of the animator: learning the motion model, the generator, the camera-to-tank
calibration, and the behaviours with their rules and limits."""

from __future__ import annotations

from dataclasses import dataclass, field

from rig.config import meta as _meta

BEHAVIOURS = ["cruise", "approach", "follow", "court", "avoid", "playback", "static", "hover"]


@dataclass
class AnimatorConfig:
    """[animator]: settings of the animator."""

    #: keys that went, and what a config that still has one is told
    REMOVED = {
        "body_frame": "removed: the body frame follows the swimming course on every stretch",
        "run_residual_bl": "removed: every swimming stretch is learned from, turns included",
        "run_min_distance_bl": "removed: every swimming stretch is learned from, swimming in place included",
        "run_max_turn_rad": "removed: every swimming stretch is learned from, turns included",
        "run_max_curl_rad": "removed: a turn's curvature is taken out as the slow component",
        "run_min_beats": "renamed: min_beats",
        "run_min_amplitude_bl": "renamed: min_amplitude_bl",
        # one setting per quantity: the rig's millimetres are calibration.toml's (rig.calibration); the
        # fields below stay, set by the animator node from it
        **dict.fromkeys(("mm_per_px", "origin_x_px", "origin_y_px"),
                        "removed: camera pixels -> tank mm come from calibration.toml [camera] homography "
                        "(vfish calibrate camera; the sim writes its own)"),
        **dict.fromkeys(("glass_x_mm", "glass_y_mm", "glass_angle_rad"),
                        "removed: where a display stands is calibration.toml [display.NAME] wall and offset_mm "
                        "(vfish calibrate display NAME)"),
        "screen_width_mm": "removed: the screen's visible width is calibration.toml [display.NAME] width_mm (vfish calibrate display NAME)",
    }

    # --- motion model and generator
    motion_file: str = field(
        default="", metadata=_meta("motion file from `vfish learn` (empty: the built-in travelling-wave motion)")
    )
    generator: str = field(
        default="auto",
        metadata=_meta(
            "which fitted model `vfish learn` bakes into the motion file (auto: the better held-out R^2)",
            choices=["auto", "standing", "travelling"],
        ),
    )
    degree: int = field(
        default=0, metadata=_meta("polynomial degree of P(x) and A(x) (0: chosen by cross-validation)", min=0, max=8)
    )
    max_degree: int = field(default=5, metadata=_meta("highest degree tried by cross-validation", min=1, max=8))
    folds: int = field(default=5, metadata=_meta("cross-validation folds (held-out whole beats)", min=2, max=20))
    phases: int = field(default=64, metadata=_meta("phases per beat in the motion file's table", min=8, max=1024))
    transition: float = field(
        default=0.08,
        metadata=_meta("half-width of the phase transitions, averaged then mean values (beats)", min=0.0, max=0.12),
    )
    min_amplitude_bl: float = field(
        default=0.02,
        metadata=_meta("swimming: min tail-beat amplitude over a beat (body lengths); weaker stretches are rests or glides", min=0.0, max=1.0),
    )
    min_beats: float = field(default=2.0, metadata=_meta("swimming: min length of a stretch in tail beats", min=1.0, max=1000.0))
    min_confidence: float = field(default=0.5, metadata=_meta("poses below this confidence are ignored", min=0.0, max=1.0))
    stride_bl: float = field(
        default=0.0,
        metadata=_meta("distance swum per tail beat (body lengths; 0: learned, else 0.7): speed = f * stride * L", min=0.0, max=5.0),
    )
    min_freq_hz: float = field(default=0.5, metadata=_meta("lowest tail-beat frequency when swimming (Hz)", min=0.01, max=200.0))
    max_freq_hz: float = field(default=60.0, metadata=_meta("highest tail-beat frequency (Hz)", min=0.1, max=500.0))
    full_amplitude_bl_s: float = field(
        default=0.0,
        metadata=_meta("speed at which the beat reaches the model's full amplitude (body lengths/s; 0: the model's speed)", min=0.0, max=100.0),
    )
    idle_freq_hz: float = field(default=1.0, metadata=_meta("tail-beat frequency of the idle motion when hovering (Hz)", min=0.0, max=50.0))
    idle_amplitude: float = field(default=0.15, metadata=_meta("amplitude of the idle motion, a fraction of the model's", min=0.0, max=1.0))
    turn_gain_s: float = field(
        default=0.3, metadata=_meta("total body curvature per turn rate (rad per rad/s), spread over the joints", min=0.0, max=10.0)
    )
    max_turn_bend_rad: float = field(default=1.2, metadata=_meta("limit of the total body curvature of a turn (rad)", min=0.0, max=6.3))
    smooth_s: float = field(
        default=0.15, metadata=_meta("time constant of frequency/amplitude changes (s)", min=0.0, max=10.0)
    )

    # --- calibration (not config keys: set from calibration.toml by the animator node, see REMOVED)
    mm_per_px: float = field(default=0.2, metadata=_meta("camera scale (tank mm per pixel); 0.2 fits the sim (a 40 mm fish is 200 px)", min=1e-6, max=1e6))
    origin_x_px: float = field(default=0.0, metadata=_meta("camera pixel x of the tank origin", min=-1e6, max=1e6))
    origin_y_px: float = field(default=0.0, metadata=_meta("camera pixel y of the tank origin", min=-1e6, max=1e6))
    glass_x_mm: float = field(default=128.0, metadata=_meta("tank x of the point of the glass in front of the screen centre (mm); 128 is the middle of the sim's top wall", min=-1e6, max=1e6))
    glass_y_mm: float = field(default=0.0, metadata=_meta("tank y of the point of the glass in front of the screen centre (mm)", min=-1e6, max=1e6))
    glass_angle_rad: float = field(
        default=0.0,
        metadata=_meta("tank direction of the display's +x (rad, atan2 in tank axes); the live fish's side of the glass is (-sin a, cos a): tank +y when 0", min=-7.0, max=7.0),
    )

    # --- the virtual fish's world and limits
    screen_width_mm: float = field(default=500.0, metadata=_meta("visible screen width (mm)", min=1.0, max=10000.0))
    swim_y_mm: float = field(default=0.0, metadata=_meta("height of the virtual fish on the screen (mm, from the centre, up)", min=-5000.0, max=5000.0))
    margin_mm: float = field(default=30.0, metadata=_meta("keep the virtual fish's centre this far from the screen edges (mm)", min=0.0, max=5000.0))
    min_depth_mm: float = field(default=5.0, metadata=_meta("nearest depth behind the glass (mm)", min=0.0, max=5000.0))
    max_depth_mm: float = field(default=150.0, metadata=_meta("farthest depth behind the glass (mm)", min=0.0, max=5000.0))
    cruise_depth_mm: float = field(default=40.0, metadata=_meta("depth of cruise, follow and court (mm)", min=0.0, max=5000.0))
    max_speed_bl_s: float = field(default=4.0, metadata=_meta("speed limit (body lengths/s)", min=0.0, max=100.0))
    cruise_speed_bl_s: float = field(default=1.5, metadata=_meta("cruise speed (body lengths/s)", min=0.0, max=100.0))
    max_accel_bl_s2: float = field(default=8.0, metadata=_meta("acceleration limit (body lengths/s^2)", min=0.01, max=1000.0))
    max_turn_rate_rad_s: float = field(default=4.0, metadata=_meta("turn-rate limit (rad/s)", min=0.01, max=100.0))
    arrive_mm: float = field(default=20.0, metadata=_meta("approach/follow slow down within this distance of the target (mm)", min=0.1, max=5000.0))
    court_span_mm: float = field(default=40.0, metadata=_meta("court: half-width of the back-and-forth display in front of the live fish (mm)", min=0.0, max=5000.0))
    court_amplitude: float = field(default=1.5, metadata=_meta("court: amplitude gain of the display motion", min=0.0, max=5.0))
    avoid_distance_mm: float = field(default=150.0, metadata=_meta("avoid: keep at least this far along the glass from the live fish (mm)", min=0.0, max=10000.0))

    # --- behaviours and rules
    behaviour: str = field(default="cruise", metadata=_meta("behaviour at start", choices=BEHAVIOURS))
    rules: bool = field(default=False, metadata=_meta("switch behaviours by the rules below (a manual switch turns them off)"))
    near_mm: float = field(default=60.0, metadata=_meta("rules: the live fish is near when this close to the glass (mm)", min=0.0, max=10000.0))
    near_behaviour: str = field(default="court", metadata=_meta("rules: behaviour while the live fish is near", choices=BEHAVIOURS))
    far_behaviour: str = field(default="approach", metadata=_meta("rules: behaviour while the live fish is far", choices=BEHAVIOURS))
    lost_behaviour: str = field(default="cruise", metadata=_meta("rules: behaviour while the live fish is lost", choices=BEHAVIOURS))
    lost_after_s: float = field(default=1.0, metadata=_meta("the live fish counts as lost after this long without a good pose (s)", min=0.0, max=3600.0))
    predict: bool = field(default=True, metadata=_meta("respond to the live fish predicted to the instant the picture reaches the screen (false: to its newest pose)"))
    predict_window_s: float = field(default=0.045, metadata=_meta("prediction: poses of the last this long are fitted (s)", min=0.005, max=2.0))
    predict_degree: int = field(default=2, metadata=_meta("prediction: degree of the fit of the head position in time (1: constant velocity, 2: constant acceleration)", min=0, max=3))
    predict_max_s: float = field(default=0.1, metadata=_meta("prediction: extrapolate at most this far past the newest pose (s)", min=0.0, max=1.0))
    publish_lead_ms: float = field(default=0.8, metadata=_meta("publish each display's stimulus this long before the display latches it (ms)", min=0.05, max=1.0))
    pose_smooth_s: float = field(default=0.1, metadata=_meta("time constant of the live fish's smoothed position (s)", min=0.0, max=10.0))
    playback_session: str = field(default="", metadata=_meta("playback: session folder whose stimulus.csv is replayed"))
    playback_loop: bool = field(default=True, metadata=_meta("playback: start again at the end"))

    def __post_init__(self):
        if self.min_depth_mm > self.max_depth_mm:
            raise ValueError("min_depth_mm: expected <= max_depth_mm")
        if self.min_freq_hz > self.max_freq_hz:
            raise ValueError("min_freq_hz: expected <= max_freq_hz")
        if not self.playback_session:
            if self.behaviour == "playback":
                raise ValueError("behaviour: 'playback' needs playback_session (a session folder)")
            if self.rules:
                for key in ("near_behaviour", "far_behaviour", "lost_behaviour"):
                    if getattr(self, key) == "playback":
                        raise ValueError(f"{key}: 'playback' needs playback_session (a session folder)")
