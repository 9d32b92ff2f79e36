"""Scene model -> a Blender scene that means the same thing to Cycles.

``build_blender_scene(scene)`` creates a NEW ``bpy.types.Scene`` (the user's scenes and their
objects are never touched) holding:

- the camera: ``matrix_world = Camera.to_world`` (Blender's convention: looks along local
  -Z, +Y up), ``sensor_fit = 'HORIZONTAL'`` and ``angle_x = fov_x`` (the full horizontal
  angle), the image size at 100 %, pixel aspect 1, the lens shift of a ShiftedCamera
  (core/model/shifted_camera.py), clip start/end (Blender
  needs clip_start > 0: 0 becomes 1e-6 m). The model clips along the ray; whether Cycles
  measures its clip distances along the ray or along the view axis was not measured: it
  matters only where the clip planes cut the medium, which they do in no built-in scene.
- lights, in the units of ``operators/blender_units.py`` (measured, see there): a sun of
  angle 0 with Strength = irradiance; point and spot lights of radius 0
  (``shadow_soft_size = 0``), soft falloff off, exposure 0, with Power from the intensity;
  spot size and blend as in the model. RGB quantities become ``color * energy`` with the
  largest channel in the energy.
- the world: a Background node of the model's constant radiance, strength 1.
- media, each a Principled Volume whose (Color, Density, Absorption Color) invert
  ``core/model/media.py principled_coefficients`` exactly (``principled_inputs``):
  ``BoxDensity`` -> a box mesh with a constant Density; ``SphereDensity`` -> a box mesh
  around the ball with the density evaluated by shader nodes from the world position;
  ``VoxelGrid`` -> a VDB file (``operators/vdb_io.write_vdb``, the padded array with the
  grid's own index-to-world transform, so nothing moves) loaded as a Volume object whose
  Principled Volume reads Density from an Attribute node ``density`` times the scale (the
  node's own Density Attribute renders black in Cycles: ../shared/docs/blender.md).
  Volume precision is FULL (float32, not the default half floats) and clipping 0 (the
  default 0.001 would zero thin wisps the model keeps).
- opaque meshes with a Diffuse BSDF of the mesh albedo (roughness 0, Lambertian); a mesh with
  ``specular`` > 0 (analytic's Phong lobe, which Cycles does not have) is refused.

Cycles settings (``configure_cycles``): CPU, Standard view transform, look None, exposure 0,
gamma 1, film exposure 1, the pixel filter: ``center`` (default: a Gaussian of width
0.01 px, Cycles' minimum, so every sample sits at the pixel centre, which is how every
method and reference of the project samples a pixel, camera.rays()) or ``box`` (Cycles'
Box filter, uniform over the pixel [i, i+1] x [r, r+1] whatever its width setting: the
pixel's *average* radiance, which does NOT match centre sampling at edges and next to point
lights); both measured on a slanted edge in tests/test_cycles.py. ``use_pixel_jitter``
stays False (True moves the samples off the pixel). Then explicit bounce counts, seed, clamps off, no denoising, no adaptive sampling, unbiased null-scattering
volumes (``volume_biased = False``, Cycles 5.x's default).

Everything created is tagged with ``CREATED_TAG`` and listed in the returned
``BlenderScene`` so ``remove_blender_scene`` deletes exactly that.
"""

from __future__ import annotations

import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..core.errors import InputError
from ..core.model.geometry import Mesh
from ..core.model.lights import PointLight, SpotLight, SunLight
from ..core.model.media import BoxDensity, Medium, SphereDensity, VoxelGrid
from . import blender_units as units

CREATED_TAG = "participating_media_scene_to_blender"

#: Blender refuses a clip start of 0; metres.
MIN_CLIP_START = 1.0e-6


@dataclass
class BlenderScene:
    """What ``build_blender_scene`` made: the scene and every datablock it created."""

    scene: object
    ids: list = field(default_factory=list)
    files: list = field(default_factory=list)
    temp_dir: str | None = None


# --------------------------------------------------------------------------- conversions


