"""Blender scenes as users build them, read by the extension and rendered by Cycles.

Each case builds a scene with a script (tests/blend_scenes.py), renders it with ``raymarch``
through ``scene_from_blender`` and renders the same Blender scene with Cycles (one
scattering event, pixel centres, 48 px, 1024 spp, two seeds), and asks for agreement
within 3 % relative RMSE over the medium's pixels beyond Cycles' own noise (removed in
quadrature) and the ratio of means within 2 % (tests/blend_compare.py). All slow: each
case takes one to three minutes on two cores.

    .venv/bin/python -m pytest -q -s -m slow tests/test_blender_scenes_cycles.py
"""

import sys
from pathlib import Path

import pytest

bpy = pytest.importorskip("bpy")
sys.path.insert(0, str(Path(__file__).parent))  # the scene scripts beside this file

import blend_scenes as bs
from blend_compare import agreement, agreements

pytestmark = pytest.mark.slow

SPP = 1024
EXCESS, RATIO = 0.03, 0.02


def check(result, n_media=None):
    assert result["pixels"] > 100, "the medium covers too few pixels for the comparison to mean anything"
    assert result["noise_cycles"] < 0.05, "Cycles is too noisy for the comparison to mean anything"
    assert result["excess"] <= EXCESS, result
    assert abs(result["ratio_of_means"] - 1.0) <= RATIO, result
    if n_media is not None:
        assert result["media"] == n_media


@pytest.mark.parametrize("scale, rotation", [((1.6, 0.7, 1.2), (0.3, 0.2, 0.5)), ((0.6, 0.6, 0.6), (0, 0, 0))],
                         ids=["non-uniform-above-and-below-1", "uniform-below-1"])
def test_scaled_vdb_in_object_space(tmp_path, scale, rotation):
    bs.base_scene()
    path = bs.write_grids(tmp_path / "blob.vdb", {"density": bs.blob()})
    mat, _, _ = bs.principled("smoke", scale=4.0)
    obj = bs.volume_object("smoke", path, mat)
    obj.scale, obj.rotation_euler = scale, rotation
    assert obj.data.render.space == "OBJECT"  # Blender's default
    check(agreement(bpy.context.scene, SPP, f"object space {scale}"), 1)


@pytest.mark.parametrize("mix", [None, 0.35], ids=["add-shader", "mix-shader"])
def test_volume_scatter_and_absorption_fog(mix):
    bs.base_scene()
    dens = (0.6, 0.3) if mix is None else (1.2, 0.8)
    bs.cube_with(bs.scatter_absorb_fog(mix=mix, scatter_density=dens[0], absorb_density=dens[1]), size=2.0)
    check(agreement(bpy.context.scene, SPP, f"scatter+absorption {mix}"), 1)


def test_volume_coefficients_node():
    bs.base_scene()
    mat, nt, out = bs.new_material("coeffs")
    vc = nt.nodes.new("ShaderNodeVolumeCoefficients")
    vc.inputs["Scatter Coefficients"].default_value = (0.9, 0.6, 0.4)
    vc.inputs["Absorption Coefficients"].default_value = (0.1, 0.3, 0.5)
    vc.inputs["Anisotropy"].default_value = 0.3
    nt.links.new(vc.outputs[0], out.inputs["Volume"])
    bs.cube_with(mat, size=2.0)
    check(agreement(bpy.context.scene, SPP, "Volume Coefficients"), 1)


def test_density_attribute_other_than_density(tmp_path):
    bs.base_scene()
    grids = {"density": bs.blob(), "temperature": bs.blob(width=40.0, centre=8.0)}
    path = bs.write_grids(tmp_path / "fire.vdb", grids)
    mat, _, _ = bs.principled("fire", grid="temperature", scale=3.0)
    bs.volume_object("fire", path, mat)
    check(agreement(bpy.context.scene, SPP, "temperature grid"), 1)


def test_attribute_driven_colour(tmp_path):
    bs.base_scene()
    path = bs.write_grids(tmp_path / "c.vdb", {"density": bs.blob(width=30.0)})
    mat, nt, pv = bs.principled("coloured", scale=5.0)
    ramp = nt.nodes.new("ShaderNodeValToRGB")
    ramp.color_ramp.elements[0].color = (0.1, 0.2, 0.9, 1.0)
    ramp.color_ramp.elements[1].color = (0.95, 0.3, 0.1, 1.0)
    nt.links.new(bs.attribute(nt, "density"), ramp.inputs["Fac"])
    nt.links.new(ramp.outputs["Color"], pv.inputs["Color"])
    bs.volume_object("coloured", path, mat)
    result = agreement(bpy.context.scene, SPP, "ColorRamp colour")
    check(result)
    assert result["media"] > 1  # the colour varies per voxel: several media on one lattice


@pytest.mark.parametrize("phase, settings", [("RAYLEIGH", {}), ("DRAINE", {"Anisotropy": 0.4, "Alpha": 0.8}),
                                             ("MIE", {"Diameter": 2.0}),
                                             ("FOURNIER_FORAND", {"Backscatter": 0.1, "IOR": 1.33})],
                         ids=["rayleigh", "draine", "mie", "fournier-forand"])
