"""Graph files: parsing YAML with source positions, subgraphs, and validation.

A graph file::

    fabflow: 1
    name: demo
    inputs:
      surface: {type: Mesh, default: {node: mesh.primitive, params: {shape: stool}}}
    nodes:
      fem: {type: fem.shell, in: {mesh: $surface}, params: {thickness: 0.005}}
    outputs:
      stress: fem.von_mises

References: in ``in:`` a string is a reference, either ``$input`` (a graph input) or
``node.port`` / ``node`` (a node's port, or its only output); any other value is a literal, and
``{value: X}`` makes any X a literal (strings included). Params are literal values or
``$input``. A node ``type`` ending in ``.yaml`` names a subgraph file (relative to this file):
its inputs become input ports (params may set them too), its outputs become output ports.

YAML is loaded only with a safe loader. :func:`load_graph` validates everything before anything
runs and raises :class:`GraphError` listing every problem with file, line and column.
"""

from __future__ import annotations

import dataclasses
import difflib
import re
from pathlib import Path
from typing import Any

import networkx as nx
import yaml

from .node import NodeSpec
from .paths import UNRESTRICTED, PathPolicy
from .registry import Registry, default_registry
from .types import (
    BUILTIN_TYPE_NAMES,
    TYPE_REGISTRY,
    is_list_type,
    jsonable,
    list_item_type,
    type_accepts,
    type_name_of,
)

__all__ = [
    "Problem", "GraphError", "Ref", "NodeInst", "GraphInput", "Graph", "FlatNode", "Source",
    "load_graph", "parse_graph", "flatten", "check_graph", "node_ports", "resolve_output",
    "with_outputs",
]

GRAPH_VERSION = 1
MAX_GRAPH_BYTES = 4 * 2**20
"""Largest graph file (or inline graph) accepted: 4 MiB. Bulk data belongs in input files."""
MAX_YAML_DEPTH = 64
"""Deepest nesting of mappings and lists in a graph (aliases expanded)."""
MAX_YAML_VALUES = 200_000
"""Most values (scalars, mappings, lists) a graph may hold: parsing stays within ~2 s."""
MAX_ALIAS_EXPANSION = 10_000
"""Most values the aliases of one graph file may stand for, all expansions counted: enough for
shared parameter blocks (``<<: *defaults``), far below a billion-laughs file."""
_ID = re.compile(r"^[A-Za-z_][A-Za-z0-9_\-]*$")
_TOP_KEYS = ("fabflow", "name", "description", "inputs", "nodes", "outputs", "ui")
"""``ui`` is the editor's layout (node positions, the viewer's camera): accepted, ignored."""
_NODE_KEYS = ("type", "in", "params", "description")


# ---------------------------------------------------------------------------------------------
# problems
@dataclasses.dataclass
class Problem:
    file: str
    line: int
    col: int
    message: str
    name: str | None = None
    severity: str = "error"
    node: str | None = None    # the node it belongs to ("$input" for a graph input's default)
    field: str | None = None   # the node's param or input port it belongs to

    def __str__(self) -> str:
        return f"{self.file}:{self.line}:{self.col}: {self.severity}: {self.message}"

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


class GraphError(Exception):
    """A graph that cannot run; ``problems`` lists every reason."""

    def __init__(self, problems: list[Problem]) -> None:
        self.problems = problems
        super().__init__("\n".join(str(p) for p in problems))


def _suggest(name: str, options) -> str:
    close = difflib.get_close_matches(str(name), [str(o) for o in options], n=1, cutoff=0.6)
    return f"; did you mean {close[0]!r}?" if close else ""


# ---------------------------------------------------------------------------------------------
# YAML with positions
class _Map(dict):
    """A mapping that remembers where its keys and values stand in the file."""

    mark: Any = None

    def __init__(self) -> None:
        super().__init__()
        self.key_marks: dict = {}
        self.value_marks: dict = {}


# libyaml's parser when PyYAML has it (about 25x faster than the pure-Python one, which needs
# ~25 s per MiB of dense YAML); the constructors (and so positions and checks) are the same
_SafeLoader: Any = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


class _Loader(_SafeLoader):
    pass


def _construct_mapping(loader: _Loader, node: yaml.MappingNode, deep: bool = False) -> _Map:
    loader.flatten_mapping(node)
    m = _Map()
    m.mark = node.start_mark
    for key_node, value_node in node.value:
        key = loader.construct_object(key_node, deep=True)
        if not isinstance(key, (str, int, float, bool)) and key is not None:
            raise yaml.constructor.ConstructorError(
                None, None, "mapping keys must be plain scalars", key_node.start_mark)
        if key in m:
            loader.fabflow_duplicates.append((key, key_node.start_mark))
        m[key] = loader.construct_object(value_node, deep=True)
        m.key_marks[key] = key_node.start_mark
        m.value_marks[key] = value_node.start_mark
    return m


_Loader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)
MAX_INT_DIGITS = 1000
"""Most digits an integer in a graph may have (as on the bridge)."""


def _construct_int(loader: _Loader, node: yaml.ScalarNode) -> int:
    digits = sum(c.isdigit() for c in str(node.value))
    if digits > MAX_INT_DIGITS:
        raise yaml.constructor.ConstructorError(
            None, None, f"an integer of {digits} digits (at most {MAX_INT_DIGITS})",
            node.start_mark)
    return yaml.constructor.SafeConstructor.construct_yaml_int(loader, node)


_Loader.add_constructor("tag:yaml.org,2002:int", _construct_int)


