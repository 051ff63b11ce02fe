"""The virtual tank as the live fish sees it: a textured, skinned fish on the N-bone chain, a background.

Small classes per GPU role, after moderngl's examples: :class:`BoneBlock` (the uniform block of bone
matrices, explicit binding), :class:`FishMaterial` (program, texture, light), :class:`FishGeometry`
(vertex and index buffers, explicit formats), :class:`Background` (a colour or an image),
:class:`FishLook` (one look: its texture and the body length it draws) and :class:`FishScene`, which
draws one stimulus in its current look. Looks (:mod:`display.texture`) are loaded once each: read
and tinted without GL (:func:`prepare_look`, which the display node runs off its refresh loop), then
uploaded (:meth:`FishScene.add_look`); they are switched between refreshes (:meth:`FishScene.set_look`).
The display's own look is ``""``. Frames and angles: :mod:`display.skinning`; the view:
:mod:`display.camera`. GLSL lives in ``display/shaders/*.glsl``, loaded by package-relative path.

A headless framebuffer keeps its picture between draws, so :meth:`FishScene.draw` repaints (clear,
background, fish; scissor test) only the screen box of the fish now and of the fish it drew last
(:class:`display.fishbox.FishBox`): at 960x540 that is a few % of the pixels, and filling pixels is what llvmpipe's
render costs. The picture is the one a full redraw gives, pixel for pixel (rasterisation and shading
are per pixel; the scissor only drops fragments). A window's back buffer is undefined after a swap:
there, and after a look switch or anything else the scene did not draw itself, it draws it all.
"""

from __future__ import annotations

from importlib import resources

import numpy as np

from display import camera, skinning
from display.fishbox import FishBox, union_box
from display.mesh import FishMesh, build_mesh
from display.texture import check_look, look_image, read_image, texture_for

#: the uniform block binding of the bone matrices (``layout(std140, binding = 0) uniform Bones``)
BONES_BINDING = 0
#: the vertex buffer format of :class:`FishGeometry`, matching the ``layout(location=N)`` inputs
FISH_FORMAT = "3f 3f 2f 4i 4f 1f"
FISH_ATTRIBUTES = ("in_position", "in_normal", "in_uv", "in_bones", "in_weights", "in_fin")
_VERTEX_DTYPE = np.dtype(
    [
        ("position", "<f4", 3),
        ("normal", "<f4", 3),
        ("uv", "<f4", 2),
        ("bones", "<i4", 4),
        ("weights", "<f4", 4),
        ("fin", "<f4"),
    ]
)


def shader_source(name: str) -> str:
    """Text of ``display/shaders/NAME`` (package-relative)."""
    return (resources.files("display") / "shaders" / name).read_text(encoding="utf-8")


def _texture(ctx, rgba: np.ndarray, mipmaps: bool = True):
    """An RGBA8 texture from an image (row 0 at the top), so that v = 1 samples the top row."""
    img = np.ascontiguousarray(rgba[::-1])
    tex = ctx.texture((img.shape[1], img.shape[0]), 4, img.tobytes(), alignment=1)
    tex.repeat_x = tex.repeat_y = False
    if mipmaps:
        tex.build_mipmaps()
        tex.filter = (ctx.LINEAR_MIPMAP_LINEAR, ctx.LINEAR)
    else:
        tex.filter = (ctx.LINEAR, ctx.LINEAR)
    return tex


class BoneBlock:
    """The uniform block ``Bones`` of ``MAX_BONES`` mat4, bound at :data:`BONES_BINDING`."""

    def __init__(self, ctx, max_bones: int = skinning.MAX_BONES):
        self.max_bones = int(max_bones)
        self.buffer = ctx.buffer(reserve=self.max_bones * 64)
        self.buffer.bind_to_uniform_block(BONES_BINDING)

    def write(self, matrices: np.ndarray) -> None:
        """Upload (N, 4, 4) world-from-rest matrices (column vectors) into the block's first N slots."""
        m = np.asarray(matrices, dtype=np.float32)
        if m.ndim != 3 or m.shape[1:] != (4, 4) or not 1 <= m.shape[0] <= self.max_bones:
            raise ValueError(f"matrices must have shape (N, 4, 4) with 1 <= N <= {self.max_bones}, got {m.shape}")
        # std140 mat4 is column-major: the transpose of numpy's row-major layout
        self.buffer.write(np.ascontiguousarray(m.transpose(0, 2, 1)).tobytes())

    def bind(self) -> None:
        self.buffer.bind_to_uniform_block(BONES_BINDING)

    def release(self) -> None:
        self.buffer.release()


