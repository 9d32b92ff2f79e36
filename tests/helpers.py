"""What many tests share: the image metric and small Blender scenes built by script.

Imported as ``helpers`` (conftest.py puts tests/ on sys.path)."""

from __future__ import annotations

import math

import numpy as np


def rel_rmse(a, b, mask=None) -> float:
    """sqrt(mean((a - b)^2)) / sqrt(mean(b^2)) over every channel of the pixels in
    ``mask`` (all pixels when None)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    if mask is not None:
        a, b = a[mask], b[mask]
    return float(np.sqrt(np.mean((a - b) ** 2)) / np.sqrt(np.mean(b**2)))


def add_object(name, data):
    """A new object of ``data`` linked to the current scene."""
    import bpy

    obj = bpy.data.objects.new(name, data)
    bpy.context.scene.collection.objects.link(obj)
    return obj


def add_camera(location=(0.0, -5.0, 0.0), rotation=(0.5 * math.pi, 0.0, 0.0), name="Cam"):
    """A perspective camera, made the scene's active one."""
    import bpy

    cam = add_object(name, bpy.data.cameras.new(name))
    cam.location, cam.rotation_euler = location, rotation
    bpy.context.scene.camera = cam
    return cam


def add_fog_cube(size=2.0, location=(0.0, 0.0, 0.0), density=1.0, name="fog"):
    """A mesh cube whose material is a Principled Volume of ``density``."""
    import bpy

    bpy.ops.mesh.primitive_cube_add(size=size, location=location)
    cube = bpy.context.active_object
    mat = bpy.data.materials.new(name)
    nodes = mat.node_tree.nodes
    nodes.remove(nodes["Principled BSDF"])
    pv = nodes.new("ShaderNodeVolumePrincipled")
    pv.inputs["Density"].default_value = density
    mat.node_tree.links.new(pv.outputs["Volume"], nodes["Material Output"].inputs["Volume"])
    cube.data.materials.append(mat)
    return cube


def run_cli(*args, env=None, timeout=600):
    """``cli.py`` in a fresh process, as a user runs it from a shell. In-process bpy tests
    set OCIO in this process's environment once Blender's colour management starts, and
    a child Blender then logs "Using OCIO=..." on every start; a user's shell has no OCIO."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    base = dict(os.environ if env is None else env)
    base.pop("OCIO", None)
    root = Path(__file__).resolve().parents[1]
    return subprocess.run([sys.executable, str(root / "cli.py"), *map(str, args)], capture_output=True, text=True,
                          timeout=timeout, env=base, check=False)
