"""Blender scenes built the way a user builds them (scripts, not .blend files), for the
tests that read them with the extension and render them with Cycles.

Every scene: an empty factory scene, a camera at (0, -6, 0.3) looking along +Y (50 mm
lens, 36 mm sensor), a black world unless asked, one sun, and the volumes the case adds.
VDB files are written to the test's tmp folder with ``vdb_io``'s OpenVDB module.
"""

from __future__ import annotations

import math

import numpy as np

SIZE = 48


def blob(n: int = 20, centre=None, width: float = 18.0, power: float = 1.0) -> np.ndarray:
    """A smooth blob (nz, ny, nx), values in [0, 1]."""
    c = (n - 1) / 2.0 if centre is None else centre
    z, y, x = np.mgrid[:n, :n, :n].astype(float)
    r2 = (x - c) ** 2 + (y - c) ** 2 + 1.3 * (z - c) ** 2
    return (np.exp(-r2 / width) ** power).astype(np.float32)


def write_grids(path, grids: dict, voxel: float = 0.08, origin=None):
    """A VDB of float grids {name: (nz, ny, nx) array} sharing one transform."""
    from participating_media.operators.vdb_io import openvdb_module

    openvdb = openvdb_module()
    n = next(iter(grids.values())).shape[0]
    origin = np.full(3, -voxel * (n - 1) / 2.0) if origin is None else np.asarray(origin, float)
    m = np.eye(4)
    m[:3, :3] *= voxel
    m[:3, 3] = origin
    out = []
    for name, data in grids.items():
        g = openvdb.FloatGrid()
        g.copyFromArray(np.ascontiguousarray(np.asarray(data, np.float32).transpose(2, 1, 0)))
        g.name = name
        g.transform = openvdb.createLinearTransform(m.T.tolist())
        out.append(g)
    openvdb.write(str(path), grids=out)
    del out
    return path


