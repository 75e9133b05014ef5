"""The layering of docs/architecture.md, checked on the source (AST) of every module.

Every import counts: at module level, inside functions, under ``if TYPE_CHECKING:``, relative
ones, and ``importlib.import_module("...")`` / ``__import__("...")`` with a literal name.
A failure names the file, the line, the import and the rule it breaks. The rules:

- ``engine/`` (fabflow.engine) imports neither fabflow.nodes nor fabflow.server;
- ``server/`` (fabflow.server) never imports fabflow.nodes, and of third-party code only
  numpy, websockets, jsonschema, PyYAML and ruamel.yaml;
- in ``nodes/``, the node layer (a domain's ``nodes.py`` or ``nodes/`` package, and
  ``nodes/nodekit.py``) is the only one importing fabflow.engine; types and codecs modules may
  import ``fabflow.engine.types`` (the type protocol and codec registry) and nothing else of it;
  codecs modules may also import ``fabflow.engine.assets`` (they register the editor's assets);
  every other module (kernels, ``errors.py``, ``__init__.py``) imports no engine at all;
- ``nodes/geometry/`` imports only the standard library, numpy, scipy, trimesh and
  fabflow.nodes.errors;
- kernels (and types and codecs) import no node-layer module: a kernel needing another
  domain's work calls that domain's kernel, never its node wrapper;
- types modules import no kernel module (only other types modules, the geometry core and
  fabflow.nodes.errors) and no matplotlib;
- nothing imports the bare folder names ``engine``, ``nodes``, ``server`` (ruff's TID251 bans
  them too);
- one entry point per domain, each a node-layer module;
- every package folder is in pyproject's explicit package list;
- no file refers to documents outside the repository.
"""

from __future__ import annotations

import ast
import sys
import tomllib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LAYERS = ("engine", "nodes", "server")  # folder -> fabflow.<folder>
BARE = frozenset(LAYERS)
GEOMETRY_THIRD_PARTY = frozenset({"numpy", "scipy", "trimesh"})


@dataclass(frozen=True)
class Import:
    module: str  # the importing module, e.g. fabflow.nodes.field.geodesic
    path: str  # its file, relative to the repository
    line: int
    target: str  # the imported module, absolute, e.g. fabflow.engine.types

    def under(self, prefix: str) -> bool:
        return self.target == prefix or self.target.startswith(prefix + ".")

    def where(self) -> str:
        return f"{self.path}:{self.line}: {self.module} imports {self.target}"


def _modules(root: Path = ROOT) -> dict[str, Path]:
    """fabflow.* module name -> file, for every .py file under engine/, nodes/, server/."""
    out = {}
    for layer in LAYERS:
        for f in sorted((root / layer).rglob("*.py")):
            if "__pycache__" in f.parts:
                continue
            parts = ["fabflow", *f.relative_to(root).with_suffix("").parts]
            if parts[-1] == "__init__":
                parts.pop()
            out[".".join(parts)] = f
    return out


def _imports(module: str, path: Path, source: str, known: set[str]) -> list[Import]:
    """Every import in ``source`` resolved to an absolute module name.

    ``from X import a`` counts as importing ``X.a`` when that is a module of the tree
    (``from . import codecs``), else as importing ``X``.
    """
    is_pkg = path.name == "__init__.py"
    package = module if is_pkg else module.rpartition(".")[0]
    rel = str(path.relative_to(ROOT)) if path.is_absolute() else str(path)
    found = []
    for node in ast.walk(ast.parse(source, filename=str(path))):
        if isinstance(node, ast.Import):
            found += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base_parts = package.split(".")
                base_parts = base_parts[: len(base_parts) - (node.level - 1)]
                base = ".".join(base_parts + ([node.module] if node.module else []))
            else:
                base = node.module or ""
            for a in node.names:
                sub = f"{base}.{a.name}"
                found.append((node.lineno, sub if sub in known else base))
        elif (isinstance(node, ast.Call) and node.args
              and isinstance(node.args[0], ast.Constant) and isinstance(node.args[0].value, str)
              and ((isinstance(node.func, ast.Attribute) and node.func.attr == "import_module")
                   or (isinstance(node.func, ast.Name) and node.func.id == "__import__"))):
            found.append((node.lineno, node.args[0].value))
    return [Import(module, rel, line, target) for line, target in dict.fromkeys(found)]


