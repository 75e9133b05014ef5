"""Port types: stable content hashes, file codecs and wire codecs.

A port type is a Python class. Plain values (int, float, str, bool, None, lists, tuples, dicts
and numpy arrays) are handled here directly. Richer values subclass :class:`PortType`, usually as
a frozen dataclass whose fields are numpy arrays, numbers, strings, lists or other port types:
the base class then derives the content hash, the byte size, freezing and the wire codec from
the fields, and the subclass only says how it is written to files.

Every subclass registers itself by its ``type_name`` (default: the class name) so that graphs,
the CLI and the bridge can name it. The engine never looks inside a type beyond this protocol,
so it stays free of geometry.

File codecs and pictures live beside the types, not inside them: a domain registers a
:class:`Codec` per type name (:func:`register_codec`), picture writers (:func:`register_picture`)
and, for the round-trip test, an example value (:func:`register_example`). The engine knows only
"type name -> codec"; a type without a codec of its own (or of a base class) is pickled.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import pickle
import struct
import types as _pytypes
import typing
import warnings as _warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

log = logging.getLogger(__name__)

__all__ = [
    "PortType",
    "Report",
    "TYPE_REGISTRY",
    "fingerprint",
    "freeze",
    "value_problem",
    "nbytes_of",
    "type_name_of",
    "resolve_type",
    "is_list_type",
    "list_item_type",
    "type_accepts",
    "to_wire",
    "from_wire",
    "write_value",
    "read_value",
    "jsonable",
    "remap_array_refs",
    "BUILTIN_TYPE_NAMES",
    "Codec",
    "register_codec",
    "register_picture",
    "register_example",
    "codec_for",
    "pictures_for",
    "CODECS",
    "PICTURES",
    "EXAMPLES",
    "Interop",
    "InteropContext",
    "register_interop",
    "interop_for",
    "INTEROPS",
]

TYPE_REGISTRY: dict[str, type] = {}
_MEMO_KEYS = frozenset({"_frozen", "_fingerprint", "_problem"})  # per-instance memo, not content


class PortType:
    """Base of structured port values.

    Subclasses are normally ``@dataclasses.dataclass(frozen=True, eq=False)``. Their file codec
    and pictures are registered beside them (:func:`register_codec`, :func:`register_picture`).
    """

    type_name: ClassVar[str] = ""

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        name = cls.__dict__.get("type_name") or cls.__name__
        cls.type_name = name
        TYPE_REGISTRY[name] = cls

    # -- validity ----------------------------------------------------------------------------
    def problem(self) -> str | None:
        """Why no node may be given this value (e.g. a mesh with NaN coordinates), or None.

        The engine asks before it runs a node on the value (:func:`value_problem`), so a
        kernel never sees one; subclasses override :meth:`_problem`. Asked once per value."""
        if "_problem" not in self.__dict__:
            object.__setattr__(self, "_problem", self._problem() or "")
        return self.__dict__["_problem"] or None

    def _problem(self) -> str | None:
        return None

    # -- content -----------------------------------------------------------------------------
    def _fields(self) -> dict[str, Any]:
        if dataclasses.is_dataclass(self):
            return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        return {k: v for k, v in vars(self).items() if k not in _MEMO_KEYS}

    def fingerprint(self) -> str:
        """Stable hex digest of the content (type name included).

        Computed once per frozen value (:meth:`freeze`; the engine freezes every value it
        caches): a mesh shared by nine fields is hashed once, not nine times.
        """
        fp = self.__dict__.get("_fingerprint")
        if fp is not None:
            return fp
        h = hashlib.blake2b(digest_size=20)
        h.update(self.type_name.encode())
        _feed(h, self._fields())
        fp = h.hexdigest()
        if self.__dict__.get("_frozen"):
            object.__setattr__(self, "_fingerprint", fp)
        return fp

    def __getstate__(self) -> dict[str, Any]:
        # a copy's arrays are writeable again: it must not inherit the frozen flag or the hash
        return {k: v for k, v in self.__dict__.items() if k not in _MEMO_KEYS}

    def nbytes(self) -> int:
        """Approximate memory size in bytes, used by the cache's byte budget."""
        return nbytes_of(self._fields())

    def freeze(self) -> PortType:
        """Make the arrays inside read-only (in place) and return self."""
        freeze(self._fields())
        object.__setattr__(self, "_frozen", True)
        return self

    # -- wire --------------------------------------------------------------------------------
    def to_wire(self) -> tuple[dict, list[np.ndarray]]:
        """JSON-able header plus binary arrays (referenced from the header by index)."""
        arrays: list[np.ndarray] = []
        header = {"type": self.type_name, "fields": _to_wire(self._fields(), arrays)}
        return header, arrays

    @classmethod
    def from_wire(cls, header: dict, arrays: list[np.ndarray]) -> PortType:
        fields = _from_wire(header["fields"], arrays)
        return cls(**fields)


