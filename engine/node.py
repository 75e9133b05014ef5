"""Node registration: a typed Python function becomes a node.

Positional parameters are input ports, keyword-only parameters are params, the return
annotation names the outputs (a dataclass or NamedTuple gives one port per field; anything else
gives one port, named by ``output=``, default ``"out"``). An optional keyword-only ``ctx``
receives a :class:`Context`. The decorated function is returned unchanged apart from a
``__fabflow_node__`` attribute, so it stays callable as plain Python.

Params may carry a range or a set of choices::

    @node("field.geodesic", version=1)
    def geodesic(mesh: Mesh, *, t: Annotated[float, Range(0.01, 100)] = 1.0,
                 mode: Literal["min", "each"] = "min") -> ScalarField: ...
"""

from __future__ import annotations

import dataclasses
import inspect
import logging
import typing
from collections.abc import Callable
from typing import Any

from .paths import PathPolicy
from .types import PortType, jsonable, type_name_of

__all__ = ["node", "Range", "NodeSpec", "PortSpec", "ParamSpec", "Context", "Cancelled",
           "NodeError"]


class Cancelled(Exception):
    """Raised inside a node by :meth:`Context.check_cancelled` when its run is cancelled."""


class NodeError(Exception):
    """A node's own, user-facing failure: the message says what is wrong and how to fix it."""


@dataclasses.dataclass(frozen=True)
class Range:
    """Inclusive bounds of a numeric param (either may be None)."""

    lo: float | None = None
    hi: float | None = None


@dataclasses.dataclass(frozen=True)
class PortSpec:
    name: str
    type: str
    required: bool = True
    default: Any = None
    doc: str = ""


@dataclasses.dataclass(frozen=True)
class ParamSpec:
    name: str
    type: str
    default: Any = None
    required: bool = False
    lo: float | None = None
    hi: float | None = None
    choices: tuple | None = None
    doc: str = ""

    def check(self, value: Any) -> str | None:
        """Return a problem description, or None when ``value`` is acceptable."""
        t = self.type
        if value is None and not self.required and self.default is None:
            return None
        if t == "float":
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                return f"expects a number, got {_short_repr(value)}"
            if isinstance(value, int) and abs(value) > _FLOAT_MAX:
                return (f"expects a number within the range of a double (about 1.8e308), got "
                        f"an integer of {_digits(value)} digits")
        elif t == "int":
            if isinstance(value, bool) or not isinstance(value, int):
                if isinstance(value, float) and value.is_integer():
                    pass
                else:
                    return f"expects an integer, got {_short_repr(value)}"
            if abs(value) >= 2**63:
                return (f"expects a 64-bit integer (magnitude below 2**63), got "
                        f"{_short_repr(value)}")
        elif t == "bool":
            if not isinstance(value, bool):
                return f"expects true or false, got {_short_repr(value)}"
        elif t == "str":
            if not isinstance(value, str):
                return f"expects a string, got {_short_repr(value)}"
        elif t.startswith("list"):
            if not isinstance(value, (list, tuple)):
                return f"expects a list, got {_short_repr(value)}"
        elif t == "dict":
            if not isinstance(value, dict):
                return f"expects a mapping, got {_short_repr(value)}"
        if self.choices is not None and value not in self.choices:
            return f"must be one of {list(self.choices)}, got {_short_repr(value)}"
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            if self.lo is not None and value < self.lo:
                return f"must be >= {self.lo}, got {_short_repr(value)}"
            if self.hi is not None and value > self.hi:
                return f"must be <= {self.hi}, got {_short_repr(value)}"
        return None

    def coerce(self, value: Any) -> Any:
        if self.type == "float" and isinstance(value, int) and not isinstance(value, bool):
            return float(value)
        if self.type == "int" and isinstance(value, float) and value.is_integer():
            return int(value)
        if self.type.startswith("list") and isinstance(value, tuple):
            return list(value)
        return value


_FLOAT_MAX = 1.7976931348623157e308


def _digits(n: int) -> int:
    """Decimal digits of ``n`` (no str(): Python refuses that above 4300 digits)."""
    n = abs(n)
    d = max(1, int(n.bit_length() * 0.30102999566398))
    return d + 1 if n >= 10**d else d


