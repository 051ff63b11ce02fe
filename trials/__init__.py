"""Trials: the protocol of a mate-choice test, its zones and the live fish's association time.

- :mod:`trials.protocol`: ``protocol.toml``, the schedule of sides across trials, a trial's timeline;
- :mod:`trials.zones`: zones of the tank floor in mm, and which a head point is in;
- :mod:`trials.scoring`: per phase and zone, time in zone, entries, distance, preference index;
- :mod:`trials.pictures`: the trial's picture (path over the tank with the zones, heat map);
- :mod:`trials.run`: one trial's record (its samples, switches, trials.csv, trial.json, the picture);
- :mod:`trials.node`: the ``trials`` node that carries a trial out; :mod:`trials.cli`: ``vfish trial``.
"""
