"""Reading volumes, materials and visibility as Cycles does (fast: no renders).

The renders that show each rule means what Cycles means are in
tests/test_blender_scenes_cycles.py (slow)."""

import math
import sys
from pathlib import Path

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")
sys.path.insert(0, str(Path(__file__).parent))  # the scene scripts beside this file

import blend_scenes as bs
from participating_media.core.errors import SceneError
from participating_media.operators.scene_from_blender import scene_from_blender
from participating_media.operators.volume_objects import media_from_coefficients, object_space_density_scale


def read(sc=None):
    sc = sc or bpy.context.scene
    return scene_from_blender(sc, bpy.context.evaluated_depsgraph_get())


# --------------------------------------------------------------------------- render space


def test_object_space_factor_is_cycles_rule():
    m = np.eye(4)
    m[:3, :3] = np.diag([1.6, 0.7, 1.2])
    assert object_space_density_scale(m) == pytest.approx(1 / math.sqrt((1.6**2 + 0.7**2 + 1.2**2) / 3))
    assert object_space_density_scale(np.diag([2.0, 2.0, 2.0, 1.0])) == pytest.approx(0.5)
    rot = np.eye(4)
    c, s = math.cos(0.7), math.sin(0.7)
    rot[:2, :2] = [[c, -s], [s, c]]
    assert object_space_density_scale(rot @ np.diag([3.0, 3.0, 3.0, 1.0])) == pytest.approx(1 / 3)


@pytest.mark.parametrize("scale", [(2.0, 2.0, 2.0), (0.5, 0.5, 0.5), (1.6, 0.7, 1.2)])
def test_render_space_scales_density(tmp_path, scale):
    bs.base_scene()
    path = bs.write_grids(tmp_path / "b.vdb", {"density": bs.blob()})
    mat, _, _ = bs.principled("m", scale=4.0, color=(0.8, 0.8, 0.8))
    obj = bs.volume_object("v", path, mat)
    obj.scale = scale
    obj.data.render.space = "WORLD"
    world, _ = read()
    obj.data.render.space = "OBJECT"
    objsp, _ = read()
    k = object_space_density_scale(np.diag([*scale, 1.0]))
    np.testing.assert_allclose(world.media[0].sigma_s, 0.8 * 4.0)  # per unit of the grid itself
    np.testing.assert_allclose(objsp.media[0].sigma_s, 0.8 * 4.0 * k)
    np.testing.assert_allclose(objsp.media[0].sigma_a, 0.2 * 4.0 * k)
    # the grid is placed by the object's transform in both spaces
    lo, hi = objsp.media[0].bounds()
    assert np.allclose(hi - lo, (hi - lo)[0] * np.array(scale) / scale[0], rtol=0.02)


# --------------------------------------------------------------------------- graphs


def test_graph_of_value_nodes_is_evaluated():
    """Map Range into Density, Mix (RGBA) into Color, Math into Anisotropy on a mesh volume."""
    bs.base_scene()
    mat, nt, out = bs.new_material("graph")
    pv = nt.nodes.new("ShaderNodeVolumePrincipled")
    nt.links.new(pv.outputs["Volume"], out.inputs["Volume"])
    value = nt.nodes.new("ShaderNodeValue")
    value.outputs[0].default_value = 0.3
    mr = nt.nodes.new("ShaderNodeMapRange")
    mr.inputs["From Min"].default_value, mr.inputs["From Max"].default_value = 0.0, 1.0
    mr.inputs["To Min"].default_value, mr.inputs["To Max"].default_value = 2.0, 6.0
    nt.links.new(value.outputs[0], mr.inputs["Value"])
    nt.links.new(mr.outputs["Result"], pv.inputs["Density"])
    mix = nt.nodes.new("ShaderNodeMix")
    mix.data_type = "RGBA"
    ident = {s.identifier: s for s in mix.inputs}
    ident["Factor_Float"].default_value = 0.25
    ident["A_Color"].default_value = (1.0, 0.0, 0.0, 1.0)
    ident["B_Color"].default_value = (0.0, 0.0, 1.0, 1.0)
    nt.links.new(next(s for s in mix.outputs if s.identifier == "Result_Color"), pv.inputs["Color"])
    math_node = nt.nodes.new("ShaderNodeMath")
    math_node.operation = "DIVIDE"
    math_node.inputs[0].default_value, math_node.inputs[1].default_value = 1.0, 2.5
    nt.links.new(math_node.outputs[0], pv.inputs["Anisotropy"])
    pv.inputs["Absorption Color"].default_value = (0.25, 0.25, 0.25, 1.0)
    bs.cube_with(mat)
    scene, warnings = read()
    med = scene.media[0]
    density, color = 2.0 + 0.3 * 4.0, np.array([0.75, 0.0, 0.25])
    np.testing.assert_allclose(med.sigma_s, color * density)
    np.testing.assert_allclose(med.sigma_a, (1 - color) * (1 - 0.5) * density)
    assert med.g == pytest.approx(0.4)
    assert not [w for w in warnings if "not understood" in w]


