"""The registry of named components: every detector resolves, lookups are lazy, mistakes are named."""

from __future__ import annotations

import subprocess
import sys
import types

import pytest

from convoy.perception.detector import Detector
from convoy.perception.registry import DETECTORS, Registry
from convoy.perception.settings import DetectorSettings
from convoy.settings import ConfigError, build


@pytest.mark.parametrize("name", list(DETECTORS))
def test_every_detector_name_resolves_to_a_factory_in_its_module(name):
    factory = DETECTORS[name]
    assert callable(factory)
    if isinstance(factory, type):
        assert issubclass(factory, Detector) and factory.name == name


def test_the_papers_detectors_baselines_and_ours_are_registered():
    assert set(DETECTORS) == {
        "reduced_yolo",
        "wide_yolo",
        "tiny_yolov2",
        "vgg16a",
        "vgg16b",
        "vgg16c",
        "vgg15",
        "vgg8",
        "rrolo",
        "mdpm",
        "model_free",
    }


def test_unknown_name_is_a_config_error_listing_the_known_ones():
    with pytest.raises(ConfigError, match="detector.name must be one of mdpm, model_free, .*, got 'yolo9000'"):
        DETECTORS.create("yolo9000", DetectorSettings(), ".")
    with pytest.raises(KeyError):
        DETECTORS["yolo9000"]


def test_settings_name_the_allowed_detectors():
    with pytest.raises(
        ConfigError, match=r"robots/x\.toml: detector\.name must be one of 'mdpm', .*'reduced_yolo'.*, got 'yolo9000'"
    ):
        build(DetectorSettings, {"name": "yolo9000"}, source="robots/x.toml", prefix="detector")


def _widget(settings, config_dir):
    return ("widget", settings, config_dir)


@pytest.mark.parametrize(
    "table, name, message",
    [
        ({}, "a", r"defined in .*; add 'a': '.*' to the widget table"),
        ({"a": "somewhere.else"}, "a", r"\(it names somewhere\.else\)"),
    ],
)
def test_register_refuses_a_name_the_table_does_not_place_here(table, name, message):
    with pytest.raises(ValueError, match=message):
        Registry("widget", table).register(name)(_widget)


def test_register_twice_is_refused_and_lookup_returns_the_factory():
    reg = Registry("widget", {"a": __name__})
    reg.register("a")(_widget)
    assert reg["a"] is _widget and reg.create("a", 1, 2) == ("widget", 1, 2)
    with pytest.raises(ValueError, match="already registered"):
        reg.register("a")(_widget)


def test_a_module_that_does_not_register_its_name_is_named(monkeypatch):
    monkeypatch.setitem(sys.modules, "convoy_fake_widgets", types.ModuleType("convoy_fake_widgets"))
    reg = Registry("widget", {"b": "convoy_fake_widgets"})
    assert list(reg) == ["b"]  # names need no import
    with pytest.raises(LookupError, match="convoy_fake_widgets does not register widget 'b'"):
        reg["b"]


def test_listing_names_and_running_onnx_never_import_torch():
    code = (
        "import sys\n"
        "from convoy.cli.main import build_parser\n"
        "from convoy.perception.detector import REPO_WEIGHTS, create\n"
        "from convoy.perception.settings import DetectorSettings\n"
        "build_parser('eval')\n"
        "assert 'torch' not in sys.modules, 'listing'\n"
        "create(DetectorSettings(), REPO_WEIGHTS.parent)\n"
        "assert 'torch' not in sys.modules, 'onnx detector'\n"
        "from convoy.perception.registry import DETECTORS\n"
        "DETECTORS['rrolo']\n"
        "assert 'torch' in sys.modules\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)