def _pos(mark: Any) -> tuple[int, int]:
    return (mark.line + 1, mark.column + 1) if mark is not None else (1, 1)


# the characters YAML 1.1 accepts (PyYAML's Reader.NON_PRINTABLE, inverted)
_NON_PRINTABLE = re.compile("[^\x09\x0A\x0D\x20-\x7E\x85\xA0-\uD7FF\uE000-\uFFFD"
                            "\U00010000-\U0010FFFF]")


def _unprintable(text: str) -> int | None:
    m = _NON_PRINTABLE.search(text)
    return m.start() if m else None


def _line_col(text: str, offset: int) -> tuple[int, int]:
    line = text.count("\n", 0, offset)
    return line + 1, offset - (text.rfind("\n", 0, offset) + 1) + 1


def _check_structure(text: str) -> tuple[tuple[int, int], str] | None:
    """Bound the nesting depth and what aliases expand to, on the parser's event stream
    (iterative, nothing constructed yet), so neither a deeply nested file nor a billion-laughs
    file reaches the recursive composer. The problem (position, message), or None."""
    sizes: dict[str, tuple[int, int]] = {}  # anchor -> (values it stands for, its depth)
    open_: list[list] = []  # [anchor, values so far, deepest level below]
    expanded = values = 0
    try:
        for ev in yaml.parse(text, Loader=_SafeLoader):
            values += 1
            if values > MAX_YAML_VALUES:
                return _pos(ev.start_mark), (
                    f"the graph holds more than {MAX_YAML_VALUES} values; put bulk data in an "
                    "input file (a mesh, an array) instead of the graph")
            if isinstance(ev, yaml.AliasEvent):
                n, d = sizes.get(ev.anchor, (1, 0))
                expanded += n
                if expanded > MAX_ALIAS_EXPANSION:
                    return _pos(ev.start_mark), (
                        f"the aliases of this graph expand to more than {MAX_ALIAS_EXPANSION} "
                        f"values (at *{ev.anchor}); graph files may use anchors and aliases "
                        "only for small repeated pieces (aliases of aliases multiply)")
                if len(open_) + d > MAX_YAML_DEPTH:
                    return _pos(ev.start_mark), (
                        f"the alias *{ev.anchor} nests the graph deeper than {MAX_YAML_DEPTH} "
                        "levels")
                if open_:
                    open_[-1][1] += n
                    open_[-1][2] = max(open_[-1][2], d)
            elif isinstance(ev, (yaml.MappingStartEvent, yaml.SequenceStartEvent)):
                if len(open_) >= MAX_YAML_DEPTH:
                    return _pos(ev.start_mark), (
                        f"mappings and lists nest deeper than {MAX_YAML_DEPTH} levels here; a "
                        "graph needs a handful")
                open_.append([ev.anchor, 1, 0])
            elif isinstance(ev, (yaml.MappingEndEvent, yaml.SequenceEndEvent)):
                anchor, n, d = open_.pop()
                if anchor is not None:
                    sizes[anchor] = (n, d + 1)
                if open_:
                    open_[-1][1] += n
                    open_[-1][2] = max(open_[-1][2], d + 1)
            elif isinstance(ev, yaml.ScalarEvent):
                if ev.anchor is not None:
                    sizes[ev.anchor] = (1, 0)
                if open_:
                    open_[-1][1] += 1
    except yaml.YAMLError:
        return None  # the loader reports it, with its position
    return None


# ---------------------------------------------------------------------------------------------
# model
@dataclasses.dataclass(frozen=True)
class Ref:
    """``$input`` (input set) or ``node.port`` (node set; port None = the node's only output)."""

    node: str | None = None
    port: str | None = None
    input: str | None = None

    def __str__(self) -> str:
        if self.input is not None:
            return f"${self.input}"
        return f"{self.node}.{self.port}" if self.port else str(self.node)


@dataclasses.dataclass(frozen=True)
class Lit:
    value: Any


@dataclasses.dataclass
class NodeInst:
    id: str
    type: str
    inputs: dict[str, Ref | Lit]
    params: dict[str, Any]
    pos: tuple[int, int]
    key_pos: dict[str, tuple[int, int]]
    subgraph: Graph | None = None
    spec: NodeSpec | None = None


@dataclasses.dataclass
class GraphInput:
    name: str
    type: str
    default: Any = None  # Lit, a NodeInst (node default) or None (required)
    pos: tuple[int, int] = (1, 1)
    doc: str = ""


@dataclasses.dataclass
class Graph:
    name: str
    description: str
    inputs: dict[str, GraphInput]
    nodes: dict[str, NodeInst]
    outputs: dict[str, Ref]
    source: str
    base_dir: Path | None
    output_pos: dict[str, tuple[int, int]] = dataclasses.field(default_factory=dict)
    warnings: list[Problem] = dataclasses.field(default_factory=list)
    paths: PathPolicy = UNRESTRICTED  # what this graph may include and read

    def output_type(self, name: str) -> str:
        return _ref_type(self, self.outputs[name]) or "Any"

    def describe(self) -> dict:
        """Inputs, params (with defaults and ranges), outputs: for clients and the bridge."""
        inputs = []
        for gi in self.inputs.values():
            d: dict = {"name": gi.name, "type": gi.type, "required": gi.default is None}
            if isinstance(gi.default, Lit):
                d["default"] = jsonable(gi.default.value, "keep")
            elif isinstance(gi.default, NodeInst):
                d["default"] = {"node": gi.default.type,
                                "params": jsonable(gi.default.params, "keep")}
            inputs.append(d)
        params = []
        for n in self.nodes.values():
            if n.spec is None:
                continue
            for p in n.spec.params:
                d = {"node": n.id, "name": p.name, "type": p.type,
                     "default": jsonable(n.params.get(p.name, p.default), "keep"), "doc": p.doc}
                if p.lo is not None or p.hi is not None:
                    d["range"] = [p.lo, p.hi]
                if p.choices is not None:
                    d["choices"] = list(p.choices)
                params.append(d)
        outputs = [{"name": k, "type": self.output_type(k)} for k in self.outputs]
        return {"name": self.name, "description": self.description, "inputs": inputs,
                "params": params, "outputs": outputs}