def principled_inputs(sigma_s, sigma_a, density: float = 1.0):
    """Invert Cycles' Principled Volume mapping.

    Given sigma_s, sigma_a (RGB, 1/m per unit density) and a density-field value, return
    (Color, Density, AbsorptionColor) such that
        Color * Density = density * sigma_s,
        (1 - Color)(1 - sqrt(AbsorptionColor)) * Density = density * sigma_a.
    Density is the largest channel of density * sigma_t, so Color <= 1 and
    sqrt(AbsorptionColor) = 1 - sigma_a / (Density - sigma_s) lies in [0, 1]; a channel with
    nothing left to absorb (Density = sigma_s) gets AbsorptionColor 1.
    """
    s = np.broadcast_to(np.asarray(sigma_s, float), (3,)) * float(density)
    a = np.broadcast_to(np.asarray(sigma_a, float), (3,)) * float(density)
    d = float(np.max(s + a))
    if d <= 0:
        return np.zeros(3), 0.0, np.zeros(3)
    color = s / d
    rest = d - s
    with np.errstate(divide="ignore", invalid="ignore"):
        root = np.where(rest > 1e-12 * d, 1.0 - a / rest, 1.0)
    root = np.clip(root, 0.0, 1.0)
    return color, d, root * root


def _rgb_energy(rgb) -> tuple[tuple, float]:
    """RGB value -> (colour with max channel 1, scalar energy)."""
    rgb = np.asarray(rgb, float)
    e = float(rgb.max())
    if e <= 0:
        return (1.0, 1.0, 1.0), 0.0
    return tuple(float(c) for c in rgb / e), e


def _rotation_minus_z_to(direction) -> np.ndarray:
    """A 4x4 rotation whose local -Z axis points along ``direction``."""
    d = np.asarray(direction, float)
    d = d / np.linalg.norm(d)
    z = -d
    helper = np.array([0.0, 0.0, 1.0]) if abs(z[2]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2] = x, y, z
    return m


def _matrix(m):
    from mathutils import Matrix

    return Matrix([list(map(float, row)) for row in np.asarray(m, float)])


# --------------------------------------------------------------------------- builders


def _new_scene(name: str):
    """A new empty scene made the way the UI makes one. (bpy 5.2.3 segfaults in
    ``bpy.data.libraries.write`` on a scene from ``bpy.data.scenes.new``; one from the
    ``scene.new`` operator writes fine.) The window's scene is restored afterwards."""
    import bpy

    window = bpy.context.window or (bpy.context.window_manager.windows[0]
                                    if bpy.context.window_manager and bpy.context.window_manager.windows else None)
    if window is None:
        raise InputError("writing a .blend needs a Blender window context (none here)")
    before = window.scene
    known = set(bpy.data.scenes)
    with bpy.context.temp_override(window=window):
        bpy.ops.scene.new(type="EMPTY")
    new = next(s for s in bpy.data.scenes if s not in known)
    window.scene = before
    new.name = name
    return new