def base_scene(size: int = SIZE, sun_strength: float = 3.0, world=None):
    """A fresh factory scene with camera and sun; returns bpy.context.scene."""
    import bpy

    bpy.ops.wm.read_factory_settings(use_empty=True)
    sc = bpy.context.scene
    sc.render.resolution_x = sc.render.resolution_y = size
    sc.render.resolution_percentage = 100
    cam = link(bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera")))
    cam.location, cam.rotation_euler = (0.0, -6.0, 0.3), (math.radians(90), 0.0, 0.0)
    sc.camera = cam
    sun = link(bpy.data.objects.new("Sun", bpy.data.lights.new("Sun", "SUN")))
    sun.data.energy, sun.data.angle = sun_strength, 0.0
    sun.rotation_euler = (math.radians(40), math.radians(15), math.radians(30))
    w = bpy.data.worlds.new("World")
    nt = w.node_tree
    bg = nt.nodes.get("Background") or nt.nodes.new("ShaderNodeBackground")
    bg.inputs["Color"].default_value = (*(world if world is not None else (0.0, 0.0, 0.0)), 1.0)
    bg.inputs["Strength"].default_value = 1.0
    sc.world = w
    return sc


def link(obj, collection=None):
    import bpy

    (collection or bpy.context.scene.collection).objects.link(obj)
    return obj


def volume_object(name: str, path, material=None, collection=None):
    """A Volume object reading ``path`` (what Add > Volume > Import OpenVDB makes),
    full-precision voxels, no clipping (Cycles' 0.001 default would cut thin wisps)."""
    import bpy

    vol = bpy.data.volumes.new(name)
    vol.filepath = str(path)
    vol.render.precision = "FULL"
    vol.render.clipping = 0.0
    if material is not None:
        vol.materials.append(material)
    return link(bpy.data.objects.new(name, vol), collection)


def new_material(name: str):
    import bpy

    mat = bpy.data.materials.new(name)
    nt = mat.node_tree
    nt.nodes.clear()
    out = nt.nodes.new("ShaderNodeOutputMaterial")
    return mat, nt, out


def attribute(nt, grid: str, scale: float | None = None):
    """Attribute(grid).Fac, times ``scale`` through a Math node when given: the socket."""
    a = nt.nodes.new("ShaderNodeAttribute")
    a.attribute_type, a.attribute_name = "GEOMETRY", grid
    if scale is None:
        return a.outputs["Fac"]
    mul = nt.nodes.new("ShaderNodeMath")
    mul.operation = "MULTIPLY"
    mul.inputs[1].default_value = scale
    nt.links.new(a.outputs["Fac"], mul.inputs[0])
    return mul.outputs["Value"]


def principled(name: str, grid: str = "density", scale: float = 6.0, color=(0.8, 0.8, 0.8),
               absorption=(0.0, 0.0, 0.0), g: float = 0.2, density_attribute: str = ""):
    """Principled Volume, Density = Attribute(grid) x scale (the wiring Cycles renders)."""
    mat, nt, out = new_material(name)
    pv = nt.nodes.new("ShaderNodeVolumePrincipled")
    pv.inputs["Density Attribute"].default_value = density_attribute
    pv.inputs["Color"].default_value = (*color, 1.0)
    pv.inputs["Absorption Color"].default_value = (*absorption, 1.0)
    pv.inputs["Anisotropy"].default_value = g
    nt.links.new(attribute(nt, grid, scale), pv.inputs["Density"])
    nt.links.new(pv.outputs["Volume"], out.inputs["Volume"])
    return mat, nt, pv


def scatter_absorb_fog(name: str = "fog", scatter=(0.9, 0.7, 0.5), scatter_density=0.6,
                       absorb=(0.4, 0.6, 0.8), absorb_density=0.3, g=0.3, mix: float | None = None):
    """Volume Scatter + Volume Absorption through an Add Shader (or a Mix Shader of
    factor ``mix``): the classic pre-Principled fog material."""
    mat, nt, out = new_material(name)
    sc = nt.nodes.new("ShaderNodeVolumeScatter")
    sc.inputs["Color"].default_value = (*scatter, 1.0)
    sc.inputs["Density"].default_value = scatter_density
    sc.inputs["Anisotropy"].default_value = g
    ab = nt.nodes.new("ShaderNodeVolumeAbsorption")
    ab.inputs["Color"].default_value = (*absorb, 1.0)
    ab.inputs["Density"].default_value = absorb_density
    if mix is None:
        join = nt.nodes.new("ShaderNodeAddShader")
        nt.links.new(sc.outputs[0], join.inputs[0])
        nt.links.new(ab.outputs[0], join.inputs[1])
    else:
        join = nt.nodes.new("ShaderNodeMixShader")
        join.inputs["Fac"].default_value = mix
        nt.links.new(sc.outputs[0], join.inputs[1])
        nt.links.new(ab.outputs[0], join.inputs[2])
    nt.links.new(join.outputs[0], out.inputs["Volume"])
    return mat


def cube_with(material, size=2.0, location=(0, 0, 0)):
    import bpy

    bpy.ops.mesh.primitive_cube_add(size=size, location=location)
    obj = bpy.context.active_object
    obj.data.materials.clear()
    obj.data.materials.append(material)
    return obj


def mesh_to_volume(obj, density: float = 1.0, voxel: float = 0.08, material=None):
    """A Geometry Nodes modifier: Mesh to Volume (the object becomes a fog volume), then
    Set Material when given (the volume Mesh to Volume makes carries no material)."""
    import bpy

    ng = bpy.data.node_groups.new("mesh to volume", "GeometryNodeTree")
    ng.interface.new_socket("Geometry", in_out="INPUT", socket_type="NodeSocketGeometry")
    ng.interface.new_socket("Geometry", in_out="OUTPUT", socket_type="NodeSocketGeometry")
    gi, go = ng.nodes.new("NodeGroupInput"), ng.nodes.new("NodeGroupOutput")
    m2v = ng.nodes.new("GeometryNodeMeshToVolume")
    m2v.inputs["Density"].default_value = density
    if "Resolution Mode" in m2v.inputs:
        m2v.inputs["Resolution Mode"].default_value = "Size"
    m2v.inputs["Voxel Size"].default_value = voxel
    ng.links.new(gi.outputs[0], m2v.inputs["Mesh"])
    last = m2v.outputs[0]
    if material is not None:
        setm = ng.nodes.new("GeometryNodeSetMaterial")
        setm.inputs["Material"].default_value = material
        ng.links.new(last, setm.inputs["Geometry"])
        last = setm.outputs["Geometry"]
    ng.links.new(last, go.inputs[0])
    obj.modifiers.new("Mesh to Volume", "NODES").node_group = ng
    return ng


def emissive_fire(tmp_path, color=(0.0, 0.0, 0.0), scale=1.3):
    """A VDB fire: Principled Volume, Density = density x 4, Emission Strength = density x 3
    (colour (1, 0.5, 0.2)) plus blackbody at Temperature 1500 K x the 'temperature' grid,
    scattering ``color`` (black: an emitting, absorbing medium), Object space at ``scale``."""
    path = write_grids(tmp_path / "fire.vdb", {"density": blob(), "temperature": blob(width=40.0)})
    mat, nt, pv = principled("fire", scale=4.0, color=color)
    nt.links.new(attribute(nt, "density", 3.0), pv.inputs["Emission Strength"])
    pv.inputs["Emission Color"].default_value = (1.0, 0.5, 0.2, 1.0)
    pv.inputs["Blackbody Intensity"].default_value = 1.0
    pv.inputs["Temperature"].default_value = 1500.0
    pv.inputs["Temperature Attribute"].default_value = "temperature"
    obj = volume_object("fire", path, mat)
    obj.scale = (scale, scale, scale)
    return obj
