"""Components chosen by name in a robot TOML (detectors, trackers), each found through a table.

A :class:`Registry` maps a name to the module that defines it. The names are known without
importing anything, so settings can validate them, the CLI can list them and ``import
convoy.perception`` stays light; looking a name up imports its module, whose
``@REGISTRY.register(name)`` decorator records the factory. A torch detector's module (and torch) is
therefore imported only when such a detector is built.

A new detector is one new module with a factory decorated ``@DETECTORS.register("name")``, called
as ``factory(settings: DetectorSettings, config_dir: Path)`` (a :class:`~convoy.perception.detector.Detector`
subclass is such a factory), plus its line ``"name": "module"`` in :data:`DETECTORS`.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Iterator, Mapping
from typing import Any, TypeVar

from convoy.settings import ConfigError

F = TypeVar("F", bound=Callable[..., Any])


class Registry(Mapping[str, Callable[..., Any]]):
    """Factories by name; ``registry[name]`` imports the module the table names for it.

    ``kind`` names the component in messages (``"detector"``); ``modules`` maps every name to the
    module that registers it. Iterating gives the names (sorted) without importing any module.
    """

    def __init__(self, kind: str, modules: Mapping[str, str]) -> None:
        self.kind = kind
        self._modules = dict(sorted(modules.items()))
        self._factories: dict[str, Callable[..., Any]] = {}

    def register(self, name: str) -> Callable[[F], F]:
        """Decorator: record ``factory`` as ``name``; a class also gets ``name`` as its ``name`` attribute.

        ``name`` must be in the table, pointing at the module the factory is defined in.
        """

        def deco(factory: F) -> F:
            module = self._modules.get(name)
            if module != factory.__module__:
                raise ValueError(
                    f"{self.kind} {name!r} is defined in {factory.__module__}; add "
                    f"'{name}': '{factory.__module__}' to the {self.kind} table in {__name__}"
                    + (f" (it names {module})" if module else "")
                )
            if name in self._factories:
                raise ValueError(f"{self.kind} {name!r} is already registered ({self._factories[name]!r})")
            if isinstance(factory, type):
                factory.name = name  # type: ignore[attr-defined]
            self._factories[name] = factory
            return factory

        return deco

    def __getitem__(self, name: str) -> Callable[..., Any]:
        if name not in self._modules:
            raise KeyError(name)
        if name not in self._factories:
            importlib.import_module(self._modules[name])
            if name not in self._factories:
                raise LookupError(f"{self._modules[name]} does not register {self.kind} {name!r}")
        return self._factories[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._modules)

    def __len__(self) -> int:
        return len(self._modules)

    def create(self, name: str, *args: Any, **kwargs: Any) -> Any:
        """``self[name](*args, **kwargs)``; an unknown name is a ``ConfigError`` listing the known ones."""
        if name not in self._modules:
            raise ConfigError(f"{self.kind}.name must be one of {', '.join(self)}, got {name!r}")
        return self[name](*args, **kwargs)


_NETWORKS = "convoy.perception.detector"

DETECTORS = Registry(
    "detector",
    {
        "reduced_yolo": _NETWORKS,
        "tiny_yolov2": _NETWORKS,
        "wide_yolo": _NETWORKS,
        "vgg16a": _NETWORKS,
        "vgg16b": _NETWORKS,
        "vgg16c": _NETWORKS,
        "vgg15": _NETWORKS,
        "vgg8": _NETWORKS,
        "rrolo": "convoy.perception.rrolo_detector",
        "mdpm": "convoy.perception.mdpm",
        "model_free": "convoy.perception.model_free",
    },
)
"""Every detector by name: factories ``(settings: DetectorSettings, config_dir: Path) -> Detector``."""

TRACKERS = Registry("tracker", {"kalman": "convoy.perception.tracker", "hold": "convoy.perception.tracker"})
"""Every box tracker by name: factories ``(settings: TrackerSettings, *, focal: (f_x, f_y)) -> BoxTracker``."""