def test_colour_per_voxel_becomes_exact_media():
    rng = np.random.default_rng(3)
    s = rng.random((6, 5, 4, 3)) * (rng.random((6, 5, 4, 1)) > 0.3)
    a = rng.random((6, 5, 4, 3)) * 0.5
    media = media_from_coefficients(s, a, 0.3, np.eye(4), "m")
    assert 1 < len(media) <= 6 and all(m.g == 0.3 for m in media)
    k, j, i = np.mgrid[:6, :5, :4]
    x = np.stack([i, j, k], -1).astype(float)
    got_s = sum(m.density.sample(x)[..., None] * m.sigma_s for m in media)
    got_t = sum(m.extinction(x) for m in media)
    np.testing.assert_allclose(got_s, s, atol=1e-6)
    np.testing.assert_allclose(got_t, s + a, atol=1e-6)
    # one field times one colour stays one medium
    field = rng.random((6, 5, 4))
    one = media_from_coefficients(field[..., None] * [0.8, 0.6, 0.4], field[..., None] * [0.1, 0.2, 0.3], 0.0,
                                  np.eye(4), "one")
    assert len(one) == 1


def _unsupported(nt, pv, out, name):
    """Plug a node this reader does not understand into a Principled Volume graph."""
    def feed(idname, output, socket, **props):
        n = nt.nodes.new(idname)
        n.name = name
        for k, v in props.items():
            setattr(n, k, v)
        nt.links.new(n.outputs[output], socket)
        return n
    return feed


def _coefficients_fed_by_volume_info(feed, nt, out):
    vc = nt.nodes.new("ShaderNodeVolumeCoefficients")
    vc.inputs["Scatter Coefficients"].default_value = (0.3, 0.3, 0.3)
    nt.links.new(vc.outputs[0], out.inputs["Volume"])
    feed("ShaderNodeVolumeInfo", "Color", vc.inputs["Absorption Coefficients"])


