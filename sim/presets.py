"""Named scenes for ``vfish synth --preset NAME``: what labs film, each a set of ``[sim]`` values.

``default`` is the sim as ``vfish sim`` and the benches run it (every ``[sim]`` default). The others
change what the fish and the tank look like: adult and larval body shapes, opaque and clear caudal
fins, a bright fish on a dark tank, uneven light, reflections in the walls, moving water, a splash, a
long rest, burned-in overlays. Their events (a splash, the end of a rest) come early, so that a short
clip shows them too.
"""

from __future__ import annotations

import dataclasses

PRESETS = {
    "default": ("the sim's defaults (vfish sim and the benches)", {}),
    "adult": ("adult fish: broad, opaque caudal fin, dark body, uneven light, a dark object in the tank",
              {"body_width": 0.16, "fish_contrast": 0.8, "caudal_opacity": 1.0, "caudal_spread": 1.35, "fin_opacity": 0.5,
               "illumination_gradient": 0.35, "distractor_size": 0.35, "distractor_contrast": 1.0, "freq_hz": 3.0}),
    "larva": ("zebrafish larva: slender body, clear fins, fast tail beats in bouts",
              {"body_width": 0.09, "caudal_opacity": 0.15, "caudal_spread": 0.6, "fin_opacity": 0.1, "freq_hz": 12.0,
               "amplitude": 0.14, "swim_speed": 2.5, "pause_rate_hz": 0.8, "pause_s": 0.3}),
    "bright-fish": ("a bright fish on a dark tank (lit from above or the side)", {"polarity": "bright"}),
    "uneven-light": ("strong vignetting and a tilted light", {"illumination_gradient": 0.7, "background_level": 200.0}),
    "reflections": ("strong mirror images of the fish in the tank walls", {"reflection_strength": 0.8, "tank_margin": 0.12}),
    "flow": ("moving water: drifting caustic ripples over the whole tank", {"flow": 10.0, "flow_speed": 0.8}),
    "splash": ("a ball dropped in beside the fish: blobs that spread, drift and fade", {"splash_at_s": 0.3, "splash_s": 1.5}),
    "resting": ("the fish rests for 6 s from 0.3 s, then swims", {"rest_at_s": 0.3, "rest_s": 6.0}),
    "overlay": ("a frame counter and a clock burned into the top left, a logo bottom right", {"overlay": True}),
}


def names():
    """The preset names, ``default`` first."""
    return list(PRESETS)


def describe(name):
    """One line saying what a preset films."""
    return PRESETS[_check(name)][0]


def _check(name):
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r} (presets: {', '.join(PRESETS)})")
    return name


def apply(name, sim):
    """``sim`` (a :class:`sim.config.SimConfig`) with the preset's values.

    Raises
    ------
    ValueError
        An unknown preset, naming the known ones.
    """
    return dataclasses.replace(sim, **PRESETS[_check(name)][1])
