"""The graph files a server offers (blocking file access: the machine offloads it)."""

from __future__ import annotations

from pathlib import Path

from fabflow.engine.graph import Graph, load_graph
from fabflow.engine.paths import PathPolicy
from fabflow.engine.registry import Registry

__all__ = ["GraphLibrary"]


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
