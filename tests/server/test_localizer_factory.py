"""Building localizers from a request: keys and addresses never from a request, typos refused,
one backend per (name, config)."""
from __future__ import annotations

import pytest

from server.domain_errors import InvalidInput
from server.localizer_factory import LocalizerFactory, check_options
from server.scenes import SceneLibrary


@pytest.fixture
def factory(scenes_dir):
    return LocalizerFactory(SceneLibrary(scenes_dir))


@pytest.mark.parametrize("config,field", [
    ({"api_key": "x"}, "localizer.config.api_key"),
    ({"Authorization": "Bearer x"}, "localizer.config.Authorization"),
    ({"base_url": "http://elsewhere"}, "localizer.config.base_url"),
    ({"temprature": 0.2}, "localizer.config"),          # a typo is refused, not ignored
])
def test_refused_configs_name_the_field(factory, config, field):
    with pytest.raises(InvalidInput) as e:
        factory.get("gemini", config, "demo-sample")
    assert e.value.field == field and e.value.detail


def test_unknown_backend_and_replay_without_an_edit(factory, scenes_dir):
    with pytest.raises(InvalidInput, match="available") as e:
        factory.get("nope", {}, "demo-sample")
    assert e.value.field == "localizer.name"
    with pytest.raises(InvalidInput, match="folder"):
        factory.get("replay", {"folder": "/etc"}, "demo-sample")


def test_one_backend_per_name_and_config(factory):
    a = factory.get("click", {"pixel": [10, 10]}, "demo-sample")
    assert factory.get("click", {"pixel": [10, 10]}, "demo-sample") is a
    assert factory.get("click", {"pixel": [11, 10]}, "demo-sample") is not a


def test_check_options_lists_what_a_backend_takes():
    class Backend:
        def __init__(self, model: str = "m", n: int = 1):
            pass

    check_options("x", Backend(), {"model": "a"})
    with pytest.raises(InvalidInput, match="it takes: model, n"):
        check_options("x", Backend(), {"modle": "a"})