# ---------------------------------------------------------------------------------------------
# parsing
class _Parser:
    def __init__(self, source: str, registry: Registry, base_dir: Path | None,
                 stack: tuple[str, ...], paths: PathPolicy) -> None:
        self.source = source
        self.registry = registry
        self.base_dir = base_dir
        self.stack = stack
        self.paths = paths
        self.problems: list[Problem] = []
        self.warnings: list[Problem] = []

    def err(self, pos: tuple[int, int], msg: str, name: str | None = None,
            node: str | None = None, field: str | None = None) -> None:
        self.problems.append(Problem(self.source, pos[0], pos[1], msg, name, "error", node,
                                     field))

    def warn(self, pos: tuple[int, int], msg: str, name: str | None = None,
             node: str | None = None, field: str | None = None) -> None:
        self.warnings.append(Problem(self.source, pos[0], pos[1], msg, name, "warning", node,
                                     field))

    # -- entry ---------------------------------------------------------------------------------
    def parse(self, text: str) -> Graph | None:
        size = len(text.encode("utf-8", "surrogatepass"))
        if size > MAX_GRAPH_BYTES:
            self.err((1, 1), f"the graph is {size / 2**20:.1f} MiB, more than the "
                             f"{MAX_GRAPH_BYTES // 2**20} MiB a graph may have; put bulk data "
                             "in an input file (a mesh, an array) instead of the graph")
            return None
        bad = _unprintable(text)
        if bad is not None:
            self.err(_line_col(text, bad), f"the character {text[bad]!r} (U+{ord(text[bad]):04X}) "
                     "is not allowed in a graph (YAML permits no control characters besides tab "
                     "and newlines); remove it, or write it as an escape in a double-quoted "
                     "string")
            return None
        limit = _check_structure(text)
        if limit is not None:
            self.err(*limit)
            return None
        loader = _Loader(text)
        loader.fabflow_duplicates = []
        try:
            doc = loader.get_single_data()
        except yaml.YAMLError as exc:
            mark = getattr(exc, "problem_mark", None)
            line, col = _pos(mark)
            self.err((line, col), f"not valid YAML: {getattr(exc, 'problem', exc)}")
            return None
        finally:
            loader.dispose()
        for key, mark in loader.fabflow_duplicates:
            self.err(_pos(mark), f"duplicate key {key!r} (node ids and keys must be unique)",
                     str(key))
        if not isinstance(doc, _Map):
            self.err((1, 1), "a graph file must be a YAML mapping with 'nodes:'")
            return None
        for k in doc:
            if k not in _TOP_KEYS:
                self.err(_pos(doc.key_marks[k]),
                         f"unknown top-level key {k!r}{_suggest(k, _TOP_KEYS)}", str(k))
        version = doc.get("fabflow", GRAPH_VERSION)
        if version != GRAPH_VERSION:
            self.err(_pos(doc.value_marks.get("fabflow")),
                     f"graph format version {version!r} is not supported (this fabflow reads "
                     f"version {GRAPH_VERSION})")
        name = str(doc.get("name") or (Path(self.source).stem if self.source else "graph"))
        inputs = self._inputs(doc.get("inputs") or _Map(), doc)
        nodes = self._nodes(doc.get("nodes"), doc)
        outputs, out_pos = self._outputs(doc.get("outputs") or _Map())
        g = Graph(name, str(doc.get("description") or ""), inputs, nodes, outputs, self.source,
                  self.base_dir, out_pos, paths=self.paths)
        self._check(g)
        g.warnings = self.warnings
        return g

    def _inputs(self, raw: Any, doc: _Map) -> dict[str, GraphInput]:
        out: dict[str, GraphInput] = {}
        if not isinstance(raw, dict):
            self.err(_pos(doc.value_marks.get("inputs")), "'inputs' must be a mapping")
            return out
        for name, spec in raw.items():
            pos = _pos(raw.key_marks.get(name)) if isinstance(raw, _Map) else (1, 1)
            if not isinstance(name, str) or not _ID.match(name):
                self.err(pos, f"graph input name {name!r} is not a valid identifier",
                         str(name), node=f"${name}")
                continue
            if not isinstance(spec, dict):
                spec = {"type": type_name_of(type(spec)), "default": spec}
            tname = str(spec.get("type", "Any"))
            if not _known_type(tname):
                self.err(pos, f"graph input {name!r}: unknown type {tname!r}"
                         f"{_suggest(tname, list(TYPE_REGISTRY) + list(BUILTIN_TYPE_NAMES))}",
                         name, node=f"${name}")
            default: Any = None
            if "default" in spec:
                d = spec["default"]
                if isinstance(d, dict) and "node" in d:
                    dpos = _pos(spec.value_marks.get("default")) if isinstance(spec, _Map) \
                        else pos
                    default = self._node_inst(f"${name}", {"type": d["node"],
                                                            "params": d.get("params") or {}},
                                              dpos, d if isinstance(d, _Map) else None)
                else:
                    default = Lit(d.get("value") if isinstance(d, dict) and set(d) == {"value"}
                                  else d)
            out[name] = GraphInput(name, tname, default, pos, str(spec.get("description", "")))
        return out

    def _nodes(self, raw: Any, doc: _Map) -> dict[str, NodeInst]:
        out: dict[str, NodeInst] = {}
        if raw is None:
            self.err(_pos(doc.mark), "the graph has no 'nodes:' section")
            return out
        if not isinstance(raw, dict):
            self.err(_pos(doc.value_marks.get("nodes")), "'nodes' must be a mapping of node ids")
            return out
        for nid, body in raw.items():
            pos = _pos(raw.key_marks.get(nid)) if isinstance(raw, _Map) else (1, 1)
            if not isinstance(nid, str) or not _ID.match(nid):
                self.err(pos, f"node id {nid!r} must start with a letter and use letters, "
                         "digits, '_' or '-'", str(nid), node=str(nid))
                continue
            if not isinstance(body, dict):
                self.err(pos, f"node {nid!r} must be a mapping with 'type:'", nid, node=nid)
                continue
            for k in body:
                if k not in _NODE_KEYS:
                    kp = _pos(body.key_marks.get(k)) if isinstance(body, _Map) else pos
                    self.err(kp, f"node {nid!r}: unknown key {k!r}{_suggest(k, _NODE_KEYS)}",
                             str(k), node=nid)
            inst = self._node_inst(nid, body, pos, body if isinstance(body, _Map) else None)
            if inst is not None:
                out[nid] = inst
        return out

    def _node_inst(self, nid: str, body: dict, pos: tuple[int, int],
                   marks: _Map | None) -> NodeInst | None:
        tname = body.get("type")
        if not isinstance(tname, str) or not tname:
            self.err(pos, f"node {nid!r} has no 'type:'", nid, node=nid)
            return None
        ins_raw = body.get("in") or {}
        params_raw = body.get("params") or {}
        key_pos: dict[str, tuple[int, int]] = {"type": _pos(marks.value_marks.get("type"))
                                                if marks else pos}
        inputs: dict[str, Ref | Lit] = {}
        if not isinstance(ins_raw, dict):
            self.err(pos, f"node {nid!r}: 'in' must be a mapping of port: reference", nid, node=nid)
            ins_raw = {}
        for port, v in ins_raw.items():
            key_pos[f"in.{port}"] = _pos(ins_raw.key_marks.get(port)) \
                if isinstance(ins_raw, _Map) else pos
            inputs[str(port)] = _parse_ref(v)
        params: dict[str, Any] = {}
        if not isinstance(params_raw, dict):
            self.err(pos, f"node {nid!r}: 'params' must be a mapping", nid, node=nid)
            params_raw = {}
        for k, v in params_raw.items():
            key_pos[f"params.{k}"] = _pos(params_raw.key_marks.get(k)) \
                if isinstance(params_raw, _Map) else pos
            if isinstance(v, str) and v.startswith("$"):
                params[str(k)] = Ref(input=v[1:])
            else:
                params[str(k)] = _plain(v)
        inst = NodeInst(nid, tname, inputs, params, pos, key_pos)
        if tname.endswith((".yaml", ".yml")):
            inst.subgraph = self._subgraph(tname, key_pos["type"], nid)
        else:
            inst.spec = self.registry.get(tname)
            if inst.spec is None:
                self.err(key_pos["type"], f"unknown node type {tname!r}"
                         f"{_suggest(tname, self.registry.names())}", tname, node=nid)
        return inst

    def _subgraph(self, tname: str, pos: tuple[int, int], nid: str) -> Graph | None:
        path = Path(self.paths.locate(tname, self.base_dir, cwd_fallback=False))
        if not self.paths.allows(path):  # decided before the file is looked at
            self.err(pos, f"node {nid!r}: subgraph {tname!r} lies outside the folders this "
                     "server allows", tname, node=nid)
            return None
        key = str(path.resolve())
        if key in self.stack:
            self.err(pos, f"subgraph {tname!r} includes itself: "
                     f"{' -> '.join(Path(s).name for s in (*self.stack, key))}", tname, node=nid)
            return None
        if not path.is_file():
            self.err(pos, f"subgraph file {tname!r} not found (looked at {path})", tname, node=nid)
            return None
        sub = _Parser(str(path), self.registry, path.parent, (*self.stack, key), self.paths)
        try:
            text = read_graph_text(path)
        except GraphError as exc:
            self.problems += exc.problems
            return None
        g = sub.parse(text)
        # the including graph sees a subgraph's problems on the subgraph's node
        self.problems += [dataclasses.replace(q, node=nid, field=None) for q in sub.problems]
        return g

    def _outputs(self, raw: Any) -> tuple[dict[str, Ref], dict[str, tuple[int, int]]]:
        out: dict[str, Ref] = {}
        pos: dict[str, tuple[int, int]] = {}
        if not isinstance(raw, dict):
            self.err((1, 1), "'outputs' must be a mapping of name: node.port")
            return out, pos
        for name, v in raw.items():
            p = _pos(raw.key_marks.get(name)) if isinstance(raw, _Map) else (1, 1)
            pos[str(name)] = p
            r = _parse_ref(v)
            if not isinstance(r, Ref):
                self.err(p, f"output {name!r} must reference a node port like 'node.port'",
                         str(name))
                continue
            out[str(name)] = r
        return out, pos

    # -- checks --------------------------------------------------------------------------------
    def _check(self, g: Graph) -> None:
        for gi in g.inputs.values():
            if isinstance(gi.default, NodeInst):
                self._check_node(g, gi.default)
        for n in g.nodes.values():
            self._check_node(g, n)
        for name, ref in g.outputs.items():
            self._check_ref(g, ref, g.output_pos[name], f"output {name!r}")
        # cycles
        dg = nx.DiGraph()
        dg.add_nodes_from(g.nodes)
        for n in g.nodes.values():
            for r in list(n.inputs.values()):
                if isinstance(r, Ref) and r.node in g.nodes:
                    dg.add_edge(r.node, n.id)
        for cycle in nx.simple_cycles(dg):
            first = g.nodes[cycle[0]]
            self.err(first.pos, "cycle: " + " -> ".join([*cycle, cycle[0]]), cycle[0],
                     node=cycle[0])
        # unused outputs (warnings)
        used = {r.node for n in g.nodes.values() for r in n.inputs.values()
                if isinstance(r, Ref)} | {r.node for r in g.outputs.values()}
        for n in g.nodes.values():
            if n.id not in used:
                self.warn(n.pos, f"the outputs of node {n.id!r} are not used", n.id, node=n.id)

    def _check_ref(self, g: Graph, ref: Ref, pos: tuple[int, int], where: str,
                   node: str | None = None, field: str | None = None) -> str | None:
        at = {"node": node, "field": field}
        if ref.input is not None:
            if ref.input not in g.inputs:
                self.err(pos, f"{where}: unknown graph input ${ref.input}"
                         f"{_suggest(ref.input, g.inputs)}", ref.input, **at)
                return None
            return g.inputs[ref.input].type
        if ref.node not in g.nodes:
            self.err(pos, f"{where}: unknown node {ref.node!r}"
                     f"{_suggest(ref.node, list(g.nodes) + ['$' + i for i in g.inputs])}",
                     ref.node, **at)
            return None
        src = g.nodes[ref.node]
        ports = _output_ports(src)
        if ports is None:
            return None
        if ref.port is None:
            if len(ports) != 1:
                self.err(pos, f"{where}: node {ref.node!r} has several outputs "
                         f"({', '.join(ports)}); name one as '{ref.node}.<port>'", ref.node,
                         **at)
                return None
            return _ref_type(g, ref)
        if ref.port not in ports:
            self.err(pos, f"{where}: node {ref.node!r} ({src.type}) has no output "
                     f"{ref.port!r}{_suggest(ref.port, ports)}", ref.port, **at)
            return None
        return _ref_type(g, ref)

    def _check_node(self, g: Graph, n: NodeInst) -> None:
        if n.subgraph is None and n.spec is None:
            for r in n.inputs.values():
                if isinstance(r, Ref):
                    self._check_ref(g, r, n.pos, f"node {n.id!r}", n.id)
            return
        in_ports = _input_ports(n)
        if in_ports is None:
            return
        for port, r in n.inputs.items():
            pos = n.key_pos.get(f"in.{port}", n.pos)
            if port not in in_ports:
                self.err(pos, f"node {n.id!r} ({n.type}) has no input {port!r}"
                         f"{_suggest(port, in_ports)}", port, node=n.id, field=port)
                continue
            want = in_ports[port][0]
            if isinstance(r, Ref):
                got = self._check_ref(g, r, pos, f"node {n.id!r} input {port!r}", n.id, port)
            else:
                got = type_name_of(type(r.value))
            if got is None:
                continue
            if not (type_accepts(want, got) or
                    (is_list_type(got) and type_accepts(want, list_item_type(got)))):
                self.err(pos, f"node {n.id!r} input {port!r} expects {want}, but {r} gives "
                         f"{got}", port, node=n.id, field=port)
        for port, (_t, required) in in_ports.items():
            if required and port not in n.inputs and not (n.subgraph and port in n.params):
                self.err(n.pos, f"node {n.id!r} ({n.type}) is missing its required input "
                         f"{port!r}", port, node=n.id, field=port)
        if n.spec is not None:
            for k, v in n.params.items():
                pos = n.key_pos.get(f"params.{k}", n.pos)
                ps = n.spec.param(k)
                if ps is None:
                    self.err(pos, f"node {n.id!r} ({n.type}) has no param {k!r}"
                             f"{_suggest(k, [p.name for p in n.spec.params])}", k, node=n.id,
                             field=k)
                    continue
                if isinstance(v, Ref):
                    if v.input not in g.inputs:
                        self.err(pos, f"node {n.id!r} param {k!r}: unknown graph input "
                                 f"${v.input}{_suggest(v.input, g.inputs)}", v.input,
                                 node=n.id, field=k)
                    continue
                problem = ps.check(v)
                if problem:
                    self.err(pos, f"node {n.id!r} param {k!r} {problem}", k, node=n.id, field=k)
            for ps in n.spec.params:
                if ps.required and ps.name not in n.params:
                    self.err(n.pos, f"node {n.id!r} ({n.type}) needs param {ps.name!r}",
                             ps.name, node=n.id, field=ps.name)
        elif n.subgraph is not None:
            for k in n.params:
                if k not in n.subgraph.inputs:
                    self.err(n.key_pos.get(f"params.{k}", n.pos),
                             f"subgraph node {n.id!r} has no input {k!r}"
                             f"{_suggest(k, n.subgraph.inputs)}", k, node=n.id, field=k)