UNSUPPORTED = {
    "noise texture": lambda f, nt, pv, out: f("ShaderNodeTexNoise", "Fac", pv.inputs["Density"]),
    "wavelength": lambda f, nt, pv, out: f("ShaderNodeWavelength", "Color", pv.inputs["Color"]),
    "volume info": lambda f, nt, pv, out: f("ShaderNodeVolumeInfo", "Density", pv.inputs["Density"]),
    "texture coordinate": lambda f, nt, pv, out: f("ShaderNodeTexCoord", "Object", pv.inputs["Color"]),
    "math sine": lambda f, nt, pv, out: f("ShaderNodeMath", 0, pv.inputs["Density"], operation="SINE"),
    "map range vector": lambda f, nt, pv, out: f("ShaderNodeMapRange", "Vector", pv.inputs["Color"],
                                                 data_type="FLOAT_VECTOR"),
    "mix screen": lambda f, nt, pv, out: f("ShaderNodeMixRGB", "Color", pv.inputs["Color"], blend_type="SCREEN"),
    "principled bsdf on the volume socket": lambda f, nt, pv, out: f("ShaderNodeBsdfPrincipled", "BSDF",
                                                                     out.inputs["Volume"]),
    "volume info into a volume coefficients node": lambda f, nt, pv, out: _coefficients_fed_by_volume_info(f, nt, out),
    "light path": lambda f, nt, pv, out: f("ShaderNodeLightPath", "Is Camera Ray", pv.inputs["Density"]),
    "vector math": lambda f, nt, pv, out: f("ShaderNodeVectorMath", "Vector", pv.inputs["Color"]),
    "holdout on the volume socket": lambda f, nt, pv, out: f("ShaderNodeHoldout", "Holdout", out.inputs["Volume"]),
    "gradient texture into emission": lambda f, nt, pv, out: f("ShaderNodeTexGradient", "Fac",
                                                               pv.inputs["Emission Strength"]),
}


@pytest.mark.parametrize("case", sorted(UNSUPPORTED))
def test_unsupported_nodes_are_named(case):
    bs.base_scene()
    mat, nt, out = bs.new_material("odd")
    pv = nt.nodes.new("ShaderNodeVolumePrincipled")
    pv.inputs["Density"].default_value = 0.5
    nt.links.new(pv.outputs["Volume"], out.inputs["Volume"])
    UNSUPPORTED[case](_unsupported(nt, pv, out, "Odd One"), nt, pv, out)
    bs.cube_with(mat)
    try:
        _, warnings = read()
    except SceneError as exc:  # nothing left to render: the reason is in the error
        warnings = [str(exc)]
    assert any("'Odd One'" in w and ("not understood" in w or "not modelled" in w) for w in warnings), warnings


@pytest.mark.parametrize("node_type", ["ShaderNodeVolumeScatter", "ShaderNodeVolumeCoefficients"])
@pytest.mark.parametrize("phase", ["FOURNIER_FORAND", "DRAINE", "RAYLEIGH", "MIE"])
def test_other_phase_functions_are_read(phase, node_type):
    from participating_media.core.numerics import phase as ph

    bs.base_scene()
    mat, nt, out = bs.new_material("phase")
    sc = nt.nodes.new(node_type)
    sc.name, sc.phase = "My Scatter", phase
    inp = {sock.identifier: sock for sock in sc.inputs}  # by name, Blender finds only the enabled ones
    inp["Anisotropy"].default_value, inp["Alpha"].default_value = 0.3, 0.7
    inp["Diameter"].default_value, inp["Backscatter"].default_value, inp["IOR"].default_value = 8.0, 0.05, 1.2
    if node_type == "ShaderNodeVolumeCoefficients":
        inp["Scatter Coefficients"].default_value = (0.5, 0.5, 0.5)
    nt.links.new(sc.outputs[0], out.inputs["Volume"])
    bs.cube_with(mat)
    scene, warnings = read()
    expected = {"RAYLEIGH": ph.Rayleigh(), "DRAINE": ph.Draine(0.3, 0.7), "MIE": ph.Mie(8.0),
                "FOURNIER_FORAND": ph.FournierForand(0.05, 1.2)}[phase]
    got = scene.media[0].phase
    assert type(got) is type(expected)
    np.testing.assert_allclose(got.code, expected.code, rtol=1e-6)  # float32 sockets
    assert scene.media[0].g == pytest.approx(expected.g, abs=1e-5)
    assert not any("phase" in w for w in warnings), warnings