class FishMaterial:
    """The fish's program (``fish.vert.glsl``, ``fish.frag.glsl``), texture and lighting uniforms."""

    def __init__(self, ctx, config, texture_rgba: np.ndarray):
        self.program = ctx.program(
            vertex_shader=shader_source("fish.vert.glsl"), fragment_shader=shader_source("fish.frag.glsl")
        )
        block = self.program["Bones"]
        if block.binding != BONES_BINDING:
            raise RuntimeError(f"fish.vert.glsl binds Bones at {block.binding}, expected {BONES_BINDING}")
        self.texture = _texture(ctx, texture_rgba)
        self.texture_size = (int(texture_rgba.shape[1]), int(texture_rgba.shape[0]))
        p = self.program
        p["u_texture"].value = 0
        light = np.asarray(config.light_dir, dtype=float)
        p["u_light_dir"].value = tuple(light / np.linalg.norm(light))
        p["u_eye"].value = tuple(camera.eye_position(config))
        p["u_ambient"].value = float(config.ambient)
        p["u_diffuse"].value = float(config.diffuse)
        p["u_specular"].value = float(config.specular)
        p["u_water"].value = tuple(float(v) for v in config.water_color)
        p["u_fade_per_mm"].value = float(config.water_fade_per_mm)
        p["u_fin_alpha"].value = bool(config.fin_alpha)
        p["u_view_proj"].write(np.ascontiguousarray(camera.view_projection(config).T, dtype=np.float32).tobytes())

    def use(self) -> None:
        self.texture.use(location=0)

    def release(self) -> None:
        self.texture.release()
        self.program.release()


def vertex_data(mesh: FishMesh) -> np.ndarray:
    """The interleaved vertex records of a mesh in :data:`FISH_FORMAT`, a structured array of shape (V,)."""
    data = np.zeros(mesh.n_vertices, dtype=_VERTEX_DTYPE)
    data["position"] = mesh.positions
    data["normal"] = mesh.normals
    data["uv"] = mesh.uvs
    data["bones"] = mesh.bone_ids
    data["weights"] = mesh.weights
    data["fin"] = mesh.fin
    return data


class FishGeometry:
    """Vertex and index buffers of a fish mesh and the vertex array that feeds ``program``."""

    def __init__(self, ctx, mesh: FishMesh, program):
        self.vbo = ctx.buffer(vertex_data(mesh).tobytes())
        self.ibo = ctx.buffer(np.ascontiguousarray(mesh.indices, dtype=np.uint32).tobytes())
        self.vao = ctx.vertex_array(program, [(self.vbo, FISH_FORMAT, *FISH_ATTRIBUTES)], index_buffer=self.ibo, index_element_size=4)

    def render(self) -> None:
        self.vao.render()

    def release(self) -> None:
        for obj in (self.vao, self.ibo, self.vbo):
            obj.release()


class Background:
    """The tank's back wall: a clear colour, or an image stretched over the visible screen."""

    def __init__(self, ctx, config):
        self.ctx = ctx
        self.color = tuple(float(v) for v in config.background_color)
        self.program = self.vao = self.texture = None
        if config.background_image:
            rgba = read_image(config.background_image, "background")
            self.program = ctx.program(
                vertex_shader=shader_source("background.vert.glsl"),
                fragment_shader=shader_source("background.frag.glsl"),
            )
            self.program["u_image"].value = 1
            self.texture = _texture(ctx, rgba, mipmaps=False)
            self.vao = ctx.vertex_array(self.program, [])

    def draw(self, fbo) -> None:
        """Clear ``fbo`` (colour and depth) and paint the image, if any, behind everything."""
        fbo.clear(*self.color, 1.0, depth=1.0)
        if self.vao is not None:
            self.ctx.disable(self.ctx.DEPTH_TEST)
            self.texture.use(location=1)
            self.vao.render(self.ctx.TRIANGLES, vertices=3)

    def release(self) -> None:
        for obj in (self.vao, self.texture, self.program):
            if obj is not None:
                obj.release()


class PreparedLook:
    """A look read and tinted, not on the GPU yet (:func:`prepare_look`): ``rgba`` (h, w, 4) uint8, row 0
    at the top; ``scale`` the body length it draws over ``[fish] length_mm``."""

    def __init__(self, name: str, spec: dict, rgba: np.ndarray, scale: float):
        self.name, self.spec, self.rgba, self.scale = name, spec, rgba, float(scale)