def _known_type(t: str) -> bool:
    if t in BUILTIN_TYPE_NAMES or t in TYPE_REGISTRY:
        return True
    return t.startswith("list[") and t.endswith("]") and _known_type(t[5:-1])


def _parse_ref(v: Any) -> Ref | Lit:
    if isinstance(v, dict) and set(v) == {"value"}:
        return Lit(_plain(v["value"]))
    if isinstance(v, str):
        if v.startswith("$"):
            return Ref(input=v[1:])
        node, _, port = v.partition(".")
        return Ref(node=node, port=port or None)
    return Lit(_plain(v))


def _plain(v: Any) -> Any:
    if isinstance(v, dict):
        return {k: _plain(x) for k, x in v.items()}
    if isinstance(v, list):
        return [_plain(x) for x in v]
    return v


def _input_ports(n: NodeInst) -> dict[str, tuple[str, bool]] | None:
    if n.spec is not None:
        return {p.name: (p.type, p.required) for p in n.spec.inputs}
    if n.subgraph is not None:
        return {gi.name: (gi.type, gi.default is None) for gi in n.subgraph.inputs.values()}
    return None


def _output_ports(n: NodeInst) -> dict[str, str] | None:
    if n.spec is not None:
        return {p.name: p.type for p in n.spec.outputs}
    if n.subgraph is not None:
        return {k: n.subgraph.output_type(k) for k in n.subgraph.outputs}
    return None