def test_emission_is_read_as_cycles_computes_it():
    """Principled Volume's Emission Strength x Color plus its blackbody (sigma_SB 1e-6 / pi
    x mix(1, T^4, Intensity) x Tint x blackbody colour) plus an Emission node through an Add
    Shader: one emission (W/(m^3 sr)), not multiplied by the density."""
    from participating_media.operators.blender_units import blackbody_rgb

    bs.base_scene()
    mat, nt, out = bs.new_material("glow")
    pv = nt.nodes.new("ShaderNodeVolumePrincipled")
    pv.inputs["Density"].default_value = 3.0
    pv.inputs["Emission Strength"].default_value = 2.0
    pv.inputs["Emission Color"].default_value = (1.0, 0.5, 0.25, 1.0)
    pv.inputs["Blackbody Intensity"].default_value = 0.5
    pv.inputs["Blackbody Tint"].default_value = (1.0, 0.8, 0.6, 1.0)
    pv.inputs["Temperature"].default_value = 1800.0
    em = nt.nodes.new("ShaderNodeEmission")
    em.inputs["Color"].default_value = (0.2, 0.4, 0.6, 1.0)
    em.inputs["Strength"].default_value = 0.5
    add = nt.nodes.new("ShaderNodeAddShader")
    nt.links.new(pv.outputs["Volume"], add.inputs[0])
    nt.links.new(em.outputs[0], add.inputs[1])
    nt.links.new(add.outputs[0], out.inputs["Volume"])
    bs.cube_with(mat)
    scene, warnings = read()
    bb = 5.670373e-8 * 1e-6 / math.pi * (0.5 + 0.5 * 1800.0**4) * np.array([1.0, 0.8, 0.6]) * blackbody_rgb(1800.0)
    expected = 2.0 * np.array([1.0, 0.5, 0.25]) + bb + 0.5 * np.array([0.2, 0.4, 0.6])
    assert len(scene.media) == 1
    np.testing.assert_allclose(scene.media[0].emission, expected, rtol=1e-6)
    np.testing.assert_allclose(scene.media[0].sigma_t, 3.0 * np.ones(3))
    assert not any("emission" in w.lower() for w in warnings), warnings


def test_emission_from_grids_follows_the_voxels(tmp_path):
    """Emission Strength from a grid, blackbody from the Temperature Attribute: per voxel,
    and Object space scales the emission as it scales the density."""
    from participating_media.operators.blender_units import blackbody_rgb

    bs.base_scene()
    dens, temp = bs.blob(), bs.blob(width=40.0)
    path = bs.write_grids(tmp_path / "fire.vdb", {"density": dens, "temperature": temp})
    mat, nt, pv = bs.principled("fire", scale=4.0, color=(0.0, 0.0, 0.0))
    nt.links.new(bs.attribute(nt, "density", 3.0), pv.inputs["Emission Strength"])
    pv.inputs["Emission Color"].default_value = (1.0, 0.5, 0.2, 1.0)
    pv.inputs["Blackbody Intensity"].default_value = 1.0
    pv.inputs["Temperature"].default_value = 1500.0
    pv.inputs["Temperature Attribute"].default_value = "temperature"
    obj = bs.volume_object("fire", path, mat)
    obj.scale = (2.0, 2.0, 2.0)
    scene, _ = read()
    k = 0.5  # Object space, scale 2: 1 / |M (1, 1, 1) / sqrt 3|
    t = 1500.0 * temp[10, 10, 10]
    bb = 5.670373e-8 * 1e-6 / math.pi * t**4 * blackbody_rgb(t)
    # at the centre of voxel 10 (padded index 11) trilinear sampling returns the voxel itself
    x = scene.media[0].density.index_to_world @ np.array([11.0, 11.0, 11.0, 1.0])
    sigma_t = sum(m.density.sample(x[None, :3])[0] * m.sigma_t for m in scene.media)
    e = sum(m.density.sample(x[None, :3])[0] * m.emission_rgb for m in scene.media)
    np.testing.assert_allclose(sigma_t, 4.0 * k * dens[10, 10, 10], rtol=1e-4)
    np.testing.assert_allclose(e, k * (3.0 * dens[10, 10, 10] * np.array([1.0, 0.5, 0.2]) + bb), rtol=1e-4)