def prepare_look(config, fish, name: str, spec: dict) -> PreparedLook:
    """The CPU half of loading look ``name`` (:func:`display.texture.check_look`) for a display with
    ``config`` and the rig's ``fish``: no GL, so it can run in another thread.

    Raises
    ------
    ValueError
        A look's key is wrong, or no name.
    display.texture.TextureError
        Its image cannot be read (naming the file).
    """
    if not isinstance(name, str) or not name:
        raise ValueError(f"a look needs a name, got {name!r}")
    look = check_look(spec)
    scale = look["length_mm"] / float(fish.length_mm) if look["length_mm"] else 1.0
    return PreparedLook(name, look, look_image(config, look), scale)


class FishLook:
    """One look of the fish, on the GPU: its texture and ``scale``, the body length it draws over
    ``[fish] length_mm`` (the mesh and the bone chain are scaled about the snout)."""

    def __init__(self, name: str, spec, texture, size: tuple, scale: float = 1.0, owned: bool = True):
        self.name, self.spec, self.texture, self.size, self.scale = name, spec, texture, tuple(size), float(scale)
        self._owned = owned  # the display's own look's texture is the material's

    def release(self) -> None:
        if self._owned:
            self.texture.release()


class FishScene:
    """The virtual fish in its tank, drawn into a surface's framebuffer.

    Parameters
    ----------
    surface : display.context.Surface
        Where to draw (``surface.ctx``, ``surface.fbo``).
    config : display.config.DisplayConfig
        Monitor size (life-size), viewing distance, look, profile, mesh resolution.
    fish : rig.config.FishConfig
        Body length (mm) and the N bones.

    Notes
    -----
    The stimulus (see :meth:`draw`) is in display coordinates (ARCHITECTURE.md): ``x_mm`` right and
    ``y_mm`` up from the centre of the visible screen, ``depth_mm`` >= 0 behind the glass, at the middle
    of the body axis; ``heading`` 0 swims toward +x, +pi/2 away from the viewer; ``bends`` N-1 rad.
    """

    def __init__(self, surface, config, fish):
        self.surface = surface
        self.ctx = surface.ctx
        self.config = config
        self.fish = fish
        self.fractions = np.asarray(fish.fractions, dtype=float)
        if self.fractions.size > skinning.MAX_BONES:
            raise ValueError(f"fish.n_bones must be <= {skinning.MAX_BONES}, got {self.fractions.size}")
        self.mesh = build_mesh(config, fish)
        texture = texture_for(config)
        self.bones = BoneBlock(self.ctx)
        self.material = FishMaterial(self.ctx, config, texture)
        self.geometry = FishGeometry(self.ctx, self.mesh, self.material.program)
        self.background = Background(self.ctx, config)
        self.texture_size = self.material.texture_size
        self.last_matrices = None
        self.box = FishBox(self.mesh, camera.view_projection(config), camera.NEAR_FRACTION * config.viewing_distance_mm)
        #: repaint only what changed (headless); False: every draw paints the whole screen
        self.partial = surface.mode == "headless"
        #: the box the latest draw repainted (GL pixels, see :meth:`FishBox.pixels`), None: nothing
        self.repainted = None
        self._fish_at = None  # the box of the fish in the picture (None: no fish on the screen)
        self._painted = None  # the surface size when this scene painted the whole picture, None: not yet
        self.looks = {"": FishLook("", None, self.material.texture, self.texture_size, owned=False)}
        self.look = ""  # the look drawn: "" the display's own

    def has_look(self, name: str, spec: dict) -> bool:
        """Whether look ``name`` is loaded as ``spec`` says (checked: :func:`display.texture.check_look`)."""
        have = self.looks.get(name)
        return have is not None and have.spec == check_look(spec)

    def add_look(self, prepared: PreparedLook) -> None:
        """Upload a :class:`PreparedLook` (its texture and mipmaps); it replaces a look of the same name."""
        rgba = prepared.rgba
        have = self.looks.get(prepared.name)
        self.looks[prepared.name] = FishLook(prepared.name, prepared.spec, _texture(self.ctx, rgba), (rgba.shape[1], rgba.shape[0]),
                                             prepared.scale)
        if have is not None:  # the same name, another look (another protocol's)
            have.release()

    def load_look(self, name: str, spec: dict) -> bool:
        """Load look ``name`` (:func:`prepare_look`, :meth:`add_look`) unless it is loaded as ``spec``
        says: each look once. True when it was loaded now. Raises as :func:`prepare_look`."""
        if self.has_look(name, spec):
            return False
        self.add_look(prepare_look(self.config, self.fish, name, spec))
        return True

    def set_look(self, name: str) -> None:
        """Draw look ``name`` (loaded; ``""`` the display's own) from the next :meth:`draw` on (a
        whole new picture)."""
        if name not in self.looks:
            raise ValueError(f"no look {name!r} loaded (loaded: {', '.join(n for n in self.looks if n) or 'none'})")
        if name != self.look:
            self.invalidate()
        self.look = name

    def invalidate(self) -> None:
        """The next draw paints the whole screen (call it after drawing into the framebuffer yourself)."""
        self._painted = None

    def _box_to_paint(self, fish_box, whole: bool) -> tuple | None:
        """What a draw must repaint to give the picture a full redraw would: the whole screen unless
        this scene's picture is in the framebuffer, else the fish's box now and where it was."""
        size = tuple(self.surface.size)
        if whole or not self.partial or self._painted != size or self.surface.painter is not self:
            return (0, 0, *size)
        return union_box(fish_box, self._fish_at)

    def _paint(self, box, matrices) -> None:
        """Clear, background and (with ``matrices``) the fish, inside ``box`` only (scissor test)."""
        self.repainted = box
        if box is None:
            return
        fbo = self.surface.fbo
        whole = box == (0, 0, *self.surface.size)
        fbo.scissor = None if whole else (box[0], box[1], box[2] - box[0], box[3] - box[1])
        fbo.use()
        try:
            self.background.draw(fbo)
            if matrices is not None:
                self._draw_fish(matrices)
        finally:
            fbo.scissor = None
        self._painted = tuple(self.surface.size)
        self.surface.painter = self

    def draw_empty(self) -> None:
        """The empty tank (a blank stimulus): the whole screen where the fish was on it, nothing where
        this scene's empty tank is on the screen already."""
        self._paint(self._box_to_paint(None, whole=self._fish_at is not None), None)
        self._fish_at = None

    def bone_matrices(self, stimulus: dict) -> np.ndarray:
        """World-from-rest bone matrices (N, 4, 4) for a stimulus (:func:`display.skinning.bone_matrices`),
        in the current look's body length."""
        scale = self.looks[self.look].scale
        if scale == 1.0:
            return skinning.bone_matrices(stimulus, self.fish.length_mm, self.fractions)
        # the chain at the look's length, applied to the rest mesh scaled to it about the snout
        m = skinning.bone_matrices(stimulus, self.fish.length_mm * scale, self.fractions)
        return m @ np.diag([scale, scale, scale, 1.0])

    def draw(self, stimulus: dict, whole: bool = False) -> None:
        """Render one stimulus into ``surface.fbo`` (no swap, no finish): the fish's box now and at
        the last draw, or the whole screen (``whole``, the first draw, a window; see the module
        docstring).

        Parameters
        ----------
        stimulus : dict
            ``x_mm``, ``y_mm``, ``depth_mm``, ``heading`` (rad), ``bends`` (N-1 rad); other keys ignored.
        whole : bool
            Paint the whole screen whatever changed.

        Raises
        ------
        ValueError
            Naming the missing or bad stimulus key.
        """
        matrices = self.bone_matrices(stimulus)
        self.last_matrices = matrices
        fish_box = self.box.pixels(matrices, self.surface.size)
        self._paint(self._box_to_paint(fish_box, whole), matrices)
        self._fish_at = fish_box

    def _draw_fish(self, matrices) -> None:
        self.bones.write(matrices)
        self.bones.bind()
        ctx = self.ctx
        ctx.enable(ctx.DEPTH_TEST | ctx.BLEND)
        ctx.disable(ctx.CULL_FACE)
        ctx.blend_func = ctx.SRC_ALPHA, ctx.ONE_MINUS_SRC_ALPHA, ctx.ONE, ctx.ONE  # the picture stays opaque
        self.looks[self.look].texture.use(location=0)
        self.geometry.render()  # body first, fins after, pectorals last (mesh order): blending needs it
        ctx.disable(ctx.BLEND)

    def info(self) -> dict:
        """Mesh and texture sizes, for benchmark params and logs."""
        return {
            "vertices": self.mesh.n_vertices,
            "triangles": self.mesh.n_triangles,
            "bones": int(self.fractions.size),
            "texture": "{}x{}".format(*self.looks[self.look].size),
        }

    def release(self) -> None:
        for obj in (*self.looks.values(), self.geometry, self.material, self.bones, self.background):
            obj.release()