def _ref_type(g: Graph, ref: Ref) -> str | None:
    if ref.input is not None:
        gi = g.inputs.get(ref.input)
        return gi.type if gi else None
    ports = _delivered(g).get(ref.node)
    if ports is None:
        return None
    if ref.port is None:
        return next(iter(ports.values())) if len(ports) == 1 else None
    return ports.get(ref.port)


def _delivered(g: Graph) -> dict[str, dict[str, str]]:
    """Per node, the types its output ports deliver (mapping included), computed once."""
    cached = g.__dict__.get("_delivered")
    if cached is not None:
        return cached
    out: dict[str, dict] = {"__mapped__": {}}
    g.__dict__["_delivered"] = out
    try:
        order = _topo(g)
    except nx.NetworkXUnfeasible:  # a cycle: reported elsewhere; no mapping inferred
        order = list(g.nodes)
    for nid in order:
        n = g.nodes[nid]
        ports = _output_ports(n)
        if ports is None:
            continue
        want = _input_ports(n) or {}
        mapped = False
        for port, r in n.inputs.items():
            w = want.get(port, ("Any", False))[0]
            if isinstance(r, Ref):
                if r.input is not None:
                    got = g.inputs[r.input].type if r.input in g.inputs else "Any"
                else:
                    src = out.get(r.node) or {}
                    got = (src.get(r.port) if r.port else
                           (next(iter(src.values())) if len(src) == 1 else None)) or "Any"
            else:
                got = type_name_of(type(r.value))
            mapped = mapped or _is_mapped(w, got)
        if mapped:
            out["__mapped__"][nid] = True
        out[nid] = {k: (f"list[{t}]" if mapped else t) for k, t in ports.items()}
    return out


