"""The stability scenes of issue 9's shadow methods (dsm, tfm, and raymarch with a
light-transmittance provider), shared so each method marks the same cases inside or
outside its claimed range: a sun grazing the slatted plate, a thin dense layer over the
smoke, a cloud with hard edges (binary voxels), alongside the methods' own cases (few
steps, epsilon 0 to 0.2, map sizes down to 16)."""

from __future__ import annotations

import numpy as np

from ..model import builtin_scenes
from ..model.lights import SunLight
from ..model.media import BoxDensity, Medium
from ..model.scene import Scene

#: the sun's elevation above the plate in the grazing case (degrees)
GRAZING_DEG = 2.0


def grazing_shafts(width: int = 24, height: int = 18) -> Scene:
    """shafts lit by a sun 2 degrees above the horizon, across the slats."""
    base = builtin_scenes.build("shafts", width, height)
    sun = SunLight(builtin_scenes.sun_direction(GRAZING_DEG, 90.0), 5.0)
    return Scene(base.camera, (sun,), base.media, base.meshes, name="shafts_grazing")


def thin_layer_over_smoke(width: int = 20, height: int = 20) -> Scene:
    """smoke_occluded with a 5 cm layer of optical depth 3 across the sun's rays."""
    smoke = builtin_scenes.build("smoke_occluded", width, height)
    layer = Medium(BoxDensity((-1, -1, 1.9), (1, 1, 1.95)), sigma_s=54.0, sigma_a=6.0, g=0.0, name="layer")
    return Scene(smoke.camera, smoke.lights, smoke.media + (layer,), smoke.meshes, name="thin layer over smoke")


def hard_edged_cloud(width: int = 20, height: int = 20) -> Scene:
    """cloud with its density thresholded to 0 or 1 per voxel (edges one voxel sharp)."""
    base = builtin_scenes.build("cloud", width, height)
    d = (builtin_scenes.cloud_density(32) > 0.3).astype(np.float32)
    med = builtin_scenes.grid_medium(d, 2.6, "hard cloud", color=0.99, density_scale=12.0, anisotropy=0.8)
    return Scene(base.camera, base.lights, (med,), name="hard-edged cloud")