def _all_imports() -> list[Import]:
    mods = _modules()
    known = set(mods)
    out = []
    for name, f in mods.items():
        out += _imports(name, f, f.read_text(encoding="utf-8"), known)
    return out


IMPORTS = _all_imports()


# ---- what kind of module is this (nodes/ only) ---------------------------------------------
def _parts(module: str) -> list[str]:
    return module.split(".")[2:]  # fabflow.nodes.frame.nodes.pipeline -> [frame, nodes, pipeline]


def is_node_layer(module: str) -> bool:
    p = _parts(module)
    return p == ["nodekit"] or (len(p) >= 2 and p[1] == "nodes")


def is_types(module: str) -> bool:
    p = _parts(module)
    return bool(p) and p[-1] == "types" and len(p) <= 2


def is_codecs(module: str) -> bool:
    p = _parts(module)
    return bool(p) and p[-1] == "codecs" and len(p) <= 2


def is_geometry(module: str) -> bool:
    return _parts(module)[:1] == ["geometry"]


def kind(module: str) -> str:
    if is_node_layer(module):
        return "node layer"
    if is_types(module):
        return "types"
    if is_codecs(module):
        return "codecs"
    if is_geometry(module):
        return "geometry core"
    return "kernel"


def _fail(rule: str, bad: list[Import], why: Callable[[Import], str] | None = None) -> None:
    if bad:
        lines = "\n".join(f"  {b.where()}" + (f"  ({why(b)})" if why else "") for b in bad)
        pytest.fail(f"{rule}: {len(bad)} import{'s' * (len(bad) != 1)} break it\n{lines}",
                    pytrace=False)


def _in(layer: str) -> list[Import]:
    return [i for i in IMPORTS if i.module == f"fabflow.{layer}"
            or i.module.startswith(f"fabflow.{layer}.")]


# ---- the rules ------------------------------------------------------------------------------
def test_engine_imports_neither_nodes_nor_server():
    bad = [i for i in _in("engine") if i.under("fabflow.nodes") or i.under("fabflow.server")]
    _fail("engine/ knows nothing of the node library or the bridge", bad)


def test_server_never_imports_nodes():
    bad = [i for i in _in("server") if i.under("fabflow.nodes")]
    _fail("server/ talks to the engine only, never to fabflow.nodes", bad)


SERVER_THIRD_PARTY = frozenset({"numpy", "websockets", "jsonschema", "yaml", "ruamel"})


def test_server_third_party_imports():
    """The bridge needs websockets and jsonschema, numpy for the wire's arrays, PyYAML (the
    engine's graphs) and ruamel.yaml (the editor's round-trip saves); no geometry library."""
    bad = [i for i in _in("server") if not i.target.startswith("fabflow")
           and i.target.partition(".")[0] not in sys.stdlib_module_names
           and i.target.partition(".")[0] not in SERVER_THIRD_PARTY]
    _fail("server/ imports the standard library, fabflow.engine and "
          + ", ".join(sorted(SERVER_THIRD_PARTY)) + " only", bad)


def test_only_the_node_layer_imports_the_engine():
    bad = []
    for i in _in("nodes"):
        if not i.under("fabflow.engine") or is_node_layer(i.module):
            continue
        if (is_types(i.module) or is_codecs(i.module)) and i.under("fabflow.engine.types"):
            continue
        if is_codecs(i.module) and i.under("fabflow.engine.assets"):
            continue  # codecs register the editor's assets (the UR5's link meshes)
        bad.append(i)
    _fail("in nodes/, only node wrappers (nodes.py / nodes/ package, nodekit.py) import "
          "fabflow.engine; types and codecs may import fabflow.engine.types (codecs also "
          "fabflow.engine.assets) only; kernels "
          "raise KernelError/ValueError instead of importing NodeError", bad,
          lambda i: f"{kind(i.module)} module")