@dataclasses.dataclass(frozen=True, eq=False)
class Report(PortType):
    """Named figures and pass/fail checks, written as JSON.

    ``figures`` maps names to numbers, strings or small lists; ``checks`` maps names to
    ``{"passed": bool, ...details}``; ``table`` is an optional list of rows for the CLI.
    """

    title: str = ""
    figures: dict = dataclasses.field(default_factory=dict)
    checks: dict = dataclasses.field(default_factory=dict)
    table: list = dataclasses.field(default_factory=list)

    @property
    def passed(self) -> bool:
        return all(bool(c.get("passed", True)) for c in self.checks.values())


# ---------------------------------------------------------------------------------------------
# hashing
def _feed(h: Any, v: Any) -> None:
    """Feed a value into a hash, tagging every value with its kind, dtype and shape."""
    if isinstance(v, PortType):
        h.update(b"P")
        h.update(v.fingerprint().encode())
    elif isinstance(v, np.ndarray):
        a = np.ascontiguousarray(v)
        h.update(b"A" + a.dtype.str.encode() + repr(a.shape).encode())
        if a.dtype.hasobject:
            for x in a.ravel():
                _feed(h, x)
        else:
            h.update(memoryview(a.reshape(-1)).cast("B"))  # 1-D: empty arrays too
    elif isinstance(v, bool) or v is None:
        h.update(b"B" + repr(v).encode())
    elif isinstance(v, int):
        h.update(b"I" + repr(v).encode())
    elif isinstance(v, float):
        h.update(b"F" + struct.pack("<d", v))
    elif isinstance(v, complex):
        h.update(b"C" + struct.pack("<dd", v.real, v.imag))
    elif isinstance(v, str):
        b = v.encode()
        h.update(b"S" + struct.pack("<q", len(b)) + b)
    elif isinstance(v, bytes):
        h.update(b"Y" + struct.pack("<q", len(v)) + v)
    elif isinstance(v, np.generic):
        _feed(h, np.asarray(v))
    elif isinstance(v, (list, tuple)):
        h.update(b"L" if isinstance(v, list) else b"T")
        h.update(struct.pack("<q", len(v)))
        for x in v:
            _feed(h, x)
    elif isinstance(v, dict):
        h.update(b"D" + struct.pack("<q", len(v)))
        for k in sorted(v, key=repr):
            _feed(h, k)
            _feed(h, v[k])
    elif dataclasses.is_dataclass(v) and not isinstance(v, type):
        h.update(b"O" + type(v).__qualname__.encode())
        _feed(h, {f.name: getattr(v, f.name) for f in dataclasses.fields(v)})
    else:
        raise TypeError(
            f"cannot fingerprint a value of type {type(v).__name__}: make it a PortType, "
            "a dataclass, a numpy array or a plain Python value"
        )


def fingerprint(value: Any) -> str:
    """Stable content hash of any port value (hex, 40 characters)."""
    if isinstance(value, PortType):
        return value.fingerprint()
    h = hashlib.blake2b(digest_size=20)
    _feed(h, value)
    return h.hexdigest()


