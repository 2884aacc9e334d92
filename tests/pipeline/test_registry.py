"""pipeline/registry.py: every backend of every kind resolves, and options are validated by its
config class (an unknown option or a wrong type is refused naming it)."""
import pytest
from pydantic import BaseModel

import pipeline.localize  # noqa: F401  (registers the localizers)
import pipeline.segment  # noqa: F401  (registers the segmenters)
from pipeline import registry
from pipeline.errors import InputError


def test_every_registered_backend_resolves_its_factory_and_config_class():
    import vehicle.pose  # noqa: F401  (registers the pose sources; vehicle -> pipeline)
    seen = {}
    for kind in registry.KINDS:
        for e in registry.entries(kind):
            assert callable(registry.factory(kind, e.name)), (kind, e.name)
            cls = registry.config_class(kind, e.name)
            assert isinstance(cls, type) and issubclass(cls, BaseModel), (kind, e.name)
            assert e.description, (kind, e.name)
        seen[kind] = registry.names(kind)
    assert {"tabletop", "sam", "sam-http"} <= set(seen["segmenter"])
    assert {"click", "gemini", "replay", "consensus", "molmo"} <= set(seen["localizer"])
    assert {"vehicle", "sitl-truth", "udp-pose"} <= set(seen["pose_source"])


def test_an_unknown_option_is_refused_naming_it_and_the_valid_ones():
    with pytest.raises(registry.OptionsError) as ei:
        registry.validate_options("segmenter", "tabletop", {"grabcut_iter": 2})
    assert ei.value.field == "segmenter.tabletop.grabcut_iter"
    assert "'grabcut_iter'" in ei.value.problem and "grabcut_iters" in ei.value.problem
    with pytest.raises(InputError, match="no_such_option.*gemini takes: .*timeout_s"):
        registry.validate_options("localizer", "gemini", {"no_such_option": 1})


def test_a_wrong_type_is_refused_naming_the_field_and_strings_are_coerced():
    with pytest.raises(registry.OptionsError) as ei:
        registry.validate_options("segmenter", "tabletop", {"plane_iters": "many"})
    assert ei.value.field == "segmenter.tabletop.plane_iters"
    with pytest.raises(registry.OptionsError, match="timeout_s"):
        registry.validate_options("localizer", "gemini", {"timeout_s": -1})
    assert registry.validate_options("segmenter", "tabletop", {"refine": "false", "use_gravity": "true"}) == \
        {"refine": False, "use_gravity": True}
    assert registry.validate_options("localizer", "openai", {"timeout_s": "30"}) == {"timeout_s": 30.0}


def test_consensus_passes_the_inner_backends_options_on():
    out = registry.validate_options("localizer", "consensus", {"n": "3", "backend": "gemini", "model": "m"})
    assert out == {"n": 3, "backend": "gemini", "model": "m"}


def test_getters_sit_on_the_registry():
    from pipeline.localize import available_localizers, get_localizer
    from pipeline.localize.catalog import DESCRIPTIONS, kind_of
    from pipeline.segment import available_segmenters, get_segmenter
    assert available_segmenters() == registry.names("segmenter")
    assert available_localizers() == registry.names("localizer")
    assert set(DESCRIPTIONS) == set(available_localizers())
    assert kind_of("molmo") == "pointer" and kind_of("nano-banana") == "editor" and kind_of("replay") == "replay"
    assert get_segmenter("tabletop", grabcut_iters="3").config.grabcut_iters == 3
    with pytest.raises(InputError, match="unknown backend 'nope'; available: .*gemini"):
        get_localizer("nope")
    with pytest.raises(InputError, match="unknown option"):
        get_segmenter("sam-http", adress="http://x")


def test_registering_a_backend_without_a_config_class_passes_its_options_on():
    from pipeline.segment import get_segmenter, register_segmenter
    register_segmenter("test-echo", lambda **kw: kw, description="test")
    try:
        assert get_segmenter("test-echo", a="1") == {"a": "1"}
    finally:
        registry._ENTRIES.pop(("segmenter", "test-echo"))
