"""Node discovery through the ``fabflow.nodes`` entry-point group.

Every entry point names a module; every function in it that carries ``__fabflow_node__`` (set
by :func:`fabflow.engine.node`) becomes a node type. The project's own nodes register exactly
as a third-party package would.
"""

from __future__ import annotations

import importlib
import logging
from importlib.metadata import entry_points
from types import ModuleType

from .node import NodeSpec

__all__ = ["Registry", "default_registry", "specs_in_module"]

log = logging.getLogger("fabflow.registry")
ENTRY_POINT_GROUP = "fabflow.nodes"


def specs_in_module(module: ModuleType) -> list[NodeSpec]:
    out = []
    for obj in vars(module).values():
        spec = getattr(obj, "__fabflow_node__", None)
        if isinstance(spec, NodeSpec) and spec.module == module.__name__:
            out.append(spec)
    return out


class Registry:
    """Node types by name."""

    def __init__(self) -> None:
        self.specs: dict[str, NodeSpec] = {}
        self.load_errors: dict[str, str] = {}

    def add(self, spec: NodeSpec) -> None:
        old = self.specs.get(spec.name)
        if old is not None and old.func is not spec.func:
            raise ValueError(
                f"node type {spec.name!r} registered twice: by {old.module} and {spec.module}")
        self.specs[spec.name] = spec

    def add_module(self, module: ModuleType | str) -> None:
        if isinstance(module, str):
            module = importlib.import_module(module)
        for spec in specs_in_module(module):
            self.add(spec)

    def load_entry_points(self) -> Registry:
        for ep in entry_points(group=ENTRY_POINT_GROUP):
            try:
                self.add_module(ep.value)
            except Exception as exc:  # a broken plug-in must not take the others down
                self.load_errors[ep.name] = f"{type(exc).__name__}: {exc}"
                log.debug("could not load node module %s (%s): %s", ep.name, ep.value, exc)
        return self

    def get(self, name: str) -> NodeSpec | None:
        return self.specs.get(name)

    def names(self) -> list[str]:
        return sorted(self.specs)

    def catalogue(self) -> list[dict]:
        return [self.specs[n].catalogue() for n in self.names()]


_DEFAULT: Registry | None = None


def default_registry() -> Registry:
    """The registry of every installed node module (loaded once per process)."""
    global _DEFAULT
    if _DEFAULT is None:
        _DEFAULT = Registry().load_entry_points()
    return _DEFAULT