def nbytes_of(v: Any) -> int:
    """Approximate size in bytes of a value (arrays exactly, the rest roughly)."""
    if isinstance(v, PortType):
        return v.nbytes()
    if isinstance(v, np.ndarray):
        return int(v.nbytes) + 96
    if isinstance(v, (list, tuple)):
        return 56 + 8 * len(v) + sum(nbytes_of(x) for x in v)
    if isinstance(v, dict):
        return 64 + sum(nbytes_of(k) + nbytes_of(x) for k, x in v.items())
    if isinstance(v, (str, bytes)):
        return 49 + len(v)
    if dataclasses.is_dataclass(v) and not isinstance(v, type):
        return 56 + sum(nbytes_of(getattr(v, f.name)) for f in dataclasses.fields(v))
    return 32


def value_problem(value: Any) -> str | None:
    """:meth:`PortType.problem` of a value, or of the first bad item of a list of them."""
    if isinstance(value, PortType):
        return value.problem()
    if isinstance(value, (list, tuple)):
        for i, v in enumerate(value):
            if isinstance(v, PortType):
                p = v.problem()
                if p:
                    return f"item {i}: {p}"
    return None


def freeze(v: Any) -> Any:
    """Make every numpy array inside ``v`` read-only (in place) and return ``v``."""
    if isinstance(v, PortType):
        v.freeze()
    elif isinstance(v, np.ndarray):
        v.setflags(write=False)
        if v.dtype.hasobject:
            for x in v.ravel():
                freeze(x)
    elif isinstance(v, (list, tuple)):
        for x in v:
            freeze(x)
    elif isinstance(v, dict):
        for x in v.values():
            freeze(x)
    elif dataclasses.is_dataclass(v) and not isinstance(v, type):
        for f in dataclasses.fields(v):
            freeze(getattr(v, f.name))
    return v


# ---------------------------------------------------------------------------------------------
# wire codec: JSON header + binary arrays
def _to_wire(v: Any, arrays: list[np.ndarray]) -> Any:
    if isinstance(v, PortType):
        header, sub = v.to_wire()
        base = len(arrays)
        arrays.extend(sub)
        return {"$port": remap_array_refs(header, lambda r: {**r, "$array": r["$array"] + base})}
    if isinstance(v, np.ndarray):
        a = np.ascontiguousarray(v)
        if a.dtype.hasobject:
            return {"$list": [_to_wire(x, arrays) for x in a.tolist()]}
        if a.dtype.byteorder == ">":
            a = a.astype(a.dtype.newbyteorder("<"))
        arrays.append(a)
        return {"$array": len(arrays) - 1, "dtype": a.dtype.str, "shape": list(a.shape)}
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, tuple):
        return {"$tuple": [_to_wire(x, arrays) for x in v]}
    if isinstance(v, list):
        return [_to_wire(x, arrays) for x in v]
    if isinstance(v, dict):
        if all(isinstance(k, str) for k in v):
            return {"$dict": {k: _to_wire(x, arrays) for k, x in v.items()}}
        return {"$items": [[_to_wire(k, arrays), _to_wire(x, arrays)] for k, x in v.items()]}
    if isinstance(v, complex):
        return {"$complex": [v.real, v.imag]}
    if isinstance(v, float) and not np.isfinite(v):
        return {"$float": repr(v)}
    if v is None or isinstance(v, (bool, int, float, str)):
        return v
    if dataclasses.is_dataclass(v) and not isinstance(v, type):
        return {"$dict": {f.name: _to_wire(getattr(v, f.name), arrays)
                          for f in dataclasses.fields(v)}}
    raise TypeError(f"cannot send a value of type {type(v).__name__} over the wire")


def remap_array_refs(x: Any, fn: Callable[[dict], Any]) -> Any:
    """``x`` with every array reference ``{"$array": i, ...}`` replaced by ``fn(ref)`` (used
    to renumber a nested value's references into a message-wide array list)."""
    if isinstance(x, dict):
        if "$array" in x and isinstance(x["$array"], int) and not isinstance(x["$array"], bool):
            return fn(x)
        return {k: remap_array_refs(y, fn) for k, y in x.items()}
    if isinstance(x, list):
        return [remap_array_refs(y, fn) for y in x]
    return x