def test_volume_scatter_phase_functions(phase, settings):
    """A Volume Scatter + Absorption fog cube with each of Blender 5's other phases."""
    bs.base_scene()
    mat = bs.scatter_absorb_fog(scatter_density=0.6, absorb_density=0.3)
    node = next(n for n in mat.node_tree.nodes if n.type == "VOLUME_SCATTER")
    node.phase = phase
    sockets = {s.identifier: s for s in node.inputs}
    for name, value in settings.items():
        sockets[name].default_value = value
    bs.cube_with(mat, size=2.0)
    check(agreement(bpy.context.scene, SPP, f"phase {phase}"), 1)


def test_emissive_principled_volume(tmp_path):
    """A VDB fire that emits (Emission Strength from the density grid, blackbody from the
    temperature grid) and absorbs, in Object space at scale 1.3: ``raymarch`` and
    ``absorption`` against the same Cycles renders. (A fire that also scatters is not
    in this list: Cycles' one volume bounce scatters the fire's own light, which neither
    method models; raymarch's check says so.)"""
    bs.base_scene()
    bs.emissive_fire(tmp_path)
    results = agreements(bpy.context.scene, SPP, "emissive fire", methods=("raymarch", "absorption"))
    for result in results:
        check(result)


@pytest.mark.parametrize("set_material", [True, False], ids=["set-material", "no-material"])
def test_geometry_nodes_mesh_to_volume(set_material):
    """Mesh to Volume on a mesh object; without Set Material the volume carries no material
    and Cycles gives it its default volume, not the mesh object's material."""
    bs.base_scene()
    bpy.ops.mesh.primitive_ico_sphere_add(radius=1.0, subdivisions=3)
    obj = bpy.context.active_object
    mat, _, _ = bs.principled("m2v", scale=1.5, color=(0.9, 0.3, 0.2))
    if set_material:
        bs.mesh_to_volume(obj, density=1.0, material=mat)
    else:
        obj.data.materials.append(mat)
        bs.mesh_to_volume(obj, density=1.0)
    result = agreement(bpy.context.scene, SPP, f"mesh to volume, set material {set_material}")
    check(result, 1)
    if not set_material:
        assert any("default volume" in w for w in result["warnings"])


def test_hidden_for_render_beside_visible(tmp_path):
    """hide_render and an excluded collection hide a volume and a light; the eye icon and
    the monitor icon (viewport only) do not."""
    sc = bs.base_scene()
    path = bs.write_grids(tmp_path / "blob.vdb", {"density": bs.blob()})
    mat, _, _ = bs.principled("smoke", scale=4.0)
    bs.volume_object("shown", path, mat).location = (-0.9, 0, 0)
    bs.volume_object("hidden", path, mat).location = (0.9, 0, 0)
    bpy.data.objects["hidden"].hide_render = True
    eye = bs.volume_object("eye-hidden", path, mat)
    eye.location = (0.9, 0, 0.9)
    eye.hide_set(True)  # viewport only: Cycles renders it
    point = bs.link(bpy.data.objects.new("Point", bpy.data.lights.new("Point", "POINT")))
    point.location, point.data.energy, point.data.shadow_soft_size = (0, -1, 1), 200.0, 0.0
    off = bs.link(bpy.data.objects.new("Hidden point", bpy.data.lights.new("Hidden point", "POINT")))
    off.location, off.data.energy, off.hide_render = (0, -1, -1), 300.0, True
    excluded = bpy.data.collections.new("Excluded")
    sc.collection.children.link(excluded)
    bs.volume_object("excluded", path, mat, collection=excluded).location = (0, 0, -1.0)
    sc.view_layers[0].layer_collection.children["Excluded"].exclude = True
    sc.objects["Sun"].hide_viewport = True  # viewport only: Cycles renders it
    result = agreement(sc, SPP, "hidden for render")
    check(result, 2)
    said = " ".join(result["warnings"])
    assert "'hidden' is not rendered: hidden for render" in said
    assert "'Hidden point' is not rendered" in said


def test_material_less_imported_vdb(tmp_path):
    """Blender's own Import OpenVDB makes a Volume object without material: Cycles renders
    its default volume (Principled Volume defaults on the grid 'density'), and so does the
    extension, saying so."""
    sc = bs.base_scene()
    path = bs.write_grids(tmp_path / "blob.vdb", {"density": 8.0 * bs.blob()})
    bpy.ops.object.volume_import(filepath=str(path))
    assert not bpy.context.active_object.data.materials
    result = agreement(sc, SPP, "material-less imported VDB")
    check(result, 1)
    assert any("read as Cycles' default volume" in w for w in result["warnings"])