class _Builder:
    def __init__(self, scene, name: str, vdb_dir: str | None, for_file: bool = False):
        import bpy

        self.bpy = bpy
        self.model = scene
        self.ids: list = []
        self.files: list = []
        self.temp_dir = None
        if vdb_dir is None:
            self.temp_dir = tempfile.mkdtemp(prefix="pm_blender_scene_")
            vdb_dir = self.temp_dir
        self.vdb_dir = Path(vdb_dir)
        self.bscene = _new_scene(name) if for_file else self._new(bpy.data.scenes, name)
        if for_file:
            self.bscene[CREATED_TAG] = True
            self.ids.append(self.bscene)

    def _new(self, collection, *args):
        block = collection.new(*args)
        block[CREATED_TAG] = True
        self.ids.append(block)
        return block

    def _link(self, name, data):
        obj = self._new(self.bpy.data.objects, name, data)
        self.bscene.collection.objects.link(obj)
        return obj

    # ---------------------------------------------------------------- camera

    def camera(self):
        cam = self.model.camera
        data = self._new(self.bpy.data.cameras, "pm_camera")
        data.type = "PERSP"
        data.sensor_fit = "HORIZONTAL"
        data.sensor_width = 36.0
        data.angle_x = float(cam.fov_x)
        ox, oy = getattr(cam, "offset", (0.0, 0.0))  # core/model/shifted_camera.py; the fit is horizontal
        data.shift_x, data.shift_y = float(ox), float(oy) * cam.height / cam.width
        data.clip_start = max(float(cam.clip_start), MIN_CLIP_START)
        data.clip_end = float(cam.clip_end)
        obj = self._link("pm_camera", data)
        obj.matrix_world = _matrix(cam.to_world)
        self.bscene.camera = obj
        r = self.bscene.render
        r.resolution_x, r.resolution_y = cam.width, cam.height
        r.resolution_percentage = 100
        r.pixel_aspect_x = r.pixel_aspect_y = 1.0

    # ---------------------------------------------------------------- lights

    def light(self, i: int, light):
        bpy = self.bpy
        if isinstance(light, SunLight):
            data = self._new(bpy.data.lights, f"pm_sun{i}", "SUN")
            data.color, data.energy = _rgb_energy(units.sun_irradiance_to_strength(light.irradiance))
            data.angle = 0.0
            m = _rotation_minus_z_to(light.direction)
        elif isinstance(light, PointLight) and light.kind in ("point", "spot"):
            kind = "SPOT" if isinstance(light, SpotLight) else "POINT"
            data = self._new(bpy.data.lights, f"pm_{kind.lower()}{i}", kind)
            data.color, data.energy = _rgb_energy(units.point_intensity_to_power(light.intensity))
            data.shadow_soft_size = 0.0
            if hasattr(data, "use_soft_falloff"):
                data.use_soft_falloff = False
            if kind == "SPOT":
                data.spot_size = float(light.spot_size)
                data.spot_blend = float(light.blend)
                data.show_cone = False
                m = _rotation_minus_z_to(light.direction)
            else:
                m = np.eye(4)
            m[:3, 3] = light.position
        else:  # e.g. an area light's cosine points: render the .blend itself (cli.py render --blend)
            raise InputError(f"cannot convert a {light.kind} light ({type(light).__name__}) to Blender")
        data.exposure = 0.0
        data.use_shadow = True
        obj = self._link(data.name, data)
        obj.matrix_world = _matrix(m)
        return obj

    # ---------------------------------------------------------------- world

    def world(self):
        world = self._new(self.bpy.data.worlds, "pm_world")
        if world.node_tree is None:  # 5.x makes node trees up front
            world.use_nodes = True
        nt = world.node_tree
        nt.nodes.clear()
        bg = nt.nodes.new("ShaderNodeBackground")
        out = nt.nodes.new("ShaderNodeOutputWorld")
        bg.inputs["Color"].default_value = (*units.radiance_to_world_color(self.model.background), 1.0)
        bg.inputs["Strength"].default_value = 1.0
        nt.links.new(bg.outputs["Background"], out.inputs["Surface"])
        self.bscene.world = world

    # ---------------------------------------------------------------- media

    def _volume_material(self, name, medium: Medium, density_scale: float):
        """A material with only a Principled Volume; returns (material, node tree, principled
        node, the socket to drive with the density field or None for a constant)."""
        mat = self._new(self.bpy.data.materials, name)
        if mat.node_tree is None:  # 5.x makes node trees up front
            mat.use_nodes = True
        nt = mat.node_tree
        nt.nodes.clear()
        pv = nt.nodes.new("ShaderNodeVolumePrincipled")
        out = nt.nodes.new("ShaderNodeOutputMaterial")
        out.target = "ALL"
        nt.links.new(pv.outputs["Volume"], out.inputs["Volume"])
        color, dens, absorption = principled_inputs(medium.sigma_s, medium.sigma_a, density_scale)
        pv.inputs["Color"].default_value = (*color, 1.0)
        pv.inputs["Density"].default_value = dens
        pv.inputs["Absorption Color"].default_value = (*absorption, 1.0)
        pv.inputs["Anisotropy"].default_value = float(medium.g)
        pv.inputs["Emission Strength"].default_value = 0.0
        pv.inputs["Blackbody Intensity"].default_value = 0.0
        for attr in ("Density Attribute", "Color Attribute", "Temperature Attribute"):
            if attr in pv.inputs:  # only the Attribute node below reads the grid
                pv.inputs[attr].default_value = ""
        mat["pm_principled_density"] = dens
        return mat, nt, pv, dens

    def _scaled_density(self, nt, pv, field_socket, dens: float):
        mul = nt.nodes.new("ShaderNodeMath")
        mul.operation = "MULTIPLY"
        mul.inputs[1].default_value = dens
        nt.links.new(field_socket, mul.inputs[0])
        nt.links.new(mul.outputs["Value"], pv.inputs["Density"])
        return mul

    def _box_object(self, name, lo, hi, material):
        m = Mesh.box(lo, hi, name=name)
        return self._mesh_object(name, m, material)

    def _mesh_object(self, name, mesh: Mesh, material):
        me = self._new(self.bpy.data.meshes, name)
        me.from_pydata(mesh.vertices.tolist(), [], mesh.faces.tolist())
        me.validate()
        me.update()
        me.materials.append(material)
        return self._link(name, me)

    def medium(self, i: int, medium: Medium):
        name = f"pm_medium{i}_{medium.name}"
        dfield = medium.density
        if isinstance(dfield, BoxDensity):
            mat, nt, pv, dens = self._volume_material(name, medium, dfield.density)
            return self._box_object(name, dfield.lo, dfield.hi, mat)
        if isinstance(dfield, SphereDensity):
            mat, nt, pv, dens = self._volume_material(name, medium, dfield.density)
            self._sphere_nodes(nt, pv, dfield, dens)
            lo, hi = dfield.bounds()
            return self._box_object(name, lo, hi, mat)
        if isinstance(dfield, VoxelGrid):
            return self._grid_object(i, name, medium, dfield)
        raise InputError(f"cannot convert a density field of type {type(dfield).__name__} to Blender")

    def _sphere_nodes(self, nt, pv, s: SphereDensity, dens: float):
        """density * (1 - |x - c|^2 / R^2)^falloff inside the ball (a step for falloff 0),
        from the shading position (world space in volume shaders)."""
        geo = nt.nodes.new("ShaderNodeNewGeometry")
        sub = nt.nodes.new("ShaderNodeVectorMath")
        sub.operation = "SUBTRACT"
        sub.inputs[1].default_value = tuple(map(float, s.center))
        nt.links.new(geo.outputs["Position"], sub.inputs[0])
        dot = nt.nodes.new("ShaderNodeVectorMath")
        dot.operation = "DOT_PRODUCT"
        nt.links.new(sub.outputs["Vector"], dot.inputs[0])
        nt.links.new(sub.outputs["Vector"], dot.inputs[1])
        q = nt.nodes.new("ShaderNodeMath")
        q.operation = "MULTIPLY"
        q.inputs[1].default_value = 1.0 / float(s.radius) ** 2
        nt.links.new(dot.outputs["Value"], q.inputs[0])
        if s.falloff > 0:
            base = nt.nodes.new("ShaderNodeMath")
            base.operation = "SUBTRACT"
            base.use_clamp = True
            base.inputs[0].default_value = 1.0
            nt.links.new(q.outputs["Value"], base.inputs[1])
            powr = nt.nodes.new("ShaderNodeMath")
            powr.operation = "POWER"
            powr.inputs[1].default_value = float(s.falloff)
            nt.links.new(base.outputs["Value"], powr.inputs[0])
            shape = powr.outputs["Value"]
        else:
            step = nt.nodes.new("ShaderNodeMath")
            step.operation = "LESS_THAN"
            step.inputs[1].default_value = 1.0 + 1e-9
            nt.links.new(q.outputs["Value"], step.inputs[0])
            shape = step.outputs["Value"]
        self._scaled_density(nt, pv, shape, dens)

    def _grid_object(self, i, name, medium, grid: VoxelGrid):
        from .vdb_io import write_vdb

        self.vdb_dir.mkdir(parents=True, exist_ok=True)
        path = self.vdb_dir / f"{self.bscene.name}_{i}_{medium.name}.vdb"
        # The padded array with its own transform: OpenVDB's voxel (i, j, k) sits at index
        # (i, j, k) like the core's, inactive voxels read 0 like the padding.
        write_vdb(path, grid.data, grid.index_to_world, name="density")
        self.files.append(str(path))
        vol = self._new(self.bpy.data.volumes, name)
        vol.filepath = str(path)
        vol.render.precision = "FULL"
        vol.render.clipping = 0.0
        vol.render.space = "OBJECT"
        vol.grids.load()
        mat, nt, pv, dens = self._volume_material(name, medium, 1.0)
        attr = nt.nodes.new("ShaderNodeAttribute")
        attr.attribute_type = "GEOMETRY"
        attr.attribute_name = "density"
        self._scaled_density(nt, pv, attr.outputs["Fac"], dens)
        vol.materials.append(mat)
        return self._link(name, vol)

    # ---------------------------------------------------------------- meshes

    def opaque(self, i: int, mesh: Mesh):
        if mesh.specular > 0.0:
            # Cycles has no Phong lobe: a glossy BSDF would be another BRDF, not the same scene
            raise InputError(f"mesh {mesh.name}: specular meshes (analytic's Phong lobe) are not exported to "
                             "Blender; only diffuse meshes are")
        name = f"pm_mesh{i}_{mesh.name}"
        mat = self._new(self.bpy.data.materials, name)
        if mat.node_tree is None:  # 5.x makes node trees up front
            mat.use_nodes = True
        nt = mat.node_tree
        nt.nodes.clear()
        bsdf = nt.nodes.new("ShaderNodeBsdfDiffuse")
        bsdf.inputs["Color"].default_value = (*map(float, mesh.albedo), 1.0)
        bsdf.inputs["Roughness"].default_value = 0.0
        out = nt.nodes.new("ShaderNodeOutputMaterial")
        nt.links.new(bsdf.outputs["BSDF"], out.inputs["Surface"])
        return self._mesh_object(name, mesh, mat)


