"""A refresh repaints only the fish's box now and at the last draw: the picture is a full redraw's, exactly.

Two scenes in one GL context, each on a framebuffer of its own: one repaints what changed (the
display's way, headless), the other paints the whole screen every time; after every step of a
sequence of stimuli (moves, bends, turns, depth, a jump, the screen's edges and beyond, a look
switch, blanks) their pictures are compared pixel for pixel.
"""

import dataclasses
import math

import cv2
import numpy as np
import pytest

from display import camera, skinning
from display.context import Surface
from display.fishbox import BOX_PAD_PX, union_box
from display.presenter import Presenter
from display.scene import FishScene
from display.timing import HeadlessClock

pytestmark = pytest.mark.gl

REST = {"x_mm": 0.0, "y_mm": 0.0, "depth_mm": 0.0, "heading": 0.0, "bends": [0.0] * 7}


def at(**kw):
    return dict(REST, **kw)


#: on the 100 x 56.25 mm test monitor (3.2 px/mm), a 40 mm fish
SEQUENCE = [
    ("rest", at()),
    ("the same again", at()),
    ("a small move", at(x_mm=1.3, y_mm=-0.7)),
    ("a bend", at(x_mm=1.3, y_mm=-0.7, bends=[0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6])),
    ("bent the other way", at(x_mm=2.0, bends=[-0.1, -0.2, -0.3, -0.3, -0.4, -0.5, -0.6])),
    ("a turn toward the viewer", at(x_mm=2.0, heading=-1.2)),
    ("a turn away, deeper", at(x_mm=3.0, heading=2.5, depth_mm=40.0)),
    ("a jump across the screen", at(x_mm=-30.0, y_mm=15.0, heading=math.pi)),
    ("half over the left edge", at(x_mm=-52.0, y_mm=15.0, heading=math.pi)),
    ("gone past the left edge", at(x_mm=-95.0, heading=math.pi)),
    ("still off the screen", at(x_mm=-90.0, heading=math.pi, bends=[0.2] * 7)),
    ("back over the top edge", at(x_mm=10.0, y_mm=28.0, heading=0.3)),
    ("the bottom-right corner", at(x_mm=48.0, y_mm=-27.0, heading=-0.5, bends=[0.3] * 7)),
    ("look: big and red", "look:big"),
    ("moving in the big look", at(x_mm=40.0, y_mm=-20.0, heading=-0.4, bends=[0.2] * 7)),
    ("blank", "blank"),
    ("blank again", "blank"),
    ("the fish again", at(x_mm=-5.0, y_mm=5.0, depth_mm=10.0, heading=0.8)),
    ("look: the display's own", "look:"),
    ("a last move", at(x_mm=-4.0, y_mm=5.5, depth_mm=10.0, heading=0.9, bends=[0.05] * 7)),
]


@pytest.fixture
def twin(gl_surface):
    """A second headless surface in the session's context: a framebuffer of the same size of its own."""
    ctx, size = gl_surface.ctx, gl_surface.size
    color = ctx.renderbuffer(size, components=4)
    depth = ctx.depth_renderbuffer(size)
    fbo = ctx.framebuffer(color_attachments=[color], depth_attachment=depth)
    yield Surface(ctx, fbo, size, "headless")
    gl_surface.fbo.use()  # not the framebuffer released next (moderngl would bind it again: GL_INVALID_OPERATION)
    for obj in (fbo, depth, color):
        obj.release()


def red_look(tmp_path) -> dict:
    red = np.zeros((40, 200, 4), np.uint8)
    red[..., 0], red[..., 3] = 255, 255
    cv2.imwrite(str(tmp_path / "red.png"), cv2.cvtColor(red, cv2.COLOR_RGBA2BGRA))
    return {"texture": str(tmp_path / "red.png"), "length_mm": 60.0}


def step(scene, what):
    if what == "blank":
        scene.draw_empty()
    elif isinstance(what, str):
        scene.set_look(what.split(":", 1)[1])
    else:
        scene.draw(what)


