"""The graph files a server offers (blocking file access: the machine offloads it)."""

from __future__ import annotations

import os
import secrets
from pathlib import Path
from typing import Any

from fabflow.engine.graph import (
    Graph,
    GraphError,
    Problem,
    _check_structure,
    check_graph,
    load_graph,
    node_ports,
    read_graph_text,
)
from fabflow.engine.paths import PathPolicy
from fabflow.engine.registry import Registry

from .graph_edit import EditError, apply_model, model_to_yaml, plain_json, text_to_model

__all__ = ["GraphLibrary", "problem_json"]


def problem_json(p: Problem, positions: bool = True) -> dict:
    """A problem as the editor's validation shows it: on its node and field."""
    d: dict[str, Any] = {"node": p.node, "field": p.field, "message": p.message,
                         "severity": p.severity}
    if positions:
        d["line"] = p.line
        d["column"] = p.col
        d["file"] = p.file
    return d


class GraphLibrary:
    """The graph files a server offers, by name (file stem, relative path or declared name)."""

    def __init__(self, roots: list[str], registry: Registry, paths: PathPolicy) -> None:
        self.roots = [Path(r).resolve() for r in roots]
        self.registry = registry
        self.paths = paths
        self._cache: dict[Path, tuple[int, Graph | Exception]] = {}

    def files(self) -> dict[str, Path]:
        out: dict[str, Path] = {}
        for root in self.roots:
            for p in sorted(root.rglob("*")):
                if p.suffix not in (".yaml", ".yml") or not p.is_file():
                    continue
                rel = p.relative_to(root)
                if any(part.startswith(".") for part in rel.parts):
                    continue
                out.setdefault(rel.with_suffix("").as_posix(), p)
        return out

    def load(self, path: Path) -> Graph:
        """The validated graph (cached until the file changes); raises GraphError."""
        mtime = path.stat().st_mtime_ns
        hit = self._cache.get(path)
        if hit is not None and hit[0] == mtime:
            if isinstance(hit[1], Exception):
                raise hit[1]
            return hit[1]
        try:
            g = load_graph(path, registry=self.registry, paths=self.paths)
        except Exception as exc:
            self._cache[path] = (mtime, exc)
            raise
        self._cache[path] = (mtime, g)
        return g

    def lookup(self, name: str) -> Path | None:
        files = self.files()
        n = name.replace("\\", "/")
        for cand in (n, n.removesuffix(".yaml").removesuffix(".yml")):
            if cand in files:
                return files[cand]
        stem = Path(n).stem if n.endswith((".yaml", ".yml")) else None
        if stem is not None:  # "graphs/x.yaml" given as a path on the client side
            by_stem = [p for k, p in files.items() if Path(k).name == stem]
            if len(by_stem) == 1:
                return by_stem[0]
        for p in files.values():  # the graph's declared name
            try:
                g = self.load(p)
            except Exception:
                continue
            if g.name == name:
                return p
        return None

    # -- the editor ----------------------------------------------------------------------------
    def name_of(self, path: str | Path) -> str | None:
        """The name a graph file is offered under (None: not offered)."""
        try:
            real = Path(path).resolve()
        except OSError:
            return None
        for name, p in self.files().items():
            if p.resolve() == real:
                return name
        return None

    def editable(self, path: Path) -> bool:
        """Whether ``path`` (a real file, symlinks resolved) lies below a ``--graphs`` folder."""
        try:
            real = path.resolve(strict=True)
        except OSError:
            return False
        return real.is_file() and any(real.is_relative_to(r) for r in self.roots)

    def check(self, text: str, path: Path | None) -> tuple[Graph | None, list[Problem],
                                                           list[Problem]]:
        """Validate graph text as if it were the file ``path`` (subgraphs and the path rules
        are that file's; without a path, the first graphs folder's)."""
        base = path.parent if path is not None else (self.roots[0] if self.roots else None)
        source = str(path) if path is not None else "<model>"
        return check_graph(text, source, base, self.registry, self.paths)

    def source(self, path: Path, allow_edit: bool) -> dict:
        """The ``graph_source`` reply's content for the file ``path``. Raises GraphError when
        the file cannot be read at all (too big, not UTF-8)."""
        text = read_graph_text(path)
        limit = _check_structure(text)
        model: Any = None
        if limit is None:
            try:
                model = text_to_model(text)
            except Exception:  # noqa: BLE001 - not a mapping, bad YAML: the problems say why
                model = None
        g, problems, warnings = check_graph(text, str(path), path.parent, self.registry,
                                            self.paths)
        ports = node_ports(g) if g is not None else {}
        subgraphs = {}
        if g is not None:
            for nid, n in g.nodes.items():
                if n.subgraph is not None:
                    sub = self.name_of(n.subgraph.source)
                    if sub is not None:
                        subgraphs[nid] = sub
        name = self.name_of(path) or path.stem
        return {"name": name, "file": path.name, "yaml": text, "model": model,
                "editable": bool(allow_edit and self.editable(path)),
                "ports": ports, "subgraphs": subgraphs,
                "problems": [problem_json(p) for p in problems],
                "warnings": [problem_json(p) for p in warnings]}

    def validate(self, path: Path | None, model: dict | None) -> dict:
        """The ``validation`` reply's content: the model's problems (or the file's, with
        positions, when there is no model)."""
        if model is not None:
            try:
                text = model_to_yaml(model)
            except EditError as exc:
                return {"ok": False, "problems": [{"node": None, "field": None,
                                                   "message": str(exc), "severity": "error"}],
                        "warnings": [], "ports": {}}
        elif path is not None:
            text = read_graph_text(path)
        else:
            raise GraphError([Problem("<model>", 1, 1, "give a graph or a model")])
        g, problems, warnings = self.check(text, path)
        positions = model is None
        ports = node_ports(g) if g is not None else {}
        return {"ok": not problems, "problems": [problem_json(p, positions) for p in problems],
                "warnings": [problem_json(p, positions) for p in warnings], "ports": ports}

    def render(self, path: Path, model: dict) -> dict:
        """The text :meth:`save` would write for ``model`` (nothing is written), with the
        model's problems (a graph with problems is rendered too: "save as" keeps work)."""
        original = read_graph_text(path)
        text = apply_model(original, model)
        if text != original and text_to_model(text) != plain_json(model):
            raise EditError("the edited graph does not survive the YAML round trip")
        _g, problems, _w = self.check(model_to_yaml(model), path)
        return {"name": self.name_of(path) or path.stem, "file": path.name, "yaml": text,
                "changed": text != original,
                "problems": [problem_json(p, positions=False) for p in problems]}

    def save(self, path: Path, model: dict) -> dict:
        """Write ``model`` into the graph file ``path`` (the ``saved`` reply's content).

        The model must validate; the file is rewritten by :func:`~.graph_edit.apply_model`
        (round trip: untouched parts keep comments and order), the new text is checked to load
        back to the same model and to validate, then written atomically (a hidden temporary
        file beside it, renamed over it). Raises GraphError (the model's problems), EditError,
        PermissionError (not below a ``--graphs`` folder) or OSError."""
        if not self.editable(path):
            raise PermissionError(f"{path.name} is not below a --graphs folder")
        real = path.resolve(strict=True)
        _g, problems, _w = self.check(model_to_yaml(model), path)
        if problems:
            raise GraphError(problems)
        original = read_graph_text(real)
        text = apply_model(original, model)
        name = self.name_of(path) or path.stem
        if text == original:
            return {"name": name, "file": path.name, "yaml": text, "changed": False}
        if text_to_model(text) != plain_json(model):
            raise EditError("the file written would not load back to the edited graph "
                            "(a YAML round-trip problem); nothing was written")
        _g, problems, _w = check_graph(text, str(path), path.parent, self.registry, self.paths)
        if problems:
            raise GraphError(problems)
        tmp = real.parent / f".{real.name}.{secrets.token_hex(6)}.tmp"
        try:
            with open(tmp, "x", encoding="utf-8", newline="") as fh:
                fh.write(text)
                fh.flush()
                os.fsync(fh.fileno())
            os.chmod(tmp, real.stat().st_mode & 0o777)
            os.replace(tmp, real)
        finally:
            if tmp.exists():
                tmp.unlink()
        self._cache.pop(path, None)
        return {"name": name, "file": path.name, "yaml": text, "changed": True}

    def listing(self) -> list[dict]:
        out = []
        for name, p in self.files().items():
            d: dict = {"name": name, "file": p.name}
            try:
                g = self.load(p)
                d["title"] = str(g.name)
                d["description"] = str(g.description or "")
            except Exception as exc:
                d["error"] = str(exc)[:2000]
            out.append(d)
        return out