def _from_wire(x: Any, arrays: list[np.ndarray]) -> Any:
    if isinstance(x, list):
        return [_from_wire(y, arrays) for y in x]
    if not isinstance(x, dict):
        return x
    if "$array" in x:
        i = x["$array"]
        if not isinstance(i, int) or not 0 <= i < len(arrays):
            raise ValueError(f"array reference {i!r} out of range (have {len(arrays)} arrays)")
        a = arrays[i]
        dtype = np.dtype(x.get("dtype", a.dtype.str))
        shape = tuple(x.get("shape", a.shape))
        if a.dtype != dtype:
            a = np.frombuffer(a.tobytes(), dtype=dtype)
        if int(np.prod(shape)) != a.size:
            raise ValueError(f"array {i}: {a.size} items cannot take the shape {list(shape)}")
        return a.reshape(shape)
    if "$port" in x:
        return from_wire(x["$port"], arrays)
    if "$tuple" in x:
        return tuple(_from_wire(y, arrays) for y in x["$tuple"])
    if "$dict" in x:
        return {k: _from_wire(y, arrays) for k, y in x["$dict"].items()}
    if "$items" in x:
        return {_hashable(_from_wire(k, arrays)): _from_wire(y, arrays) for k, y in x["$items"]}
    if "$list" in x:
        return [_from_wire(y, arrays) for y in x["$list"]]
    if "$complex" in x:
        return complex(*x["$complex"])
    if "$float" in x:
        return float(x["$float"])
    return {k: _from_wire(y, arrays) for k, y in x.items()}


def _hashable(k: Any) -> Any:
    return tuple(k) if isinstance(k, list) else k


def to_wire(value: Any) -> tuple[dict, list[np.ndarray]]:
    """Encode any port value as a JSON-able header and a list of little-endian arrays."""
    arrays: list[np.ndarray] = []
    return {"value": _to_wire(value, arrays)}, arrays


def from_wire(header: dict, arrays: list[np.ndarray]) -> Any:
    """Decode :func:`to_wire`'s output (also a bare PortType header)."""
    if "value" in header and len(header) == 1:
        return _from_wire(header["value"], arrays)
    tname = header.get("type")
    cls = TYPE_REGISTRY.get(tname) if isinstance(tname, str) else None
    if cls is None:
        raise ValueError(f"unknown port type {tname!r} in wire value")
    return cls.from_wire(header, arrays)


# ---------------------------------------------------------------------------------------------
# file codecs, pictures and example values, registered beside the types by type name
@dataclasses.dataclass(frozen=True)
class Codec:
    """How a port type is written to and read from files.

    ``write(value, path)`` writes the main file ``path`` (whose suffix is ``ext``) and any files
    beside it, and returns every file written; ``read(path)`` rebuilds an equal value.
    """

    ext: str
    write: Callable[[Any, Path], list[Path]]
    read: Callable[[Path], Any]


CODECS: dict[str, Codec] = {}
PICTURES: dict[str, list[Callable[[Any, Path], list[Path]]]] = {}
EXAMPLES: dict[str, Callable[[], Any]] = {}


def _key(tp: str | type) -> str:
    return tp if isinstance(tp, str) else tp.type_name


def register_codec(tp: str | type, ext: str, write: Callable[[Any, Path], list[Path]],
                   read: Callable[[Path], Any]) -> Codec:
    """Register the file codec of port type ``tp`` (a class or its type name); also for subclasses
    that register none of their own."""
    codec = Codec(ext, write, read)
    CODECS[_key(tp)] = codec
    return codec


def register_picture(tp: str | type,
                     draw: Callable[[Any, Path], list[Path]]) -> Callable[[Any, Path], list[Path]]:
    """Register ``draw(value, stem) -> files``, run after the codec by :func:`write_value`
    (``stem`` is the main file's path without its suffix); returns ``draw``."""
    fns = PICTURES.setdefault(_key(tp), [])
    if draw not in fns:
        fns.append(draw)
    return draw


def register_example(tp: str | type, factory: Callable[[], Any]) -> Callable[[], Any]:
    """Register a factory of a small, typical value of port type ``tp`` (the round-trip test
    writes, reads, sends and receives one of each registered type)."""
    EXAMPLES[_key(tp)] = factory
    return factory