@pytest.mark.parametrize("what", ["muted", "group"])
def test_muted_and_groups_are_named(what):
    bs.base_scene()
    mat, nt, out = bs.new_material("glow")
    pv = nt.nodes.new("ShaderNodeVolumePrincipled")
    pv.name = "Glow"
    target = "'Glow'"
    nt.links.new(pv.outputs["Volume"], out.inputs["Volume"])
    if what == "muted":
        m = nt.nodes.new("ShaderNodeMath")
        m.name, m.mute, target = "Quiet", True, "'Quiet'"
        nt.links.new(m.outputs[0], pv.inputs["Density"])
    else:
        group = bpy.data.node_groups.new("grp", "ShaderNodeTree")
        group.interface.new_socket("Value", in_out="OUTPUT", socket_type="NodeSocketFloat")
        g = nt.nodes.new("ShaderNodeGroup")
        g.node_tree, g.name, target = group, "Packed", "'Packed'"
        nt.links.new(g.outputs[0], pv.inputs["Density"])
    bs.cube_with(mat)
    _, warnings = read()
    assert any(target in w for w in warnings), warnings


# --------------------------------------------------------------------------- visibility


def test_render_visibility_is_cycles(tmp_path):
    sc = bs.base_scene()
    path = bs.write_grids(tmp_path / "b.vdb", {"density": bs.blob(8)})
    mat, _, _ = bs.principled("m", scale=2.0)
    for i, name in enumerate(["shown", "render-hidden", "viewport-hidden", "eye-hidden"]):
        bs.volume_object(name, path, mat).location = (i, 0, 0)
    bpy.data.objects["render-hidden"].hide_render = True
    bpy.data.objects["viewport-hidden"].hide_viewport = True
    bpy.data.objects["eye-hidden"].hide_set(True)
    for name, prop in (("Excluded", "exclude"), ("NoRender", "hide_render")):
        coll = bpy.data.collections.new(name)
        sc.collection.children.link(coll)
        bs.volume_object(f"in-{name}", path, mat, collection=coll)
        if prop == "exclude":
            sc.view_layers[0].layer_collection.children[name].exclude = True
        else:
            coll.hide_render = True
    for name in ("lamp", "lamp-hidden", "lamp-no-volume-rays"):
        bs.link(bpy.data.objects.new(name, bpy.data.lights.new(name, "POINT"))).data.shadow_soft_size = 0.0
    bpy.data.objects["lamp-hidden"].hide_render = True
    bpy.data.objects["lamp-no-volume-rays"].visible_volume_scatter = False
    scene, warnings = read(sc)
    assert sorted(m.name for m in scene.media) == ["eye-hidden", "shown", "viewport-hidden"]
    assert len(scene.lights) == 2  # the sun and 'lamp'
    said = " | ".join(warnings)
    for expected in ("'render-hidden' is not rendered: hidden for render",
                     "'in-Excluded' is not rendered: collection 'Excluded' is excluded",
                     "'in-NoRender' is not rendered: collection 'NoRender' is hidden for render",
                     "'lamp-hidden' is not rendered", "light 'lamp-no-volume-rays': its volume-scatter"):
        assert expected in said, said


def test_material_less_volume_is_cycles_default_volume(tmp_path):
    bs.base_scene()
    path = bs.write_grids(tmp_path / "b.vdb", {"density": bs.blob(8), "heat": 3 * bs.blob(8)})
    bpy.ops.object.volume_import(filepath=str(path))  # Blender's own importer: no material
    scene, warnings = read()
    (med,) = scene.media
    np.testing.assert_allclose(med.sigma_s, 0.5)
    np.testing.assert_allclose(med.sigma_a, 0.5)
    assert med.g == 0.0 and med.density.max_density == pytest.approx(bs.blob(8).max(), rel=1e-6)
    assert any("has no material: read as Cycles' default volume" in w for w in warnings)
    # a Principled Volume reading a grid through its own Density Attribute only
    mat, nt, out = bs.new_material("own attribute only")
    pv = nt.nodes.new("ShaderNodeVolumePrincipled")
    pv.inputs["Density Attribute"].default_value = "heat"
    nt.links.new(pv.outputs["Volume"], out.inputs["Volume"])
    bpy.context.active_object.data.materials.append(mat)
    again, _ = read()
    (med,) = again.media
    assert med.density.max_density * med.sigma_s[0] == pytest.approx(0.5 * 3 * bs.blob(8).max(), rel=1e-5)