def _is_mapped(want: str, got: str) -> bool:
    if want == "Any" or type_accepts(want, got):
        return False
    return is_list_type(got) and type_accepts(want, list_item_type(got))


def parse_graph(text: str, source: str = "<inline>", base_dir: str | Path | None = None,
                registry: Registry | None = None, paths: PathPolicy = UNRESTRICTED) -> Graph:
    """Parse and validate graph YAML text; raise :class:`GraphError` with every problem.

    ``paths`` decides which subgraph files may be included (and, kept on the graph, which
    input files its nodes may read); relative ones are found beside ``base_dir``."""
    reg = registry or default_registry()
    p = _Parser(source, reg, Path(base_dir) if base_dir else None, (), paths)
    g = p.parse(text)
    if p.problems or g is None:
        raise GraphError(sorted(p.problems, key=lambda q: (q.file, q.line, q.col)))
    return g


def check_graph(text: str, source: str = "<inline>", base_dir: str | Path | None = None,
                registry: Registry | None = None, paths: PathPolicy = UNRESTRICTED
                ) -> tuple[Graph | None, list[Problem], list[Problem]]:
    """Parse and validate like :func:`parse_graph`, without raising: ``(graph, problems,
    warnings)``. The graph is there whenever the YAML could be read, problems or not (its
    nodes of unknown types have neither spec nor subgraph): the editor draws it and shows each
    problem on its node (``Problem.node``) and field (``Problem.field``)."""
    reg = registry or default_registry()
    p = _Parser(source, reg, Path(base_dir) if base_dir else None, (), paths)
    g = p.parse(text)
    return g, sorted(p.problems, key=lambda q: (q.file, q.line, q.col)), p.warnings


def node_ports(g: Graph) -> dict[str, dict]:
    """Per node of ``g``: ``{"inputs": {port: type}, "outputs": {port: type}, "mapped": bool}``
    (a subgraph node's ports are its graph's inputs and outputs; ``mapped``: the node maps
    over a list, so each output delivers ``list[type]``). Nodes of unknown types are left out."""
    delivered = _delivered(g)
    out: dict[str, dict] = {}
    for nid, n in g.nodes.items():
        ins = _input_ports(n)
        outs = _output_ports(n)
        if ins is None or outs is None:
            continue
        out[nid] = {"inputs": {k: t for k, (t, _req) in ins.items()},
                    "outputs": dict(outs),
                    "mapped": bool(delivered.get("__mapped__", {}).get(nid))}
    return out