def _short_repr(value: Any, limit: int = 80) -> str:
    """``repr(value)``, cut to ``limit`` characters (a 400-digit integer is not echoed)."""
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) >= 10**limit:
        return f"an integer of {_digits(value)} digits"
    r = repr(value)
    return r if len(r) <= limit else r[:limit] + "..."


@dataclasses.dataclass(frozen=True)
class NodeSpec:
    """Everything the engine knows about a node type."""

    name: str
    version: int
    func: Callable
    inputs: tuple[PortSpec, ...]
    params: tuple[ParamSpec, ...]
    outputs: tuple[PortSpec, ...]
    doc: str
    multi_output: bool
    takes_ctx: bool
    category: str = ""
    reads: tuple[str, ...] = ()  # params naming input files: their stamps join the cache keys

    @property
    def module(self) -> str:
        return self.func.__module__

    def input(self, name: str) -> PortSpec | None:
        return next((p for p in self.inputs if p.name == name), None)

    def param(self, name: str) -> ParamSpec | None:
        return next((p for p in self.params if p.name == name), None)

    def output(self, name: str) -> PortSpec | None:
        return next((p for p in self.outputs if p.name == name), None)

    def split_outputs(self, result: Any) -> dict[str, Any]:
        """Turn the function's return value into ``{output name: value}``."""
        if not self.multi_output:
            return {self.outputs[0].name: result}
        return {p.name: getattr(result, p.name) for p in self.outputs}

    def catalogue(self) -> dict:
        """JSON-able description for ``fabflow nodes --json`` and CAD clients."""
        def port(p: PortSpec) -> dict:
            d = {"name": p.name, "type": p.type, "required": p.required, "doc": p.doc}
            if not p.required:
                d["default"] = jsonable(p.default, "keep")
            return d

        def param(p: ParamSpec) -> dict:
            d = {"name": p.name, "type": p.type, "default": jsonable(p.default, "keep"),
                 "doc": p.doc}
            if p.lo is not None or p.hi is not None:
                d["range"] = [p.lo, p.hi]
            if p.choices is not None:
                d["choices"] = list(p.choices)
            return d

        return {
            "name": self.name,
            "version": self.version,
            "category": self.category or self.name.split(".")[0],
            "doc": self.doc,
            "inputs": [port(p) for p in self.inputs],
            "params": [param(p) for p in self.params],
            "outputs": [{"name": p.name, "type": p.type, "doc": p.doc} for p in self.outputs],
        }


class Context:
    """What a running node may use: progress, cancellation, a logger, warnings, file policy.

    The engine supplies one per task. Outside the engine, ``Context()`` is a harmless default,
    so kernels and nodes stay callable as plain Python.
    """

    def __init__(
        self,
        node_id: str = "",
        progress_cb: Callable[[float, str | None], None] | None = None,
        warn_cb: Callable[[str], None] | None = None,
        cancelled: Callable[[], bool] | None = None,
        allowed_roots: tuple[str, ...] | None = None,
    ) -> None:
        self.node_id = node_id
        self._progress_cb = progress_cb
        self._warn_cb = warn_cb
        self._cancelled = cancelled
        self.allowed_roots = allowed_roots
        self.log = logging.getLogger(f"fabflow.node.{node_id or 'local'}")
        self.warnings: list[str] = []

    def progress(self, fraction: float, message: str | None = None) -> None:
        """Report progress in [0, 1]; also a cancellation point."""
        if self._progress_cb is not None:
            self._progress_cb(float(min(max(fraction, 0.0), 1.0)), message)
        self.check_cancelled()

    def warn(self, message: str) -> None:
        """Record a warning; it reaches the run's events and ``run.json``."""
        self.warnings.append(message)
        if self._warn_cb is not None:
            self._warn_cb(message)  # the engine reports it (events, run.json, the CLI)
        else:
            self.log.warning(message)

    def cancelled(self) -> bool:
        return bool(self._cancelled and self._cancelled())

    def check_cancelled(self) -> None:
        if self.cancelled():
            raise Cancelled(f"node {self.node_id or '?'} cancelled")

    def resolve_path(self, path: str) -> str:
        """The real path of a file a node wants to read or write, within the allowed folders.

        The CLI allows everything; the bridge restricts reads to its configured folders, so a
        client's inline graph cannot read ``/etc/passwd`` through ``mesh.load``. Raises
        :class:`~fabflow.engine.paths.PathRefused` (a PermissionError) before anything is
        opened.
        """
        return PathPolicy(self.allowed_roots).check(path)