def test_kernels_import_no_node_layer_module():
    bad = [i for i in _in("nodes") if not is_node_layer(i.module)
           and i.target.startswith("fabflow.nodes.") and is_node_layer(i.target)]
    _fail("only node wrappers import node wrappers: kernels, types and codecs call kernels "
          "(the logic a node wraps lives in a kernel module)", bad,
          lambda i: f"{kind(i.module)} module")


def test_geometry_core_imports_only_numpy_scipy_trimesh_and_errors():
    bad = []
    for i in _in("nodes"):
        if not is_geometry(i.module):
            continue
        top = i.target.partition(".")[0]
        if i.under("fabflow.nodes.geometry") or i.under("fabflow.nodes.errors"):
            continue
        if top in GEOMETRY_THIRD_PARTY or (top in sys.stdlib_module_names and top != "fabflow"):
            continue
        bad.append(i)
    _fail("nodes/geometry/ imports only the standard library, numpy, scipy, trimesh and "
          "fabflow.nodes.errors", bad)


def _types_may_import(target: str) -> bool:
    if not target.startswith("fabflow."):
        return target.partition(".")[0] != "matplotlib"
    return (target.startswith("fabflow.engine.types") or is_types(target)
            or target == "fabflow.nodes.errors" or target == "fabflow.nodes.geometry"
            or target.startswith("fabflow.nodes.geometry."))


def test_types_import_no_kernels_and_no_matplotlib():
    bad = [i for i in _in("nodes") if is_types(i.module) and not _types_may_import(i.target)]
    _fail("types modules are pure data: they import other types modules, the geometry core, "
          "fabflow.nodes.errors and fabflow.engine.types, never a kernel or matplotlib", bad,
          lambda i: "matplotlib" if i.target.startswith("matplotlib") else f"{kind(i.target)}"
          if i.target.startswith("fabflow.nodes") else "engine beyond engine.types")


def test_no_bare_folder_imports():
    bad = [i for i in IMPORTS if i.target.partition(".")[0] in BARE]
    _fail("engine/nodes/server import as fabflow.engine/fabflow.nodes/fabflow.server only", bad)


def _pyproject() -> dict:
    return tomllib.loads((ROOT / "pyproject.toml").read_text())


def test_one_node_layer_entry_point_per_domain():
    eps = _pyproject()["project"]["entry-points"]["fabflow.nodes"]
    problems = []
    domains: dict[str, list[str]] = {}
    for name, target in eps.items():
        p = target.split(".")
        if p[:2] != ["fabflow", "nodes"] or not is_node_layer(target):
            problems.append(f"  {name} = {target!r}: not a node-layer module "
                            "(fabflow.nodes.<domain>.nodes)")
        domains.setdefault(p[2] if len(p) > 2 else target, []).append(name)
    problems += [f"  domain {d!r} has {len(n)} entry points: {', '.join(n)}"
                 for d, n in domains.items() if len(n) > 1]
    if problems:
        pytest.fail("pyproject.toml [project.entry-points.\"fabflow.nodes\"]: one entry point per "
                    "domain, each its node layer\n" + "\n".join(problems), pytrace=False)


def test_every_package_folder_is_in_the_package_list():
    tool = _pyproject()["tool"]["setuptools"]
    listed = set(tool["packages"])
    dirs = tool["package-dir"]
    folders = {"fabflow": ROOT / "fabflow"}
    for layer in LAYERS:
        for init in (ROOT / layer).rglob("__init__.py"):
            rel = init.parent.relative_to(ROOT).parts
            folders[".".join(("fabflow", *rel))] = init.parent
    missing = sorted(set(folders) - listed)
    stale = sorted(listed - set(folders))
    assert not missing, (f"pyproject.toml [tool.setuptools] packages lacks {missing}: add every "
                         "folder with an __init__.py (and `make setup` reinstalls)")
    assert not stale, f"pyproject.toml [tool.setuptools] packages lists missing folders {stale}"
    for layer in LAYERS:
        assert dirs.get(f"fabflow.{layer}") == layer, f"package-dir must map fabflow.{layer}"