def resolve_output(g: Graph, name: str) -> Ref:
    """What an output name asks for: a graph output, a graph input (``$surface``: the value
    it resolved to), a node port (``fem.von_mises``) or a node (its only/first output).
    Raises :class:`GraphError` (one problem, naming what exists)."""
    if name in g.outputs:
        return g.outputs[name]
    if name.startswith("$"):
        if name[1:] in g.inputs:
            return Ref(input=name[1:])
        raise GraphError([Problem(g.source, 1, 1, f"no graph input {name!r}"
                                  f"{_suggest(name[1:], g.inputs)}", name)])
    node, _, port = name.partition(".")
    n = g.nodes.get(node)
    if n is None:
        raise GraphError([Problem(g.source, 1, 1, (
            f"no graph output {name!r}; the graph has: {', '.join(g.outputs) or 'none'} (or "
            f"name a node port as 'node.port'{_suggest(node, g.nodes)})"), name)])
    ports = _output_ports(n) or {}
    if not port:
        if not ports:
            raise GraphError([Problem(g.source, 1, 1, f"node {node!r} has no outputs", name,
                                      node=node)])
        return Ref(node=node, port=next(iter(ports)))
    if port not in ports:
        raise GraphError([Problem(g.source, 1, 1, (
            f"node {node!r} ({n.type}) has no output {port!r} (outputs: "
            f"{', '.join(ports) or 'none'})"), name, node=node, field=port)])
    return Ref(node=node, port=port)


def with_outputs(g: Graph, names: list[str]) -> Graph:
    """``g`` with every name of ``names`` that is not a graph output added as one (see
    :func:`resolve_output`), so a run can return any node port or input. ``g`` itself when
    nothing is added. Raises :class:`GraphError` listing the unknown names."""
    extra: dict[str, Ref] = {}
    problems: list[Problem] = []
    for name in names:
        if name in g.outputs or name in extra:
            continue
        try:
            extra[name] = resolve_output(g, name)
        except GraphError as exc:
            problems += exc.problems
    if problems:
        raise GraphError(problems)
    if not extra:
        return g
    return dataclasses.replace(g, outputs={**g.outputs, **extra},
                               output_pos={**g.output_pos, **{k: (1, 1) for k in extra}})


def load_graph(path: str | Path, registry: Registry | None = None,
               paths: PathPolicy = UNRESTRICTED) -> Graph:
    """Load and validate a graph file (``paths``: see :func:`parse_graph`)."""
    path = Path(path)
    if not paths.allows(path):
        raise GraphError([Problem(str(path), 1, 1, str(paths.refusal(path, "graph file")))])
    if not path.is_file():
        raise GraphError([Problem(str(path), 1, 1, f"graph file {str(path)!r} not found")])
    return parse_graph(read_graph_text(path), str(path), path.parent, registry, paths)


def read_graph_text(path: str | Path) -> str:
    """A graph file's text: at most MAX_GRAPH_BYTES, UTF-8. Raises :class:`GraphError` with
    one problem (where and what) otherwise; the size is checked before anything is read."""
    path = Path(path)
    try:
        size = path.stat().st_size
        if size > MAX_GRAPH_BYTES:
            raise GraphError([Problem(str(path), 1, 1, (
                f"the graph file is {size / 2**20:.1f} MiB, more than the "
                f"{MAX_GRAPH_BYTES // 2**20} MiB a graph may have; put bulk data in an input "
                "file (a mesh, an array) instead of the graph"))])
        with open(path, "rb") as fh:
            data = fh.read(MAX_GRAPH_BYTES + 1)
    except OSError as exc:
        raise GraphError([Problem(str(path), 1, 1, f"cannot read the graph file: "
                                                   f"{exc.strerror or exc}")]) from None
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start)
        col = exc.start - (data.rfind(b"\n", 0, exc.start) + 1) + 1
        raise GraphError([Problem(str(path), line + 1, col, (
            f"the graph file is not UTF-8: byte 0x{data[exc.start]:02x} at offset {exc.start} "
            "cannot be decoded; save the file as UTF-8"))]) from None


# ---------------------------------------------------------------------------------------------
# flattening: subgraphs expanded, graph inputs resolved
@dataclasses.dataclass(frozen=True)
class Source:
    """Where a value comes from: a flat node's port, or a literal value."""

    node: str | None = None
    port: str | None = None
    value: Any = None
    is_value: bool = False


@dataclasses.dataclass
class FlatNode:
    id: str
    spec: NodeSpec
    inputs: dict[str, Source]
    params: dict[str, Any]
    mapped: tuple[str, ...]


def flatten(g: Graph, inputs: dict[str, Any] | None = None,
            overrides: dict[str, Any] | None = None) -> tuple[dict[str, FlatNode],
                                                              dict[str, Source]]:
    """Expand subgraphs and bind graph inputs.

    Returns the flat nodes (ids ``sub/inner`` for subgraph members, ``$name`` for node-valued
    input defaults) and the graph outputs as sources. ``overrides`` maps ``node.param`` (or a
    graph input name) to a value. Raises :class:`GraphError` for missing inputs or bad
    overrides.
    """
    inputs = dict(inputs or {})
    problems: list[Problem] = []
    overrides = dict(overrides or {})
    for key, v in list(overrides.items()):
        if "." not in key:
            if key not in g.inputs:
                problems.append(Problem(g.source, 1, 1, f"--set {key}: no graph input {key!r}"
                                        f"{_suggest(key, g.inputs)}", key))
            inputs.setdefault(key, v)
            del overrides[key]
    flat: dict[str, FlatNode] = {}
    used_overrides: set[str] = set()
    outs = _flatten_into(g, "", {k: Source(value=v, is_value=True) for k, v in inputs.items()},
                         overrides, used_overrides, flat, problems)
    for key in overrides:
        if key not in used_overrides:
            nid, _, pname = key.rpartition(".")
            cands = [f"{f.id}.{p.name}" for f in flat.values() for p in f.spec.params]
            problems.append(Problem(g.source, 1, 1, f"--set {key}: no node param {key!r}"
                                    f"{_suggest(key, cands)}", key))
    if problems:
        raise GraphError(problems)
    return flat, outs