def test_default_volume_without_a_density_grid_is_refused_with_the_reason(tmp_path):
    bs.base_scene()
    path = bs.write_grids(tmp_path / "t.vdb", {"temperature": bs.blob(8)})
    bpy.ops.object.volume_import(filepath=str(path))
    with pytest.raises(SceneError, match="no float grid named 'density' for Cycles' default volume"):
        read()


def test_light_nodes_and_exposure_are_read():
    from participating_media.operators import blender_units

    sc = bs.base_scene()
    bs.cube_with(bs.scatter_absorb_fog(), size=2.0)
    light = bpy.data.lights.new("Lamp", "POINT")
    light.energy, light.shadow_soft_size, light.exposure = 100.0, 0.0, 1.0
    light.color = (1.0, 0.5, 1.0)
    em = light.node_tree.nodes["Emission"]
    em.inputs["Color"].default_value = (0.5, 1.0, 0.25, 1.0)
    em.inputs["Strength"].default_value = 3.0
    bs.link(bpy.data.objects.new("Lamp", light))
    light.use_temperature, light.temperature = True, 3000.0
    sc.objects["Sun"].data.node_tree.links.clear()
    scene, warnings = read(sc)
    point = next(x for x in scene.lights if x.kind == "point")
    expected = blender_units.point_power_to_intensity(100.0) * 2.0 * 3.0 * np.array([0.5, 0.5, 0.25])
    np.testing.assert_allclose(point.intensity, expected * blender_units.blackbody_rgb(3000.0))
    sun = next(x for x in scene.lights if x.kind == "sun")
    assert np.all(sun.irradiance == 0)
    said = " | ".join(warnings)
    assert "light 'Sun': its Light Output has nothing" in said


def test_blackbody_colour_is_luminance_normalised():
    from participating_media.core.evaluation.metrics import LUMA
    from participating_media.operators.blender_units import blackbody_rgb

    rgb = blackbody_rgb(np.array([2000.0, 4000.0, 6500.0, 10000.0]))
    np.testing.assert_allclose(rgb @ LUMA, 1.0, rtol=1e-3)  # Y of Rec.709 (LUMA rounds it)
    assert np.all(np.diff(rgb[:, 2]) > 0) and np.all(np.diff(rgb[:, 0]) < 0)  # warm to cold
    np.testing.assert_allclose(blackbody_rgb(6500.0), 1.0, atol=0.05)  # near D65 white
    np.testing.assert_allclose(blackbody_rgb(20000.0), blackbody_rgb(12000.0))  # clamped as in Cycles


def test_vdb_sequence_follows_the_frame(tmp_path):
    """Import OpenVDB on one file of a numbered run makes a sequence, as Blender's own
    importer does; each frame reads its own file."""
    import participating_media as pm
    from participating_media.operators.import_volume import vdb_sequence

    sc = bs.base_scene(size=16)
    for k, centre in ((4, 5.0), (5, 9.5), (6, 14.0)):
        bs.write_grids(tmp_path / f"puff_{k:04d}.vdb", {"density": bs.blob(20, centre=centre)})
    (tmp_path / "puff_0009.vdb").write_bytes(b"")  # not consecutive: not part of the run
    assert vdb_sequence(tmp_path / "puff_0005.vdb") == (3, 4)
    assert vdb_sequence(tmp_path / "alone.vdb") == (1, 0)
    pm.register()
    try:
        assert bpy.ops.participating_media.import_vdb(filepath=str(tmp_path / "puff_0005.vdb")) == {"FINISHED"}
    finally:
        pm.unregister()
    vol = bpy.context.active_object.data
    assert vol.is_sequence and vol.frame_duration == 3 and vol.frame_start == 1 and vol.frame_offset == 3
    centres = []
    for frame in (1, 2, 3):
        sc.frame_set(frame)
        scene, _ = read(sc)
        g = scene.media[0].density
        d = g.data.sum(axis=(0, 1))
        centres.append(float((d * np.arange(len(d))).sum() / d.sum()))
    assert centres[0] < centres[1] < centres[2] and centres[2] - centres[0] > 6


