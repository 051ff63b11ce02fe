"""The display: a textured 3-D fish skinned to the N-bone chain, life-size on a monitor beside the tank.

Library (no GL side effects at import): :mod:`display.context` (the one context factory: glfw window
or headless EGL, :class:`~display.context.DisplayError`), :mod:`display.mesh` (the fish model from
profiles or silhouettes, fins), :mod:`display.skinning` (linear blend skinning, the numpy reference of
``shaders/fish.vert.glsl``), :mod:`display.camera` (the life-size perspective view),
:mod:`display.texture` (the shipped molly and other fish images), :mod:`display.scene`
(:class:`~display.scene.FishScene`), :mod:`display.timing` (the refresh instants,
:class:`~display.timing.RefreshClock`, and the latch lead, :class:`~display.timing.LatchTimer`),
:mod:`display.presenter` (the refresh loop: plan, latch late, draw, swap, stamp). The node:
:mod:`display.node` (``display.NAME``, one per monitor). Commands: ``vfish render``
(:mod:`display.cli`), ``vfish bench render`` (:mod:`display.bench`).
"""
