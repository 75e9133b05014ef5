"""The one place that decides which files a graph may read or include.

Every path a graph names goes through :class:`PathPolicy` before the file is opened: subgraph
types (``type: sub.yaml``, in nodes and in input defaults) when the graph is parsed, and the
params a node declares it reads (``reads=`` in :func:`fabflow.engine.node.node`: ``mesh.load``'s
``path``, ``field.texture``'s ``image``) when the graph is flattened and when the node runs.

A relative path is looked up beside the graph file that names it, then in the working directory.
A policy with ``roots=None`` allows every path (the CLI's default: the user runs their own
files); with roots (the bridge: its ``--graphs`` and ``--allow-read`` folders) only files whose
real path (symlinks resolved) lies inside one of them. Deciding needs no ``open``: only
``os.path.realpath`` and, for the lookup order, ``os.path.exists`` on allowed candidates. A
refusal names the path as it was written and the allowed folders, never whether the file
exists nor anything of its content.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

__all__ = ["PathPolicy", "PathRefused", "UNRESTRICTED"]


class PathRefused(PermissionError):
    """A path outside the allowed folders (the message reveals nothing about the file)."""


def _real(path: str | Path) -> str:
    return os.path.realpath(os.path.expanduser(str(path)))


@dataclasses.dataclass(frozen=True)
class PathPolicy:
    """Allowed root folders, or ``None`` for no restriction."""

    roots: tuple[str, ...] | None = None

    @classmethod
    def within(cls, folders: list[str] | tuple[str, ...]) -> PathPolicy:
        """Only files inside ``folders`` (resolved now)."""
        return cls(tuple(dict.fromkeys(_real(f) for f in folders)))

    @classmethod
    def for_graph_file(cls, graph_file: str | Path) -> PathPolicy:
        """The graph file's folder and the working directory."""
        return cls.within([str(Path(graph_file).parent), os.getcwd()])

    @property
    def restricted(self) -> bool:
        return self.roots is not None

    def allows(self, path: str | Path) -> bool:
        if self.roots is None:
            return True
        real = _real(path)
        for root in self.roots:
            r = _real(root)
            if real == r or real.startswith(r.rstrip(os.sep) + os.sep):
                return True
        return False

    def refusal(self, path: str | Path, what: str = "path") -> PathRefused:
        return PathRefused(
            f"{what} {str(path)!r} lies outside the folders this server allows "
            f"({', '.join(self.roots or ()) or 'none'}); send the data as an input instead")

    def check(self, path: str | Path, what: str = "path", shown: str | None = None) -> str:
        """The real path of ``path`` (absolute, or relative to the working directory); raise
        :class:`PathRefused` (naming ``shown``, by default ``path``) outside the roots."""
        if not self.allows(path):
            raise self.refusal(path if shown is None else shown, what)
        return _real(path)

    def locate(self, path: str, base_dir: str | Path | None, cwd_fallback: bool = True) -> str:
        """Where a path written in a graph file (whose folder is ``base_dir``) points.

        Absolute paths stay as they are. A relative path is taken beside the graph file when
        the file exists there, else (with ``cwd_fallback``) as written, relative to the
        working directory. Only allowed candidates are looked at, so the answer never depends
        on whether a refused file exists; when none exists the last allowed one comes back,
        when none is allowed the last candidate (and :meth:`check` refuses it).
        """
        p = Path(path).expanduser()
        cands = [path]
        if not p.is_absolute() and base_dir is not None:
            beside = str(Path(base_dir) / p)
            cands = [beside, path] if cwd_fallback else [beside]
        allowed = [c for c in cands if self.allows(c)]
        for c in allowed:
            if os.path.exists(os.path.expanduser(c)):
                return c
        return allowed[-1] if allowed else cands[-1]


UNRESTRICTED = PathPolicy()