def _mro_names(tp: str | type) -> list[str]:
    cls = TYPE_REGISTRY.get(tp) if isinstance(tp, str) else tp
    if cls is None:
        return [tp] if isinstance(tp, str) else []
    return [c.type_name for c in cls.__mro__ if isinstance(c, type) and issubclass(c, PortType)
            and c is not PortType]


def _pickle_write(value: Any, path: Path) -> list[Path]:
    path.write_bytes(pickle.dumps(value))
    return [path]


def _pickle_reader(tp: str | type) -> Callable[[Path], Any]:
    cls = TYPE_REGISTRY.get(tp) if isinstance(tp, str) else tp

    def read(path: Path) -> Any:
        obj = pickle.loads(Path(path).read_bytes())
        if cls is not None and not isinstance(obj, cls):
            raise TypeError(f"{path}: holds a {type(obj).__name__}, expected {cls.__name__}")
        return obj

    return read


def codec_for(tp: str | type) -> Codec:
    """The codec of a port type or of its nearest base with one; pickle if none has one."""
    for name in _mro_names(tp):
        if name in CODECS:
            return CODECS[name]
    return Codec(".pkl", _pickle_write, _pickle_reader(tp))


def pictures_for(tp: str | type) -> list[Callable[[Any, Path], list[Path]]]:
    """Picture writers of a port type (those of its own type name, else of its nearest base)."""
    for name in _mro_names(tp):
        if name in PICTURES:
            return list(PICTURES[name])
    return []


def _write_report(r: Report, path: Path) -> list[Path]:
    path.write_text(json.dumps(jsonable(r._fields()), indent=2))
    return [path]


def _read_report(path: Path) -> Report:
    return Report(**json.loads(Path(path).read_text()))


register_codec(Report, ".json", _write_report, _read_report)
register_example(Report, lambda: Report("checks", {"n": 3, "span": 1.5},
                                          {"fits": {"passed": True, "margin": 0.25}},
                                          [["unit", "ok"], [0, True]]))


# ---------------------------------------------------------------------------------------------
# interop: how a port type crosses into another program's own data (e.g. Rhino's geometry)
@dataclasses.dataclass(frozen=True)
class InteropContext:
    """What a conversion needs to know about the other side.

    ``unit``: metres per model unit of the host (a Rhino model in millimetres: 0.001);
    encoders divide lengths by it, decoders multiply. ``tolerance``: the host's absolute
    tolerance in model units (0: unknown). ``warn``: where a decoder reports what it repaired.
    """

    unit: float = 1.0
    tolerance: float = 0.0
    warn: Callable[[str], None] | None = None


@dataclasses.dataclass(frozen=True)
class Interop:
    """How values of one port type are handed to and taken from a host program ``target``.

    The engine knows no geometry: it keeps "(target, type name) -> conversion" and nothing
    more; the node library registers the conversions beside its file codecs.

    ``param``: the host's parameter type for such values (for Grasshopper's Hops, the
    parameter's type name: ``Mesh``, ``Curve``, ``Plane``, ``Text``, ``Geometry``...).
    ``encode(value, ctx) -> branches``: a list of branches, each a list of ``(type, payload)``
    items where ``type`` is the host's type name (``Rhino.Geometry.Mesh``) and ``payload`` any
    JSON-able value (the bridge serialises it). ``decode(items, ctx) -> value``: the inverse,
    from the ``(type, payload)`` items of one input (``None``: the type cannot be an input).
    Both raise ``ValueError``/``TypeError`` with a message for the user on bad data.
    ``gather``: one value is made of all the items of an input (polylines from several curves:
    the host's input takes a list); otherwise each item is one value.
    """

    target: str
    type_name: str
    param: str
    encode: Callable[[Any, InteropContext], list[list[tuple[str, Any]]]]
    decode: Callable[[list[tuple[str, Any]], InteropContext], Any] | None = None
    description: str = ""
    gather: bool = False


INTEROPS: dict[tuple[str, str], Interop] = {}


def register_interop(target: str, tp: str | type, param: str,
                     encode: Callable[[Any, InteropContext], list[list[tuple[str, Any]]]],
                     decode: Callable[[list[tuple[str, Any]], InteropContext], Any] | None = None,
                     description: str = "", gather: bool = False) -> Interop:
    """Register how port type ``tp`` (a class or its type name) crosses into host ``target``
    (also for subclasses that register none of their own)."""
    it = Interop(target, _key(tp), param, encode, decode, description, gather)
    INTEROPS[(target, it.type_name)] = it
    return it


