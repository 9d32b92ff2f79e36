"""The method contract, checked over every registered method (tests/conformance.py)."""

import pytest
from conformance import (
    check_cli_round_trip,
    check_gpu_matches_numpy,
    check_links,
    check_property_round_trip,
    check_renders_finite,
    check_schema,
    check_second_render_is_free,
    check_stability_claims,
    check_sweep_ordered,
    first_claimed_case,
)
from participating_media.core import methods
from participating_media.core.errors import InputError
from participating_media.operators import pipeline

pipeline.load_blender_methods()
ALL = list(methods.all_methods())
#: methods whose renders the fast suite runs (the references' and Cycles' cost minutes)
RENDERED = [n for n, s in methods.all_methods().items() if not s.is_reference]


@pytest.mark.parametrize("name", ALL)
def test_schema_links_and_sweep(name):
    spec = methods.get(name)
    check_schema(spec)
    check_links(spec)
    check_sweep_ordered(spec)


@pytest.mark.parametrize("name", ALL)
def test_parameters_round_trip_through_the_cli(name):
    check_cli_round_trip(methods.get(name))


def test_parameters_round_trip_through_the_panel(blank):
    for name in ALL:
        check_property_round_trip(methods.get(name), blank.scene)


@pytest.mark.parametrize("name", ALL)
def test_check_agrees_with_the_stability_claims(name):
    check_stability_claims(methods.get(name))


@pytest.mark.parametrize("name", RENDERED)
def test_a_claimed_case_renders_finite(name):
    spec = methods.get(name)
    case = first_claimed_case(spec)
    if case is None:
        pytest.skip(f"{name} declares no stability case inside its range")
    check_renders_finite(spec, case)


@pytest.mark.parametrize("name", RENDERED)
def test_gpu_matches_numpy(name, gpu):
    from participating_media import gpu_shaders

    spec = methods.get(name)
    if gpu_shaders.implementation(name) is None:
        pytest.skip(f"{name} has no GPU family")
    case = first_claimed_case(spec)
    check_gpu_matches_numpy(spec, case)
    check_second_render_is_free(spec, case)


@pytest.mark.slow
@pytest.mark.parametrize("name", RENDERED)
def test_every_stability_case_renders_finite(name):
    spec = methods.get(name)
    for case in spec.stability() if spec.stability else []:
        try:
            check_renders_finite(spec, case)
        except InputError:
            assert not case.inside_range, (name, case.label)
