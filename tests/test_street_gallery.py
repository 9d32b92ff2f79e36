"""street in the demo gallery: raymarch and analytic side by side at one exposure, so the
light the fog scatters onto the wall and the ground (analytic's surface term, which
raymarch lacks) shows as a brighter wall and ground in analytic's preview."""

import numpy as np
from participating_media.commands import main
from participating_media.core.model import builtin_scenes
from participating_media.core.numerics.marching import surface_hit


def read_png(path):
    from participating_media.operators.image_io import _oiio

    inp = _oiio().ImageInput.open(str(path))
    pixels = inp.read_image("uint8")
    inp.close()
    return np.asarray(pixels, float)


def test_street_previews_share_one_exposure_and_show_the_glow(tmp_path, capsys):
    assert main(["demo", "--out", str(tmp_path), "--scenes", "street", "--methods", "raymarch", "analytic",
                 "--size", "32", "--device", "cpu", "--skies"]) == 0
    capsys.readouterr()
    ray = read_png(tmp_path / "street_raymarch.png")
    ana = read_png(tmp_path / "street_analytic.png")
    scene = builtin_scenes.build("street", width=32)
    o, d = scene.camera.rays()
    _, _, _, mesh = surface_hit(scene, o.reshape(-1, 3), d.reshape(-1, 3), with_mesh=True)
    mesh = mesh.reshape(ray.shape[:2])
    for k, name in enumerate(("ground", "wall")):
        sel = mesh == k
        assert sel.sum() > 20, name
        # sRGB code values: the surface term adds 12% (wall) to 23% (ground) of the radiance there
        assert ana[sel].mean() > 1.02 * ray[sel].mean(), name
    assert "one exposure per scene" in (tmp_path / "index.md").read_text()
