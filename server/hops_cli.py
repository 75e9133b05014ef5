"""``fabflow hops``: every offered graph as a function of Grasshopper's Hops component.

The top-level CLI (fabflow/cli.py) wires it::

    from fabflow.server.hops_cli import add_hops_arguments, hops_main
    p = sub.add_parser("hops", help="serve the graphs to Grasshopper's Hops component")
    add_hops_arguments(p)
    p.set_defaults(func=hops_main)

``fabflow serve --hops PORT`` can start the same listener beside the WebSocket bridge with
:func:`start_hops` (see docs/grasshopper.md).
"""

from __future__ import annotations

import argparse
import logging
import os
import signal
import sys
import threading
from pathlib import Path
from typing import Any

__all__ = ["add_hops_arguments", "hops_main", "start_hops", "config_from_args"]


def add_hops_arguments(p: argparse.ArgumentParser) -> None:
    from .cli import _size, add_executor_arguments, add_listener_arguments, add_plugin_arguments
    from .hops_http import DEFAULT_PORT

    add_listener_arguments(
        p, port=DEFAULT_PORT, port_help=f"default {DEFAULT_PORT}; 0 picks a free port (printed)",
        token_help="shared secret every request must carry (default: $FABFLOW_TOKEN): URL "
                   "path /t/<token>/..., or Hops' API Key (header RhinoComputeKey)",
        graphs_help="folder of graph files offered as functions (repeatable; default graphs/)")
    p.add_argument("--max-body", type=_size, default=256 * 2**20, metavar="BYTES",
                   help="largest request body (default 256MiB)")
    p.add_argument("--deadline", type=float, default=90.0,
                   help="seconds a solve waits for its run before answering with the last "
                        "finished result and a warning (Hops gives up after 100 s; default 90)")
    add_executor_arguments(p, cache_help="memory cache of each (graph, client) session "
                                         "(default 512MiB)")
    add_plugin_arguments(p)


def config_from_args(args: argparse.Namespace) -> Any:
    from .hops_http import HopsConfig

    token = args.token if args.token is not None else os.environ.get("FABFLOW_TOKEN") or None
    graphs = args.graphs or (["graphs"] if Path("graphs").is_dir() else [])
    return HopsConfig(host=args.host, port=args.port, token=token, graphs=graphs,
                      allow_read=list(args.allow_read), allow_remote=args.allow_remote,
                      max_body=args.max_body, deadline=args.deadline, executor=args.executor,
                      workers=args.workers, scheduler=args.scheduler,
                      session_cache_bytes=args.session_cache)


def start_hops(cfg: Any, registry: Any = None, executor: Any = None) -> Any:
    """Start a Hops listener in a background thread (for ``fabflow serve --hops PORT``; pass
    the bridge's executor to share its workers); returns the server (``.url``, ``.close()``).
    Raises ConfigError/OSError."""
    from .hops_http import HopsHTTPServer, check_config

    for w in check_config(cfg):
        print(w, file=sys.stderr)
    return HopsHTTPServer(cfg, registry=registry, executor=executor).start()


def hops_main(args: argparse.Namespace) -> int:
    from .cli import _registry
    from .hops_http import ConfigError, HopsHTTPServer, check_config

    logging.basicConfig(level=getattr(logging, str(args.log_level).upper(), logging.INFO),
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    cfg = config_from_args(args)
    try:
        for w in check_config(cfg):
            print(w, file=sys.stderr)
        registry = _registry(args.nodes_module)
        server = HopsHTTPServer(cfg, registry=registry)
    except (ConfigError, ImportError, ValueError, OSError) as exc:
        print(f"fabflow hops: {exc}", file=sys.stderr)
        return 2
    url = server.url + (f"/t/{cfg.token}" if cfg.token else "")
    names = sorted(server.service.library.files())
    print(f"fabflow hops listening on {server.url} ({len(names)} graphs from "
          f"{', '.join(cfg.graphs) or 'none'}; token {'required' if cfg.token else 'off'})",
          file=sys.stderr)
    if names:
        print(f"  in Grasshopper: drop a Hops component, set its path to {url}/{names[0]}",
              file=sys.stderr)
    print(f"  function list for Hops' preferences: {url}/", file=sys.stderr, flush=True)
    stop = threading.Event()

    def on_signal(signum: int, frame: Any) -> None:
        stop.set()

    for sig in (signal.SIGTERM, signal.SIGINT):
        try:
            signal.signal(sig, on_signal)
        except (ValueError, OSError):  # not the main thread
            pass
    server.start()
    try:
        while not stop.wait(0.5):
            pass
    except KeyboardInterrupt:
        pass
    finally:
        server.close()
    print("fabflow hops: stopped", file=sys.stderr)
    return 0