@pytest.mark.parametrize("background", ["colour", "image"])
def test_repainting_what_changed_gives_the_full_redraws_picture(gl_surface, twin, small_config, fish, tmp_path, background):
    config = small_config
    if background == "image":
        wall = np.zeros((90, 160, 3), np.uint8)
        wall[..., 0] = np.linspace(0, 255, 160)[None, :]  # a gradient: every column another colour
        wall[..., 1] = np.linspace(0, 255, 90)[:, None]
        cv2.imwrite(str(tmp_path / "wall.png"), wall)
        config = dataclasses.replace(small_config, background_image=str(tmp_path / "wall.png"))
    gl_surface.fbo.use()
    gl_surface.fbo.clear(1.0, 0.0, 1.0, 1.0, depth=0.0)  # whatever was there before: the first draw paints it all
    partial, full = FishScene(gl_surface, config, fish), FishScene(twin, config, fish)
    full.partial = False
    try:
        for scene in (partial, full):
            scene.load_look("big", red_look(tmp_path))
        repainted = []
        for name, what in SEQUENCE:
            for scene in (partial, full):
                step(scene, what)
            if isinstance(what, str) and what.startswith("look:"):
                continue  # a look shows from the next draw
            got, want = gl_surface.read_rgb(), twin.read_rgb()
            differ = np.argwhere((got != want).any(axis=2))
            assert differ.size == 0, f"{name}: {len(differ)} pixels differ from the full redraw, first at (row, col) {differ[0]}"
            repainted.append((name, partial.repainted))
    finally:
        partial.release()
        full.release()
    w, h = gl_surface.size
    boxes = dict(repainted)
    assert boxes["rest"] == (0, 0, w, h)  # the first draw: everything
    assert boxes["still off the screen"] is None  # nothing of it on the screen, then or now
    assert boxes["blank again"] is None  # the empty tank is there already
    assert boxes["a small move"] != (0, 0, w, h)
    area = (boxes["a small move"][2] - boxes["a small move"][0]) * (boxes["a small move"][3] - boxes["a small move"][1])
    assert area < 0.5 * w * h  # a 128 px fish on a 320x180 screen: far from all of it


def projected_vertices(scene, stimulus, size):
    """Every skinned vertex of the mesh (numpy skinning) in GL window pixels (rows from the bottom)."""
    m = scene.bone_matrices(stimulus)
    world = skinning.skin(scene.mesh.positions, scene.mesh.bone_ids, scene.mesh.weights, m)
    img = camera.project(world, scene.config, size)
    return img[:, 0] + 0.5, size[1] - (img[:, 1] + 0.5)


def test_the_box_holds_every_vertex_and_not_much_more(gl_surface, small_config, fish):
    """The box from the bones' rest boxes bounds the skinned mesh (numpy), for random stimuli, and is
    not much larger than the mesh's own box."""
    scene = FishScene(gl_surface, small_config, fish)
    big = (4000, 2250)  # a screen large enough that no box is clipped
    rng = np.random.default_rng(7)
    try:
        for _ in range(200):
            stim = at(x_mm=float(rng.uniform(-10, 10)), y_mm=float(rng.uniform(-5, 5)), depth_mm=float(rng.uniform(0, 60)),
                      heading=float(rng.uniform(-math.pi, math.pi)), bends=list(rng.uniform(-0.5, 0.5, 7)))
            x0, y0, x1, y1 = scene.box.pixels(scene.bone_matrices(stim), big)
            x, y = projected_vertices(scene, stim, big)
            assert x0 + BOX_PAD_PX <= x.min() and x.max() <= x1 - BOX_PAD_PX
            assert y0 + BOX_PAD_PX <= y.min() and y.max() <= y1 - BOX_PAD_PX
            # each bone's box is a rigid block of the body it moves, loosest seen end on or bent: about
            # 1.3 times the mesh's own box, at most 2.5 over these stimuli
            assert (x1 - x0) * (y1 - y0) <= 3.0 * (x.max() - x.min() + 2 * BOX_PAD_PX + 2) * (y.max() - y.min() + 2 * BOX_PAD_PX + 2)
    finally:
        scene.release()


