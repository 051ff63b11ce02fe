"""The animator: how the virtual fish swims and how it responds to the live one.

Library core (no sockets; the ``animator`` node in :mod:`animator.node` adapts it to the wire):

- Learning the swimming motion from a Poses CSV (``vfish learn``, :mod:`animator.cli`):
  :mod:`animator.extract` (the beat of every swimming stretch, turns included), :mod:`animator.bodyframe`
  (the fish's own frame and the slow component), :mod:`animator.phases` (tail beats, outgoing /
  returning phases), :mod:`animator.models` (the paper's standing model with its transitions, the
  travelling-wave complex-mode model), :mod:`animator.fit` (held-out R^2, the model chosen, the motion
  file), :mod:`animator.score` (what a fish's swimming measures, for a real fish and a virtual one),
  :mod:`animator.plots` (the figures). The result is a motion file (:mod:`rig.motion`).
- :mod:`animator.animate` (``vfish animate``): the virtual fish as a Poses CSV.
- :mod:`animator.generator`: the N-1 bends at any time for a speed and turn rate.
- :mod:`animator.behaviour`: :class:`~animator.behaviour.Animator`, the behaviours and their rules;
  :mod:`animator.calibration` (camera pixels -> tank mm -> display), :mod:`animator.playback`
  (a session's stimulus.csv replayed).
- :mod:`animator.bench`: the cost of ``on_pose`` + ``stimulus``.

Configuration: the ``[animator]`` section, :class:`animator.config.AnimatorConfig`.
"""