def interop_for(target: str, tp: str | type) -> Interop | None:
    """The conversion of a port type (or of its nearest base with one) for ``target``."""
    for name in _mro_names(tp):
        it = INTEROPS.get((target, name))
        if it is not None:
            return it
    return None


def _report_lines(r: Report) -> list[str]:
    """A report as lines of text: title and verdict, figures, then checks (failed first)."""
    lines = [f"{r.title or 'report'}: {'PASS' if r.passed else 'FAIL'}"]
    for k, v in r.figures.items():  # text unquoted: Hops trims quotes at either end of a text
        text = v if isinstance(v, str) else json.dumps(jsonable(v, "repr"), ensure_ascii=False)
        lines.append(f"{k} = {text}")
    checks = sorted(r.checks.items(), key=lambda kv: bool(kv[1].get("passed", True)))
    for k, c in checks:
        detail = ", ".join(f"{a}={jsonable(b, 'repr')}" for a, b in c.items()
                           if a != "passed" and not isinstance(b, (list, dict)))
        lines.append(f"{'ok' if c.get('passed', True) else 'FAIL'} {k}"
                     + (f": {detail}" if detail else ""))
    return lines


def _report_to_text(r: Report, ctx: InteropContext) -> list[list[tuple[str, Any]]]:
    return [[("System.String", line) for line in _report_lines(r)]]


register_interop("rhino", Report, "Text", _report_to_text,
                 description="one line of text per figure and check")