# ---- documents ------------------------------------------------------------------------------
SKIP_DIRS = {".git", ".venv", "out", "build", "dist", "__pycache__", ".pytest_cache",
             ".ruff_cache", ".hypothesis", "node_modules"}
# built from pieces so that this file does not match itself
OUTSIDE = ("DESIGN" + ".md", "REFERENCES" + ".md", ".." + "/shared")
# test meshes that are too big for the repository: optional, the tests skip without them
DATA = ".." + "/shared/data"


def _repository_files():
    for f in ROOT.rglob("*"):
        rel = f.relative_to(ROOT)
        if (f.is_file() and not SKIP_DIRS.intersection(rel.parts)
                and not any(p.endswith(".egg-info") for p in rel.parts)):
            yield rel, f


def test_no_file_refers_to_documents_outside_the_repository():
    bad = []
    for rel, f in _repository_files():
        data = f.read_bytes()
        if b"\0" in data[:8192]:
            continue  # binary
        for n, line in enumerate(data.decode("utf-8", "replace").splitlines(), 1):
            for word in OUTSIDE:
                if word in line.replace(DATA, ""):
                    bad.append(f"  {rel}:{n}: {word}: {line.strip()[:90]}")
    assert not bad, ("the repository must stand alone (the architecture is docs/architecture.md):"
                     "\n" + "\n".join(bad))


# ---- the checker itself ---------------------------------------------------------------------
def test_checker_finds_every_kind_of_import():
    src = (
        "from __future__ import annotations\n"
        "from typing import TYPE_CHECKING\n"
        "from .types import Mesh\n"
        "from . import codecs\n"
        "from ..errors import KernelError\n"
        "if TYPE_CHECKING:\n"
        "    from fabflow.engine import Context\n"
        "def f():\n"
        "    import importlib\n"
        "    from fabflow.engine.node import NodeError\n"
        "    importlib.import_module('fabflow.server.app')\n"
    )
    known = {"fabflow.nodes.field.types", "fabflow.nodes.field.codecs", "fabflow.nodes.errors"}
    found = _imports("fabflow.nodes.field.geodesic", Path("nodes/field/geodesic.py"), src, known)
    targets = [(i.line, i.target) for i in found]
    assert (3, "fabflow.nodes.field.types") in targets
    assert (4, "fabflow.nodes.field.codecs") in targets
    assert (5, "fabflow.nodes.errors") in targets
    assert (7, "fabflow.engine") in targets and (10, "fabflow.engine.node") in targets
    assert (11, "fabflow.server.app") in targets
    pkg = _imports("fabflow.nodes.frame", Path("nodes/frame/__init__.py"),
                   "from . import codecs\n", {"fabflow.nodes.frame.codecs"})
    assert [i.target for i in pkg] == ["fabflow.nodes.frame.codecs"]
    assert kind("fabflow.nodes.frame.nodes") == kind("fabflow.nodes.frame.nodes.pipeline")
    assert kind("fabflow.nodes.nodekit") == "node layer"
    assert kind("fabflow.nodes.types") == kind("fabflow.nodes.fem.types") == "types"
    assert kind("fabflow.nodes.fem.codecs") == "codecs"
    assert kind("fabflow.nodes.geometry.halfedge") == "geometry core"
    assert kind("fabflow.nodes.field.stripe_types") == kind("fabflow.nodes.errors") == "kernel"


def test_no_module_loaded_under_a_bare_folder_name():
    """Loading every node module (and the bridge) imports nothing as ``engine``/``nodes``/``server``
    (a second copy of a module, with its own TYPE_REGISTRY)."""
    from fabflow.engine.registry import Registry

    reg = Registry()
    reg.load_entry_points()
    import fabflow.server.app  # noqa: F401

    assert not reg.load_errors, reg.load_errors
    stray = sorted(m for m in sys.modules if m.partition(".")[0] in BARE)
    assert not stray, f"modules loaded under a bare folder name: {stray}"