def _flatten_into(g: Graph, prefix: str, bound: dict[str, Source], overrides: dict,
                  used: set, flat: dict[str, FlatNode], problems: list[Problem]
                  ) -> dict[str, Source]:
    inputs: dict[str, Source] = {}
    for gi in g.inputs.values():
        if gi.name in bound:
            inputs[gi.name] = bound[gi.name]
        elif isinstance(gi.default, Lit):
            inputs[gi.name] = Source(value=gi.default.value, is_value=True)
        elif isinstance(gi.default, NodeInst):
            fid = prefix + gi.default.id
            _add_flat(gi.default, fid, {}, overrides, used, flat, problems, g, prefix)
            inputs[gi.name] = Source(node=fid, port=gi.default.spec.outputs[0].name)
        else:
            problems.append(Problem(g.source, gi.pos[0], gi.pos[1],
                                    f"graph input {gi.name!r} ({gi.type}) has no default and "
                                    f"was not given: pass --input {gi.name}=FILE", gi.name))
    node_out: dict[str, dict[str, Source]] = {}
    for nid in _topo(g):
        n = g.nodes[nid]
        fid = prefix + nid

        def resolve(r: Ref | Lit) -> Source | None:
            if isinstance(r, Lit):
                return Source(value=r.value, is_value=True)
            if r.input is not None:
                return inputs.get(r.input)
            ports = node_out.get(r.node, {})
            if r.port is None:
                return next(iter(ports.values()), None) if len(ports) == 1 else None
            return ports.get(r.port)

        wired = {p: s for p, r in n.inputs.items() if (s := resolve(r)) is not None}
        if n.subgraph is not None:
            for k, v in n.params.items():
                if isinstance(v, Ref):
                    s = inputs.get(v.input)
                    if s is not None:
                        wired[k] = s
                else:
                    wired.setdefault(k, Source(value=v, is_value=True))
            node_out[nid] = _flatten_into(n.subgraph, fid + "/", wired, overrides, used, flat,
                                          problems)
        else:
            _add_flat(n, fid, wired, overrides, used, flat, problems, g, prefix, inputs)
            node_out[nid] = {p.name: Source(node=fid, port=p.name) for p in n.spec.outputs}
    outs: dict[str, Source] = {}
    for name, r in g.outputs.items():
        if r.input is not None:
            s = inputs.get(r.input)
        else:
            ports = node_out.get(r.node, {})
            s = ports.get(r.port) if r.port else next(iter(ports.values()), None)
        if s is not None:
            outs[name] = s
    return outs


def _add_flat(n: NodeInst, fid: str, wired: dict[str, Source], overrides: dict, used: set,
              flat: dict[str, FlatNode], problems: list[Problem], g: Graph, prefix: str,
              inputs: dict[str, Source] | None = None) -> None:
    spec = n.spec
    params: dict[str, Any] = {}
    for ps in spec.params:
        v = n.params.get(ps.name, ps.default)
        literal = not isinstance(v, Ref)  # written in this graph file (not bound or --set)
        if isinstance(v, Ref):
            s = (inputs or {}).get(v.input)
            if s is None or not s.is_value:
                problems.append(Problem(g.source, n.pos[0], n.pos[1],
                                        f"node {n.id!r} param {ps.name!r}: ${v.input} must be "
                                        "a plain value", ps.name))
                continue
            v = s.value
        via = None  # the override key that set it
        for key in (f"{fid}.{ps.name}", f"{fid.replace('$', '')}.{ps.name}"):
            if key in overrides:  # an input's default node answers to "surface.shape" too
                v = overrides[key]
                used.add(key)
                literal = False
                via = key
                break
        problem = ps.check(v) if (v is not None or ps.required) else None
        if problem:
            problems.append(Problem(g.source, n.pos[0], n.pos[1],
                                    f"node {fid!r} param {ps.name!r} {problem}",
                                    via or ps.name))
        params[ps.name] = ps.coerce(v) if not problem else v
        if literal and ps.name in spec.reads and isinstance(params[ps.name], str) \
                and params[ps.name]:
            params[ps.name] = g.paths.locate(params[ps.name], g.base_dir)
    mapped = []
    for p in spec.inputs:
        s = wired.get(p.name)
        if s is None:
            continue
        st = _source_type(s, flat)
        if _is_mapped(p.type, st):
            mapped.append(p.name)
    flat[fid] = FlatNode(fid, spec, wired, params, tuple(mapped))


def _source_type(s: Source, flat: dict[str, FlatNode]) -> str:
    if s.is_value:
        return type_name_of(type(s.value))
    fn = flat.get(s.node)
    if fn is None:
        return "Any"
    t = fn.spec.output(s.port).type
    return f"list[{t}]" if fn.mapped else t


def _topo(g: Graph) -> list[str]:
    dg = nx.DiGraph()
    dg.add_nodes_from(g.nodes)
    for n in g.nodes.values():
        for r in n.inputs.values():
            if isinstance(r, Ref) and r.node in g.nodes:
                dg.add_edge(r.node, n.id)
    return list(nx.topological_sort(dg))
