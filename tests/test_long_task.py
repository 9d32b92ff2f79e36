"""The modal runner's worker: progress, cancellation, errors handed back; and the
operator's synchronous path used by background scripts."""

import math
import time

import pytest

bpy = pytest.importorskip("bpy")

import participating_media as pm
from participating_media.core.numerics.marching import Cancelled
from participating_media.operators.long_task import Job


def slow_work(progress, n=200):
    for i in range(n):
        time.sleep(0.005)
        progress((i + 1) / n)
    return "done"


def test_job_reports_progress_and_result():
    job = Job(slow_work).start()
    while not job.done:
        time.sleep(0.01)
    assert job.result == "done" and job.fraction == 1.0 and job.error is None


def test_job_cancel_stops_the_work():
    job = Job(slow_work).start()
    time.sleep(0.05)
    job.cancel()
    while not job.done:
        time.sleep(0.01)
    assert isinstance(job.error, Cancelled) and job.result is None and job.fraction < 1.0


def test_reference_operator_runs_inline_in_background(tmp_path):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    pm.register()
    try:
        sc = bpy.context.scene
        cam = bpy.data.objects.new("Cam", bpy.data.cameras.new("Cam"))
        sc.collection.objects.link(cam)
        sc.camera = cam
        cam.location, cam.rotation_euler = (0, -5, 0), (math.radians(90), 0, 0)
        bpy.ops.mesh.primitive_cube_add(size=2.0)
        cube = bpy.context.active_object
        mat = bpy.data.materials.new("fog")
        nodes = mat.node_tree.nodes
        nodes.remove(nodes["Principled BSDF"])
        pv = nodes.new("ShaderNodeVolumePrincipled")
        mat.node_tree.links.new(pv.outputs["Volume"], nodes["Material Output"].inputs["Volume"])
        cube.data.materials.append(mat)
        assert bpy.ops.participating_media.render_long(method="absorption_reference", width=8, height=8) == {"FINISHED"}
        img = bpy.data.images["PM absorption_reference"]
        assert max(img.pixels[3::4]) > 0.5  # alpha = 1 - T through a 2 m cube of density 1
    finally:
        pm.unregister()
