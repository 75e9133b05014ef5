"""Named byte assets that front ends serve beside results (the editor's ``/assets/<name>``).

The engine knows no geometry, so it holds only names, content types and *producers*: a node
domain registers, from its codecs module, a function that makes the bytes when they are first
asked for (``robot/ur5.json``: the UR5's link meshes, built from the installed robot
description). The bytes are made once per process and kept::

    from fabflow.engine.assets import register_asset
    register_asset("robot/ur5.json", "application/json", lambda: json.dumps(...).encode())

A name is lower-case ``[a-z0-9_./-]``, relative, without empty, ``.`` or ``..`` segments, so it
can never address a file: the HTTP side looks it up here and nowhere else.
"""

from __future__ import annotations

import re
import threading
from collections.abc import Callable

__all__ = ["register_asset", "get_asset", "asset_names", "valid_asset_name", "AssetError"]

_NAME = re.compile(r"^[a-z0-9_.\-]+(?:/[a-z0-9_.\-]+)*$")
MAX_NAME = 200


class AssetError(LookupError):
    """No such asset, or its producer failed (the message says which)."""


_producers: dict[str, tuple[str, Callable[[], bytes]]] = {}
_made: dict[str, bytes] = {}
_lock = threading.Lock()


def valid_asset_name(name: object) -> bool:
    if not isinstance(name, str) or not 0 < len(name) <= MAX_NAME or not _NAME.match(name):
        return False
    return all(part not in (".", "..") for part in name.split("/"))


def register_asset(name: str, content_type: str, producer: Callable[[], bytes]) -> None:
    """Register ``producer`` (called at most once, on first use) under ``name``. Registering a
    name again replaces it (its bytes are made anew)."""
    if not valid_asset_name(name):
        raise ValueError(f"asset name {name!r}: use lower-case letters, digits and _ . - / "
                         "(relative, no '..' segments)")
    if not isinstance(content_type, str) or not content_type or "\n" in content_type \
            or "\r" in content_type:
        raise ValueError(f"asset {name!r}: content type {content_type!r} is not a header value")
    if not callable(producer):
        raise TypeError(f"asset {name!r}: the producer must be callable")
    with _lock:
        _producers[name] = (content_type, producer)
        _made.pop(name, None)


def asset_names() -> list[str]:
    with _lock:
        return sorted(_producers)


def get_asset(name: str) -> tuple[bytes, str]:
    """``(bytes, content type)`` of a registered asset. Raises :class:`AssetError`."""
    with _lock:
        entry = _producers.get(name) if valid_asset_name(name) else None
        if entry is None:
            raise AssetError(f"no asset {name!r}")
        content_type, producer = entry
        data = _made.get(name)
    if data is None:
        try:
            data = producer()
        except Exception as exc:  # noqa: BLE001 - reported to whoever asked
            raise AssetError(f"asset {name!r} could not be made: {type(exc).__name__}: "
                             f"{exc}") from exc
        if isinstance(data, str):
            data = data.encode("utf-8")
        if not isinstance(data, (bytes, bytearray, memoryview)):
            raise AssetError(f"asset {name!r}: its producer returned "
                             f"{type(data).__name__}, not bytes")
        data = bytes(data)
        with _lock:
            if _producers.get(name) is entry:
                _made[name] = data
    return data, content_type