def _node_lit_scene():
    """A fog cube lit by a point light whose colour and strength come from its Emission
    node, with an exposure, and a sun whose node emits nothing."""
    sc = bs.base_scene()
    bs.cube_with(bs.scatter_absorb_fog(scatter=(0.8, 0.8, 0.8), absorb=(0.5, 0.5, 0.5)), size=2.0)
    light = bpy.data.lights.new("Lamp", "POINT")
    light.energy, light.shadow_soft_size, light.use_soft_falloff, light.exposure = 150.0, 0.0, False, 0.5
    em = light.node_tree.nodes["Emission"]
    em.inputs["Color"].default_value = (0.3, 0.6, 1.0, 1.0)
    em.inputs["Strength"].default_value = 2.5
    bs.link(bpy.data.objects.new("Lamp", light)).location = (1.6, -1.2, 1.4)
    sun = sc.objects["Sun"].data
    sun.node_tree.links.clear()
    return sc


@pytest.mark.parametrize("kelvin", [2000.0, 4500.0, 9000.0])
def test_light_temperature_colour(kelvin):
    sc = bs.base_scene()
    sc.objects["Sun"].hide_render = True
    bs.cube_with(bs.scatter_absorb_fog(scatter=(0.8, 0.8, 0.8), absorb=(0.5, 0.5, 0.5)), size=2.0)
    light = bpy.data.lights.new("Warm", "POINT")
    light.energy, light.shadow_soft_size, light.use_temperature, light.temperature = 150.0, 0.0, True, kelvin
    bs.link(bpy.data.objects.new("Warm", light)).location = (1.6, -1.2, 1.4)
    check(agreement(sc, SPP, f"light temperature {kelvin:.0f} K"), 1)


def test_light_colour_from_its_nodes_and_exposure():
    result = agreement(_node_lit_scene(), SPP, "light nodes and exposure")
    check(result, 1)
    assert any("emits nothing" in w for w in result["warnings"])


def _world_fog(world=None):
    sc = bs.base_scene(world=world)
    sc.objects["Sun"].hide_render = True
    bs.cube_with(bs.scatter_absorb_fog(scatter=(0.8, 0.8, 0.8), scatter_density=1.0, absorb=(0.5, 0.5, 0.5),
                                       absorb_density=0.3, g=0.2), size=2.0)
    return sc


def test_grey_world_lights_the_medium():
    result = agreement(_world_fog(world=(0.4, 0.4, 0.4)), SPP, "grey world", params={"steps": 128, "light_steps": 16})
    check(result, 1)
    assert any("32 directional samples" in w for w in result["warnings"])


def test_preetham_world_from_generate_sky():
    import math

    from participating_media.operators.sky import generate_sky

    sc = _world_fog()
    generate_sky("preetham", {"sun_elevation": math.radians(25), "sun_rotation": math.radians(40), "turbidity": 3.0,
                              "width": 256}, device="cpu", scene=sc)
    result = agreement(sc, SPP, "Preetham world", params={"steps": 128, "light_steps": 16})
    check(result, 1)
    # the sky is seen through the fog: it is most of what the medium's pixels show
    assert any("Environment Texture" in w and "is seen behind it" in w for w in result["warnings"])


def test_environment_seen_behind_is_cycles_world(tmp_path):
    """The Generate Sky world as Cycles shows it to the camera (opaque film, no medium)
    against the EnvironmentMap scene_from_blender reads, at the pixel centres."""
    import math

    import numpy as np
    from participating_media.operators.image_io import read_exr
    from participating_media.operators.scene_from_blender import scene_from_blender
    from participating_media.operators.scene_to_blender import configure_cycles
    from participating_media.operators.sky import generate_sky

    sc = _world_fog()
    generate_sky("preetham", {"sun_elevation": math.radians(25), "sun_rotation": math.radians(40), "turbidity": 3.0,
                              "width": 256}, device="cpu", scene=sc)
    sc.camera.rotation_euler = (math.radians(80), 0.0, math.radians(20))  # horizon and sky in view
    scene, _ = scene_from_blender(sc, bpy.context.evaluated_depsgraph_get(), world_lighting=True)
    ours = scene.background_radiance(scene.camera.rays()[1])
    for obj in [o for o in sc.objects if o.type == "MESH"]:
        obj.hide_render = True
    configure_cycles(sc, spp=4, film_transparent=False)
    sc.render.filepath = str(tmp_path / "sky.exr")
    sc.render.image_settings.file_format = "OPEN_EXR"
    bpy.ops.render.render(write_still=True, scene=sc.name)
    cycles = read_exr(tmp_path / "sky.exr")[..., :3]
    err = float(np.sqrt(np.mean((cycles - ours) ** 2) / np.mean(ours**2)))
    print(f"\nenvironment seen behind: rel_rmse {err:.5f}")
    assert err < 0.01


@pytest.mark.parametrize("fit", ["AUTO", "VERTICAL"])
def test_camera_lens_shift(tmp_path, fit):
    sc = bs.base_scene()
    sc.render.resolution_x, sc.render.resolution_y = 48, 32
    cam = sc.camera.data
    cam.sensor_fit, cam.sensor_height = fit, 24.0
    cam.shift_x, cam.shift_y = 0.12, -0.08
    path = bs.write_grids(tmp_path / "blob.vdb", {"density": bs.blob()})
    mat, _, _ = bs.principled("smoke", scale=4.0)
    bs.volume_object("smoke", path, mat).location = (0.5, 0.0, -0.3)
    check(agreement(sc, SPP, f"lens shift, {fit} fit"), 1)