def test_world_lighting_can_be_left_out_and_says_so():
    sc = bs.base_scene(world=(0.3, 0.3, 0.3))
    bs.cube_with(bs.scatter_absorb_fog(), size=2.0)
    scene, _ = scene_from_blender(sc, bpy.context.evaluated_depsgraph_get(), world_lighting=True)
    assert sum(lt.kind == "world_sample" for lt in scene.lights) == 32  # |g| = 0.3: 32 directions
    plain, said = read(sc)  # off by default
    assert not [lt for lt in plain.lights if lt.kind == "world_sample"]
    np.testing.assert_allclose(plain.background, 0.3)
    assert any("not scattered into it" in w and "world_lighting=True" in w for w in said)


def test_grids_of_different_extents_share_one_lattice(tmp_path):
    """A grid whose active box is smaller than the others' is resampled onto the largest
    grid's lattice (exactly, at coinciding voxel centres)."""
    bs.base_scene()
    d = bs.blob(20)
    t = np.zeros_like(d)
    t[5:15, 6:14, 4:16] = 2.0 * d[5:15, 6:14, 4:16]
    path = bs.write_grids(tmp_path / "two.vdb", {"density": d, "temperature": t})
    mat, _, _ = bs.principled("both", grid="density", scale=1.0, color=(0.5, 0.5, 0.5),
                               density_attribute="temperature")
    bs.volume_object("both", path, mat)
    scene, _ = read()
    (med,) = scene.media
    field = med.density.data[1:-1, 1:-1, 1:-1] * med.sigma_s[0]  # unpadded, x 0.5 colour
    np.testing.assert_allclose(field, 0.5 * d * t, atol=1e-5)


def test_volume_coefficients_node_is_read():
    bs.base_scene()
    mat, nt, out = bs.new_material("coeffs")
    vc = nt.nodes.new("ShaderNodeVolumeCoefficients")
    vc.inputs["Scatter Coefficients"].default_value = (0.5, 0.4, 0.3)
    vc.inputs["Absorption Coefficients"].default_value = (0.1, 0.2, 0.3)
    vc.inputs["Anisotropy"].default_value = 0.3
    nt.links.new(vc.outputs[0], out.inputs["Volume"])
    bs.cube_with(mat)
    scene, _ = read()
    (med,) = scene.media
    np.testing.assert_allclose(med.sigma_s, [0.5, 0.4, 0.3], rtol=1e-6)
    np.testing.assert_allclose(med.sigma_a, [0.1, 0.2, 0.3], rtol=1e-6)
    assert med.g == pytest.approx(0.3)
    vc.phase = "RAYLEIGH"
    scene, _ = read()
    assert type(scene.media[0].phase).__name__ == "Rayleigh" and scene.media[0].g == 0.0