# file codec for any value
def write_value(value: Any, directory: Path, name: str) -> list[Path]:
    """Write a port value into ``directory`` as ``name.<ext>``; lists as ``name_<i>.<ext>``.

    A port value goes through its type's codec, then its picture writers; a picture writer
    that fails is logged and skipped (the data file is what matters), here and nowhere else."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    if isinstance(value, PortType):
        codec = codec_for(type(value))
        files = list(codec.write(value, directory / f"{name}{codec.ext}"))
        for draw in pictures_for(type(value)):
            try:
                files += draw(value, directory / name)
            except Exception:  # the one guard: a picture never breaks writing the data
                log.warning("%s: could not draw %s (%s)", type(value).__name__,
                            directory / name, getattr(draw, "__name__", draw), exc_info=True)
        return files
    if isinstance(value, np.ndarray):
        p = directory / f"{name}.npy"
        np.save(p, value)
        return [p]
    if isinstance(value, (list, tuple)) and value and all(
        isinstance(x, (PortType, np.ndarray)) for x in value
    ):
        width = len(str(len(value) - 1))
        files = []
        for i, x in enumerate(value):
            files += write_value(x, directory, f"{name}_{i:0{width}d}")
        return files
    p = directory / f"{name}.json"
    p.write_text(json.dumps(jsonable(value), indent=2))
    return [p]


def read_value(path: Path, type_name: str | None = None,
               warn: Callable[[str], None] | None = None) -> Any:
    """Read a value from a file, through the named port type's codec when given.

    What the reader repaired (``warnings.warn`` with a ``UserWarning``, e.g. a mesh's dropped
    NaN vertices) goes to ``warn``, one message each (without ``warn``: Python warnings)."""
    path = Path(path)
    if type_name and type_name in TYPE_REGISTRY:
        with _warnings.catch_warnings(record=True) as caught:
            _warnings.simplefilter("always")
            value = codec_for(type_name).read(path)
        for w in caught:
            if warn is not None and issubclass(w.category, UserWarning):
                warn(str(w.message))
            else:
                _warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
        return value
    if path.suffix == ".npy":
        return np.load(path, allow_pickle=False)
    if path.suffix == ".json":
        return json.loads(path.read_text())
    raise ValueError(f"{path}: no reader for this file (port type {type_name or 'unknown'})")


def jsonable(v: Any, nonfinite: str = "repr") -> Any:
    """Any value as plain JSON data: the one normaliser of the engine and the bridge.

    Mappings (keys as strings), lists and tuples recursively; numpy arrays and scalars as lists
    and numbers; port values as ``{"type": name, **fields}``; complex as ``[re, im]``; anything
    else as its ``repr``. Non-finite floats by ``nonfinite``: ``"repr"`` (``"nan"``, ``"inf"``:
    files), ``"null"`` (the wire's standard JSON) or ``"keep"``.
    """
    if isinstance(v, dict):
        return {str(k): jsonable(x, nonfinite) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [jsonable(x, nonfinite) for x in v]
    if isinstance(v, np.ndarray):
        return jsonable(v.tolist(), nonfinite)
    if isinstance(v, np.generic):
        return jsonable(v.item(), nonfinite)
    if isinstance(v, float) and not np.isfinite(v):
        return {"repr": repr(v), "null": None, "keep": v}[nonfinite]
    if v is None or isinstance(v, (bool, int, float, str)):
        return v
    if isinstance(v, complex):
        return [jsonable(v.real, nonfinite), jsonable(v.imag, nonfinite)]
    if isinstance(v, PortType):
        return {"type": v.type_name, **jsonable(v._fields(), nonfinite)}
    return repr(v)


# ---------------------------------------------------------------------------------------------
# static types of ports (from annotations)
_BUILTIN_NAMES = {
    int: "int", float: "float", str: "str", bool: "bool", dict: "dict", list: "list",
    type(None): "None", np.ndarray: "ndarray", complex: "complex", tuple: "tuple",
}
_NAME_TO_BUILTIN = {v: k for k, v in _BUILTIN_NAMES.items()}
BUILTIN_TYPE_NAMES: tuple[str, ...] = ("Any", *_BUILTIN_NAMES.values())  # besides port types


def type_name_of(tp: Any) -> str:
    """A readable, parseable name for an annotation: ``Mesh``, ``list[Mesh]``, ``float``."""
    if tp is Any or tp is None or tp is typing.Any:
        return "Any"
    origin = typing.get_origin(tp)
    if origin is typing.Annotated:
        return type_name_of(typing.get_args(tp)[0])
    if origin is typing.Literal:
        return "str" if all(isinstance(a, str) for a in typing.get_args(tp)) else "Any"
    if origin in (typing.Union, _pytypes.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        return type_name_of(args[0]) if len(args) == 1 else "Any"
    if origin in (list, tuple) or origin is typing.Sequence:
        args = typing.get_args(tp)
        return f"list[{type_name_of(args[0])}]" if args else "list"
    if origin is dict:
        return "dict"
    if isinstance(tp, type):
        if tp in _BUILTIN_NAMES:
            return _BUILTIN_NAMES[tp]
        if issubclass(tp, PortType):
            return tp.type_name
        return tp.__name__
    return "Any"


def resolve_type(name: str) -> Any:
    """Inverse of :func:`type_name_of` for registered and builtin names."""
    if name == "Any":
        return Any
    if name.startswith("list[") and name.endswith("]"):
        return list[resolve_type(name[5:-1])]
    if name in _NAME_TO_BUILTIN:
        return _NAME_TO_BUILTIN[name]
    if name in TYPE_REGISTRY:
        return TYPE_REGISTRY[name]
    raise KeyError(name)


def is_list_type(name: str) -> bool:
    return name == "list" or name.startswith("list[")


def list_item_type(name: str) -> str:
    return name[5:-1] if name.startswith("list[") else "Any"


def type_accepts(port: str, value: str) -> bool:
    """Whether a port declared as type name ``port`` takes a value of type name ``value``."""
    if port == "Any" or value == "Any" or port == value:
        return True
    if port == "float" and value in ("int", "bool"):
        return True
    if port == "int" and value == "bool":
        return True
    if port == "list" and is_list_type(value):
        return True
    if is_list_type(port) and value == "list":
        return True
    if is_list_type(port) and is_list_type(value):
        return type_accepts(list_item_type(port), list_item_type(value))
    pc, vc = TYPE_REGISTRY.get(port), TYPE_REGISTRY.get(value)
    if pc is not None and vc is not None:
        return issubclass(vc, pc)
    return False