def build_blender_scene(scene, name: str = "pm_cycles", vdb_dir=None, cycles: dict | None = None,
                        for_file: bool = False) -> BlenderScene:
    """Create a new Blender scene from a core Scene (see the module docstring).

    vdb_dir: where VDB files of voxel media go (default: a fresh temporary folder, removed
    by ``remove_blender_scene``). cycles: keyword arguments for ``configure_cycles``.
    for_file: make the scene through the UI operator so that it can be written to a .blend.
    """

    scene.validate()
    b = _Builder(scene, name, None if vdb_dir is None else str(vdb_dir), for_file)
    try:
        b.camera()
        for i, light in enumerate(scene.lights):
            if light.kind != "world_sample":  # the world itself is written below
                b.light(i, light)
        b.world()
        for i, medium in enumerate(scene.media):
            b.medium(i, medium)
        for i, mesh in enumerate(scene.meshes):
            b.opaque(i, mesh)
        configure_cycles(b.bscene, **(cycles or {}))
    except Exception:
        remove_blender_scene(BlenderScene(b.bscene, b.ids, b.files, b.temp_dir))
        raise
    return BlenderScene(b.bscene, b.ids, b.files, b.temp_dir)


def configure_cycles(bscene, spp: int = 64, seed: int = 0, single: bool = False,
                     volume_bounces: int = 128, diffuse_bounces: int = 0,
                     transparent_bounces: int = 256, film_transparent: bool = True,
                     pixel_filter: str = "center") -> None:
    """Cycles settings that make the render mean what the model means (module docstring).

    single: one scattering event per path (volume_bounces 0, max_bounces 0: direct light
    at the first scattering vertex only). Otherwise up to ``volume_bounces`` scattering
    events and ``diffuse_bounces`` bounces off opaque meshes.
    """
    bscene.render.engine = "CYCLES"
    c = bscene.cycles
    c.device = "CPU"
    c.samples = int(spp)
    c.use_adaptive_sampling = False
    c.use_denoising = False
    c.seed = int(seed)
    c.use_animated_seed = False
    c.sample_clamp_direct = 0.0
    c.sample_clamp_indirect = 0.0
    if pixel_filter == "box":
        c.pixel_filter_type = "BOX"  # uniform over the pixel; Cycles ignores the width of BOX
        c.filter_width = 1.0
    elif pixel_filter == "center":
        c.pixel_filter_type = "GAUSSIAN"  # a 0.01 px Gaussian: every sample at the centre
        c.filter_width = 0.01
    else:
        raise InputError(f"pixel_filter must be 'box' or 'center', got '{pixel_filter}'")
    c.use_pixel_jitter = False
    c.film_exposure = 1.0
    c.volume_biased = False
    c.use_light_tree = True
    c.caustics_reflective = c.caustics_refractive = True
    c.blur_glossy = 0.0
    c.use_guiding = False
    c.min_light_bounces = 0
    c.min_transparent_bounces = 0
    if single:
        c.max_bounces = 0
        c.volume_bounces = 0
        c.diffuse_bounces = 0
    else:
        c.volume_bounces = int(volume_bounces)
        c.diffuse_bounces = int(diffuse_bounces)
        c.max_bounces = int(volume_bounces) + int(diffuse_bounces)
    c.glossy_bounces = 0
    c.transmission_bounces = 0
    c.transparent_max_bounces = int(transparent_bounces)
    r = bscene.render
    r.film_transparent = bool(film_transparent)
    r.use_compositing = False
    r.use_sequencer = False
    r.dither_intensity = 0.0
    r.use_persistent_data = False
    vs = bscene.view_settings
    bscene.display_settings.display_device = "sRGB"
    vs.view_transform = "Standard"
    vs.look = "None"
    vs.exposure = 0.0
    vs.gamma = 1.0
    vs.use_curve_mapping = False
    im = r.image_settings
    im.file_format = "OPEN_EXR"
    im.color_mode = "RGBA"
    im.color_depth = "32"
    im.exr_codec = "ZIP"