def _param_doc(doc: str, name: str) -> str:
    """Pull ``name: text`` or ``name -- text`` lines out of a docstring."""
    for line in doc.splitlines():
        s = line.strip()
        for sep in (":", " --", " -"):
            if s.startswith(name + sep):
                return s[len(name) + len(sep):].strip()
    return ""


def _unwrap(tp: Any) -> tuple[Any, Range | None, tuple | None]:
    rng = None
    choices = None
    if typing.get_origin(tp) is typing.Annotated:
        base, *meta = typing.get_args(tp)
        for m in meta:
            if isinstance(m, Range):
                rng = m
        tp = base
    if typing.get_origin(tp) is typing.Literal:
        choices = typing.get_args(tp)
    return tp, rng, choices


def _output_fields(ret: Any) -> list[tuple[str, Any]] | None:
    if isinstance(ret, type) and dataclasses.is_dataclass(ret) and not issubclass(ret, PortType):
        hints = typing.get_type_hints(ret)
        return [(f.name, hints.get(f.name, Any)) for f in dataclasses.fields(ret)]
    if isinstance(ret, type) and issubclass(ret, tuple) and hasattr(ret, "_fields"):
        hints = typing.get_type_hints(ret)
        return [(f, hints.get(f, Any)) for f in ret._fields]
    return None


def node(name: str, *, version: int = 1, output: str = "out", category: str = "",
         reads: tuple[str, ...] = ()) -> Callable:
    """Register a plain function as node type ``name`` (see the module docstring).

    ``reads`` names the params that are input files (e.g. ``("path",)``): the engine adds each
    file's size and modification time to the node's cache keys, so an edited file is read
    again (a cached result for the same path string would otherwise be reused)."""

    def wrap(func: Callable) -> Callable:
        sig = inspect.signature(func)
        hints = typing.get_type_hints(func, include_extras=True)
        doc = inspect.getdoc(func) or ""
        inputs: list[PortSpec] = []
        params: list[ParamSpec] = []
        takes_ctx = False
        for p in sig.parameters.values():
            tp = hints.get(p.name, Any)
            if p.name == "ctx":
                takes_ctx = True
                continue
            if p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD):
                has_default = p.default is not p.empty
                inputs.append(PortSpec(p.name, type_name_of(tp), not has_default,
                                       p.default if has_default else None,
                                       _param_doc(doc, p.name)))
            elif p.kind == p.KEYWORD_ONLY:
                base, rng, choices = _unwrap(tp)
                has_default = p.default is not p.empty
                params.append(ParamSpec(
                    p.name, type_name_of(base), p.default if has_default else None,
                    not has_default, rng.lo if rng else None, rng.hi if rng else None,
                    tuple(choices) if choices else None, _param_doc(doc, p.name)))
            else:
                raise TypeError(f"node {name}: *args/**kwargs are not supported ({p.name})")
        ret = hints.get("return", Any)
        fields = _output_fields(ret)
        if fields is None:
            outputs = (PortSpec(output, type_name_of(ret)),)
            multi = False
        else:
            outputs = tuple(PortSpec(n, type_name_of(t)) for n, t in fields)
            multi = True
        func.__fabflow_node__ = NodeSpec(
            name=name, version=int(version), func=func, inputs=tuple(inputs),
            params=tuple(params), outputs=outputs, doc=doc, multi_output=multi,
            takes_ctx=takes_ctx, category=category, reads=tuple(reads))
        unknown = [r for r in reads if r not in {q.name for q in params}]
        if unknown:
            raise TypeError(f"node {name}: reads={unknown} are not keyword-only params")
        return func

    return wrap
