"""The tracker: fish area -> contour -> vertices -> middle curve -> head/tail -> bones (the Virtual fish paper).

Library core, no sockets: :class:`tracker.pipeline.Tracker` (``track(frame) -> rig.poses.Pose``), one module
per step (:mod:`background`, :mod:`segment`, :mod:`vertices`, :mod:`midcurve`, :mod:`headtail`, :mod:`bones`,
:mod:`confidence`), the commands ``vfish track`` (:mod:`cli`), ``vfish eval`` (:mod:`evaluate`) and
``vfish bench track`` (:mod:`bench`). ``tracker/node.py`` adapts the Tracker to the wire.
"""