def remove_blender_scene(built: BlenderScene) -> None:
    """Delete every datablock ``build_blender_scene`` created, and its temporary files."""
    import shutil

    import bpy

    alive = []
    for block in built.ids:
        try:
            if block is not None and block.get(CREATED_TAG):
                alive.append(block)
        except ReferenceError:
            pass
    if alive:
        bpy.data.batch_remove(alive)
    if built.temp_dir:
        shutil.rmtree(built.temp_dir, ignore_errors=True)
    built.ids.clear()


def save_blend(scene, path, cycles: dict | None = None) -> list[Path]:
    """Write the Blender scene ``scene`` becomes to a .blend with only that scene in it;
    VDB files go next to it and are referenced by relative paths. Returns the files."""
    import bpy

    path = Path(path).resolve()
    if path.suffix.lower() != ".blend":
        raise InputError(f"export writes a .blend file, got '{path}'")
    path.parent.mkdir(parents=True, exist_ok=True)
    built = build_blender_scene(scene, name=scene.name, vdb_dir=path.parent / f"{path.stem}_vdb", cycles=cycles,
                                for_file=True)
    try:
        for block in built.ids:
            if isinstance(block, bpy.types.Volume):
                block.filepath = bpy.path.relpath(block.filepath, start=str(path.parent))
        bpy.data.libraries.write(str(path), set(built.ids), path_remap="NONE", fake_user=False,
                                 compress=False)
        return [path] + [Path(f) for f in built.files]
    finally:
        built.files = []
        remove_blender_scene(built)