def test_box_union_and_the_screens_edges(gl_surface, small_config, fish):
    assert union_box(None, None) is None
    assert union_box((1, 2, 3, 4), None) == (1, 2, 3, 4)
    assert union_box(None, (1, 2, 3, 4)) == (1, 2, 3, 4)
    assert union_box((1, 2, 3, 4), (0, 3, 2, 9)) == (0, 2, 3, 9)
    scene = FishScene(gl_surface, small_config, fish)
    try:
        w, h = gl_surface.size
        assert scene.box.pixels(scene.bone_matrices(at(x_mm=-95.0)), (w, h)) is None  # wholly off to the left
        x0, _, x1, _ = scene.box.pixels(scene.bone_matrices(at(x_mm=-50.0)), (w, h))
        assert x0 == 0 and 0 < x1 < w // 2  # half of it on the screen: the box stops at the edge
        # a fish reaching the camera's near plane cannot be boxed: the whole screen
        near = scene.box.pixels(scene.bone_matrices(at(heading=-math.pi / 2, depth_mm=0.0)), (w, h))
        far_cfg = dataclasses.replace(small_config, viewing_distance_mm=15.0)
    finally:
        scene.release()
    assert near != (0, 0, w, h)  # at the default viewing distance the fish is well behind the near plane
    close = FishScene(gl_surface, far_cfg, fish)
    try:
        assert close.box.pixels(close.bone_matrices(at(heading=-math.pi / 2)), (w, h)) == (0, 0, w, h)
    finally:
        close.release()


class FakeTime:
    def __init__(self):
        self.t = 10**12

    def clock(self):
        return self.t

    def sleep(self, seconds):
        self.t += int(round(seconds * 1e9))


def test_the_presenter_with_its_marker_shows_the_full_redraws_picture(gl_surface, twin, small_config, fish):
    """The display's refresh loop (marker on, over the fish's path): the same stimulus again draws
    nothing; every picture is the full redraw's."""
    config = dataclasses.replace(small_config, marker=True, marker_px=24, marker_corner="top-left")
    presenters = []
    for surface in (gl_surface, twin):
        ft = FakeTime()
        presenters.append(Presenter(config, fish, surface=surface, clock=HeadlessClock(60.0, clock=ft.clock), sleep=ft.sleep))
    presenters[1].scene.partial = False
    stimuli = [None, at(), None, at(x_mm=-40.0, y_mm=22.0, heading=0.5), at(x_mm=-42.0, y_mm=23.0, heading=0.7),
               {"blank": True}, None, at(x_mm=-44.0, y_mm=21.0, bends=[0.3] * 7), None]
    draws = []
    for method in ("draw", "draw_empty"):
        inner = getattr(presenters[0].scene, method)
        setattr(presenters[0].scene, method, lambda *a, inner=inner, **kw: (draws.append(1), inner(*a, **kw)))
    try:
        for p in presenters:
            p.warm_up()
        for i, stim in enumerate(stimuli):
            before = len(draws)
            shown = []
            for p in presenters:
                p.wait_for_latch()
                shown.append(p.show(dict(stim) if stim is not None else None))
            assert shown[0].marker == shown[1].marker
            np.testing.assert_array_equal(gl_surface.read_rgb(), twin.read_rgb(), err_msg=f"refresh {i}: {stim}")
            assert len(draws) - before == (stim is not None or i == 0)  # after warm_up, the marker is to draw
            if i == 0:
                assert (gl_surface.read_rgb()[:24, :24] == 0).all()  # the marker, black, from the first refresh
    finally:
        for p in presenters:
            p.scene.release()


def test_a_window_repaints_the_whole_screen_at_every_draw(gl_surface, small_config, fish):
    """A window's back buffer is undefined after a swap: nothing of the last picture can be kept."""
    as_window = Surface(gl_surface.ctx, gl_surface.fbo, gl_surface.size, "window")
    scene = FishScene(as_window, small_config, fish)
    try:
        assert scene.partial is False
        for x in (0.0, 0.5, 1.0):
            scene.draw(at(x_mm=x))
            assert scene.repainted == (0, 0, *gl_surface.size)
    finally:
        scene.release()
