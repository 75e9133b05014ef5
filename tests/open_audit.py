"""One audit hook for the tests that prove a refused file is never opened.

``sys.addaudithook`` hooks cannot be removed, so one hook is installed once for the whole test
run; it only looks at the paths a test is watching (:func:`never_opened`).
"""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Iterable, Iterator

_OPENED: list[str] = []
_WATCH: set[str] = set()


def _hook(event: str, args: tuple) -> None:
    if event == "open" and _WATCH and isinstance(args[0], (str, bytes, os.PathLike)):
        p = os.fsdecode(args[0])
        if os.path.realpath(p) in _WATCH:
            _OPENED.append(p)


sys.addaudithook(_hook)


@contextlib.contextmanager
def never_opened(paths: Iterable[str | os.PathLike]) -> Iterator[None]:
    """Fail (AssertionError) if any of ``paths`` is opened inside the ``with`` block."""
    _WATCH.clear()
    _WATCH.update(os.path.realpath(p) for p in paths)
    _OPENED.clear()
    try:
        yield
    finally:
        _WATCH.clear()
    assert not _OPENED, f"opened outside the allowed folders: {_OPENED}"
