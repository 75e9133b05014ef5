"""Where a front end may listen: the rules the WebSocket bridge and the Hops listener share.

Both run graphs for whoever connects, so both stay on loopback unless told otherwise, and say
plainly when they do not."""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

LOOPBACK = ("127.0.0.1", "::1", "localhost")


class ConfigError(ValueError):
    """An unsafe or impossible server setting (printed as one line, exit code 2)."""


def check_listen(host: str, port: int, allow_remote: bool, token: str | None,
                 graphs: Iterable[str], serves: str) -> list[str]:
    """Raise ConfigError for a non-loopback ``host`` without ``allow_remote`` or a --graphs
    entry that is not a folder; return the warnings to print. ``serves`` names the front end
    in the refusal ("the bridge runs", "the Hops endpoints run")."""
    warnings = []
    if host not in LOOPBACK:
        if not allow_remote:
            raise ConfigError(
                f"refusing to listen on {host!r}: {serves} graphs for whoever connects. Use "
                "--allow-remote (and --token) to listen beyond this machine.")
        warnings.append(
            f"WARNING: listening on {host}:{port}, reachable from other machines. "
            + ("A token is required." if token else
               "No --token is set: anyone who can reach this port can run graphs."))
    for d in graphs:
        if not Path(d).is_dir():
            raise ConfigError(f"--graphs {d!r}: not a folder")
    return warnings
