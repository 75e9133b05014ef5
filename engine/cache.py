"""Result caches: an in-memory LRU bounded in bytes, and an optional on-disk cache.

Entries are keyed by a task's content key (node type, version, params, fingerprints of the
values flowing in). A second small index maps a task's structural key (the same, with the
inputs' structural keys in place of their fingerprints: a Merkle chain over the graph) to its
content key, so that unchanged graphs are recognised without hashing large inputs, and so that
``fabflow run --explain`` can say what would recompute without running anything.
"""

from __future__ import annotations

import json
import os
import pickle
import tempfile
import threading
from collections import OrderedDict
from pathlib import Path
from typing import Any

from .types import freeze, nbytes_of

__all__ = ["MemoryCache", "DiskCache", "Cache"]


class MemoryCache:
    """LRU cache of task outputs bounded by their total size in bytes."""

    def __init__(self, max_bytes: int = 1 << 30) -> None:
        self.max_bytes = int(max_bytes)
        self._data: OrderedDict[str, tuple[Any, int]] = OrderedDict()
        self.bytes = 0
        self.evictions = 0
        self._lock = threading.Lock()

    def __contains__(self, key: str) -> bool:
        return key in self._data

    def __len__(self) -> int:
        return len(self._data)

    def keys(self) -> list[str]:
        """Keys from least to most recently used."""
        return list(self._data)

    def get(self, key: str) -> Any | None:
        with self._lock:
            item = self._data.get(key)
            if item is None:
                return None
            self._data.move_to_end(key)
            return item[0]

    def put(self, key: str, value: Any, size: int | None = None) -> bool:
        """Store ``value``; evict least recently used entries to stay within the budget.

        A value larger than the whole budget is not stored (returns False).
        """
        size = nbytes_of(value) if size is None else int(size)
        with self._lock:
            if key in self._data:
                self.bytes -= self._data.pop(key)[1]
            if size > self.max_bytes:
                return False
            while self._data and self.bytes + size > self.max_bytes:
                _, (_, s) = self._data.popitem(last=False)
                self.bytes -= s
                self.evictions += 1
            self._data[key] = (value, size)
            self.bytes += size
            return True

    def clear(self) -> None:
        with self._lock:
            self._data.clear()
            self.bytes = 0


class DiskCache:
    """Pickled task outputs under a folder (``<dir>/<key[:2]>/<key>.pkl``), written atomically."""

    def __init__(self, directory: str | Path) -> None:
        self.dir = Path(directory)
        self.dir.mkdir(parents=True, exist_ok=True)

    def _path(self, key: str, kind: str = "v") -> Path:
        return self.dir / kind / key[:2] / f"{key}.{'pkl' if kind == 'v' else 'json'}"

    def _write(self, path: Path, data: bytes) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".tmp-")
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.replace(tmp, path)

    def get(self, key: str) -> Any | None:
        p = self._path(key)
        if not p.is_file():
            return None
        try:
            return pickle.loads(p.read_bytes())
        except Exception:  # a truncated or stale file is a miss, never a crash
            return None

    def put(self, key: str, value: Any) -> None:
        try:
            data = pickle.dumps(value, protocol=pickle.HIGHEST_PROTOCOL)
        except Exception:
            return
        self._write(self._path(key), data)

    def get_meta(self, key: str) -> dict | None:
        p = self._path(key, "m")
        try:
            return json.loads(p.read_text()) if p.is_file() else None
        except (OSError, ValueError):
            return None

    def put_meta(self, key: str, meta: dict) -> None:
        self._write(self._path(key, "m"), json.dumps(meta).encode())


class Cache:
    """Memory cache in front of an optional disk cache, plus the structural-key index."""

    def __init__(self, max_bytes: int = 1 << 30, directory: str | Path | None = None) -> None:
        self.memory = MemoryCache(max_bytes)
        self.disk = DiskCache(directory) if directory else None
        self._meta: dict[str, dict] = {}
        self._records: dict[str, dict] = {}

    def get(self, key: str) -> Any | None:
        v = self.memory.get(key)
        if v is None and self.disk is not None:
            v = self.disk.get(key)
            if v is not None:
                freeze(v)
                self.memory.put(key, v)
        return v

    def has(self, key: str) -> bool:
        if key in self.memory:
            return True
        return self.disk is not None and self.disk._path(key).is_file()

    def put(self, key: str, value: Any) -> None:
        self.memory.put(key, value)
        if self.disk is not None:
            self.disk.put(key, value)

    # structural key -> {"content": content key, "fps": {port: fingerprint}}
    def get_meta(self, skey: str) -> dict | None:
        m = self._meta.get(skey)
        if m is None and self.disk is not None:
            m = self.disk.get_meta(skey)
            if m is not None:
                self._meta[skey] = m
        return m

    def put_meta(self, skey: str, meta: dict) -> None:
        self._meta[skey] = meta
        if self.disk is not None:
            self.disk.put_meta(skey, meta)

    # per graph node: what it last ran with (for --explain's reasons)
    def get_record(self, rkey: str) -> dict | None:
        r = self._records.get(rkey)
        if r is None and self.disk is not None:
            r = self.disk.get_meta("rec-" + rkey)
        return r

    def put_record(self, rkey: str, record: dict) -> None:
        self._records[rkey] = record
        if self.disk is not None:
            self.disk.put_meta("rec-" + rkey, record)
