"""The demo gallery's choice: each built-in scene with the methods made for it, every image
method shown at least once, every cell rendered by the method it names (no skip, no
fallback), and a clear error for a method that does not exist."""

import pytest
from participating_media.commands import demo, main
from participating_media.core import methods
from participating_media.core.model import builtin_scenes


def test_the_gallery_covers_every_scene_and_every_image_method():
    assert set(demo.GALLERY) == set(builtin_scenes.BUILTIN)
    assert demo.missing_from_gallery() == []
    for scene, names in demo.GALLERY.items():
        assert len(set(names)) == len(names), scene
        for name in names:
            assert not methods.get(name).is_reference, (scene, name)


@pytest.mark.parametrize("scene_name", list(demo.GALLERY))
def test_each_gallery_method_renders_its_scene_itself(scene_name):
    """check() accepts every pair, so the gallery shows the named method, not its fallback."""
    from participating_media.operators import pipeline

    scene = builtin_scenes.build(scene_name, width=16)
    for name in demo.gallery_methods(scene_name):
        spec, _, _, requested = pipeline.resolve(scene, name, demo.GALLERY_PARAMS.get((scene_name, name), {}))
        if methods.get(name).choose is None:
            assert spec.name == name and requested is None, (scene_name, name, spec.name)
        else:  # auto renders the method it chose
            assert requested == name


def test_the_gallerys_own_parameters_are_valid_and_cheaper():
    for (scene, name), params in demo.GALLERY_PARAMS.items():
        assert name in demo.GALLERY[scene], (scene, name)
        spec = methods.get(name)
        spec.params(params)  # raises on an unknown name or a value out of range
        for key, value in params.items():  # only ever cheaper than the defaults: a budget, not a look
            cost = next(p.cost for p in spec.parameters if p.name == key)
            assert cost * (value - spec.defaults[key]) < 0, (scene, name, key)


def test_an_unknown_method_is_one_clear_error(tmp_path, capsys):
    assert main(["demo", "--out", str(tmp_path), "--methods", "raymarch", "nosuch", "--skies"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "nosuch" in err[0], err