def test_lens_shift_moves_the_window():
    from participating_media.core.model.camera import Camera
    from participating_media.core.model.shifted_camera import ShiftedCamera

    plain = Camera.look_at((0, -5, 0), (0, 0, 0), 0.8, 40, 20)
    same = ShiftedCamera(plain.to_world, plain.fov_x, 40, 20, offset=(0.0, 0.0))
    np.testing.assert_allclose(same.rays()[1], plain.rays()[1])
    cam = ShiftedCamera(plain.to_world, plain.fov_x, 40, 20, offset=(0.25, -0.5))
    tx, ty = cam.tan_half_fov
    # the image centre now looks a quarter width right and half a height down
    centre = cam.pixel_to_direction() @ np.array([20.0, 10.0, 1.0])
    right, up, fwd = plain.to_world[:3, 0], plain.to_world[:3, 1], -plain.to_world[:3, 2]
    np.testing.assert_allclose(centre, fwd + right * 2 * tx * 0.25 - up * 2 * ty * 0.5, atol=1e-12)
    p = np.array([[0.3, 0.0, -0.2]])
    np.testing.assert_allclose(cam.pixel_to_direction() @ np.array([*cam.project(p)[0], 1.0]) * 5.0,
                               p[0] - cam.position, rtol=1e-9)


def test_blender_shift_is_read_with_its_fit():
    sc = bs.base_scene()
    sc.render.resolution_x, sc.render.resolution_y = 48, 32
    cam = sc.camera.data
    cam.shift_x, cam.shift_y = 0.1, -0.05
    scene, warnings = read(sc)
    assert scene.camera.offset == pytest.approx((0.1, -0.05 * 48 / 32))  # Auto: the width is fitted
    cam.sensor_fit = "VERTICAL"
    scene, _ = read(sc)
    assert scene.camera.offset == pytest.approx((0.1 * 32 / 48, -0.05))
    assert not [w for w in warnings if "shift" in w]


def test_shifted_camera_round_trips_through_blender():
    from participating_media.core.model.media import BoxDensity, Medium
    from participating_media.core.model.scene import Scene
    from participating_media.core.model.shifted_camera import ShiftedCamera
    from participating_media.operators.scene_to_blender import build_blender_scene, remove_blender_scene

    base = bs.base_scene()
    cam = ShiftedCamera(base.camera.matrix_world, 0.7, 40, 24, offset=(0.1, -0.2))
    model = Scene(cam, (), (Medium(BoxDensity((-1, -1, -1), (1, 1, 1)), 0.5, 0.1),))
    built = build_blender_scene(model)
    try:
        back, _ = scene_from_blender(built.scene, bpy.context.evaluated_depsgraph_get())
    finally:
        remove_blender_scene(built)
    assert back.camera.offset == pytest.approx((0.1, -0.2))
    np.testing.assert_allclose(back.camera.pixel_to_direction(), cam.pixel_to_direction(), atol=1e-6)


def test_collection_instances_are_read_where_they_are_placed(tmp_path):
    """An Empty instancing a collection (excluded from the view layer itself, as users
    keep their assets) renders its volume at the Empty's transform, as Cycles does."""
    sc = bs.base_scene()
    path = bs.write_grids(tmp_path / "b.vdb", {"density": bs.blob(8)})
    mat, _, _ = bs.principled("m", scale=2.0)
    assets = bpy.data.collections.new("Assets")
    sc.collection.children.link(assets)
    bs.volume_object("puff", path, mat, collection=assets)
    sc.view_layers[0].layer_collection.children["Assets"].exclude = True
    for i, x in enumerate((-1.0, 1.5)):
        empty = bs.link(bpy.data.objects.new(f"instance{i}", None))
        empty.instance_type, empty.instance_collection = "COLLECTION", assets
        empty.location, empty.scale = (x, 0.0, 0.0), (2.0, 2.0, 2.0)
    scene, _ = read(sc)
    assert len(scene.media) == 2
    centres = sorted(float(np.mean(m.bounds(), axis=0)[0]) for m in scene.media)
    np.testing.assert_allclose(centres, [-1.0, 1.5], atol=0.05)
    # placed by the instance's matrix, scaled by it (Object space)
    lo, hi = scene.media[0].bounds()
    assert (hi - lo)[0] == pytest.approx(2 * 0.08 * 10, rel=0.01)
    assert scene.media[0].sigma_s[0] == pytest.approx(0.8 * 2.0 * 0.5)
