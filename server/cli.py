"""``fabflow serve`` and ``fabflow send``.

The top-level CLI (fabflow/cli.py) wires them::

    from fabflow.server.cli import add_serve_arguments, add_send_arguments, serve_main, send_main
    p = sub.add_parser("serve", help="start the WebSocket bridge"); add_serve_arguments(p)
    p.set_defaults(func=serve_main)
    p = sub.add_parser("send", help="run a graph on a bridge server"); add_send_arguments(p)
    p.set_defaults(func=send_main)

Both functions take the parsed ``argparse.Namespace`` and return an exit code. This module also
runs on its own: ``python -m fabflow.server.cli serve --graphs graphs``.
"""

from __future__ import annotations

import argparse
import asyncio
import importlib
import json
import logging
import os
import signal
import sys
import time
from pathlib import Path
from typing import Any

__all__ = ["add_serve_arguments", "add_send_arguments", "serve_main", "send_main", "main"]

DEFAULT_PORT = 8765


def _size(text: str) -> int:
    s = text.strip().lower()
    mult = 1
    for suf, m in (("kib", 2**10), ("mib", 2**20), ("gib", 2**30), ("kb", 10**3),
                   ("mb", 10**6), ("gb", 10**9), ("k", 2**10), ("m", 2**20), ("g", 2**30)):
        if s.endswith(suf):
            s, mult = s[: -len(suf)], m
            break
    try:
        return int(float(s) * mult)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a size: {text!r} (e.g. 256MiB)") from None


def add_listener_arguments(p: argparse.ArgumentParser, *, port: int, port_help: str,
                           token_help: str, graphs_help: str) -> None:
    """The flags every fabflow listener shares (the bridge, ``fabflow hops``): where it
    listens, its token, the folders it offers and reads (the rule is in listen.py)."""
    p.add_argument("--host", default="127.0.0.1",
                   help="interface to listen on (default 127.0.0.1; others need --allow-remote)")
    p.add_argument("--port", type=int, default=port, help=port_help)
    p.add_argument("--allow-remote", action="store_true",
                   help="allow listening on a non-loopback interface (prints a warning)")
    p.add_argument("--token", default=None, help=token_help)
    p.add_argument("--graphs", action="append", default=None, metavar="DIR", help=graphs_help)
    p.add_argument("--allow-read", action="append", default=[], metavar="DIR",
                   help="extra folder nodes may read files from (the graphs folders always are)")


def add_executor_arguments(p: argparse.ArgumentParser, *, cache_help: str) -> None:
    """Where a listener's node functions run, and its sessions' memory cache."""
    p.add_argument("--executor", choices=("serial", "process", "dask"), default="process",
                   help="where node functions run (default process: cancellable workers)")
    p.add_argument("--workers", type=int, default=None, help="executor workers (default: cores)")
    p.add_argument("--scheduler", default=None, help="Dask scheduler address (--executor dask)")
    p.add_argument("--session-cache", type=_size, default=512 * 2**20, metavar="BYTES",
                   help=cache_help)


def add_plugin_arguments(p: argparse.ArgumentParser) -> None:
    """Extra node modules and the log level."""
    p.add_argument("--nodes-module", "--plugin", dest="nodes_module", action="append",
                   default=[], metavar="MODULE",
                   help="also register the nodes of this importable module (repeatable)")
    p.add_argument("--log-level", default="INFO")


def add_serve_arguments(p: argparse.ArgumentParser) -> None:
    add_listener_arguments(
        p, port=DEFAULT_PORT, port_help=f"default {DEFAULT_PORT}",
        token_help="shared secret every client must send in its hello (default: "
                   "$FABFLOW_TOKEN)",
        graphs_help="folder of graph files the server offers (repeatable; default graphs/)")
    p.add_argument("--allow-inline", action="store_true",
                   help="accept inline YAML graphs from clients (safe YAML; files still "
                        "restricted to the allowed folders)")
    p.add_argument("--allow-edit", action="store_true",
                   help="let the browser editor save graphs below the --graphs folders and run "
                        "edited graphs (protocol 1.1 save_graph, run with model)")
    p.add_argument("--max-message-size", type=_size, default=256 * 2**20, metavar="BYTES",
                   help="largest incoming message (default 256MiB)")
    add_executor_arguments(p, cache_help="memory cache of each session (default 512MiB)")
    p.add_argument("--max-runs", type=int, default=4,
                   help="runs executing at once over all clients (default 4)")
    p.add_argument("--grace", type=float, default=30.0,
                   help="seconds a disconnected session keeps running and buffering events "
                        "for its client to reconnect (default 30)")
    p.add_argument("--hops", type=int, default=None, metavar="PORT",
                   help="also serve the graphs to Grasshopper's Hops component over HTTP on this "
                        "port (the same host, token and folders; docs/grasshopper.md)")
    add_plugin_arguments(p)


def add_send_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("graph", help="graph name on the server, or a local .yaml path (its file "
                                 "stem names the server's graph; --inline sends the file)")
    p.add_argument("--url", default=None,
                   help=f"server URL (default ws://127.0.0.1:{DEFAULT_PORT}, or $FABFLOW_URL)")
    p.add_argument("--token", default=None, help="default: $FABFLOW_TOKEN")
    p.add_argument("--input", "-i", action="append", default=[], metavar="NAME=PATH",
                   help="graph input from a file, read through the input's declared type")
    p.add_argument("--set", "-s", action="append", default=[], metavar="NODE.PARAM=VALUE",
                   help="param override (VALUE is YAML: 0.004, true, [1, 2])")
    p.add_argument("--out", "-o", default=None, metavar="DIR",
                   help="write every output (through its file codec) and run.json here")
    p.add_argument("--inline", action="store_true",
                   help="send the local graph file as inline YAML (server needs --allow-inline)")
    p.add_argument("--run-id", default=None)
    p.add_argument("--json-arrays", action="store_true",
                   help="send arrays as JSON number lists (slow; for comparison only)")
    p.add_argument("--quiet", "-q", action="store_true", help="no progress on stderr")
    p.add_argument("--timeout", type=float, default=None, help="give up after this many seconds")


def _registry(modules: list[str]) -> Any:
    from fabflow.engine.registry import Registry, default_registry

    base = default_registry()
    if not modules:
        return base
    reg = Registry()
    reg.specs.update(base.specs)
    reg.load_errors.update(base.load_errors)
    for m in modules:
        reg.add_module(importlib.import_module(m))
    return reg


def serve_main(args: argparse.Namespace) -> int:
    from .app import BridgeServer, ConfigError, ServerConfig, check_config

    logging.basicConfig(level=getattr(logging, str(args.log_level).upper(), logging.INFO),
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    token = args.token if args.token is not None else os.environ.get("FABFLOW_TOKEN") or None
    graphs = args.graphs or (["graphs"] if Path("graphs").is_dir() else [])
    cfg = ServerConfig(host=args.host, port=args.port, token=token, graphs=graphs,
                       allow_read=list(args.allow_read), allow_inline=args.allow_inline,
                       allow_edit=args.allow_edit,
                       allow_remote=args.allow_remote, max_message_size=args.max_message_size,
                       executor=args.executor, workers=args.workers, scheduler=args.scheduler,
                       max_concurrent_runs=args.max_runs, session_cache_bytes=args.session_cache,
                       grace=args.grace)
    try:
        for w in check_config(cfg):
            print(w, file=sys.stderr)
        registry = _registry(args.nodes_module)
    except (ConfigError, ImportError, ValueError) as exc:
        print(f"fabflow serve: {exc}", file=sys.stderr)
        return 2

    async def main() -> None:
        server = BridgeServer(cfg, registry=registry)
        await server.start()
        print(f"fabflow bridge listening on {server.url} (graphs: "
              f"{', '.join(graphs) or 'none'}; token {'required' if token else 'off'}; "
              f"inline YAML {'allowed' if cfg.allow_inline else 'off'}; editing "
              f"{'allowed' if cfg.allow_edit else 'off'})", file=sys.stderr, flush=True)
        print(f"editor: {server.http_url}", file=sys.stderr, flush=True)
        hops = None
        if args.hops is not None:
            from .hops_cli import start_hops
            from .hops_http import HopsConfig

            hops = start_hops(HopsConfig(host=args.host, port=args.hops, token=token,
                                         graphs=graphs, allow_read=list(args.allow_read),
                                         allow_remote=args.allow_remote,
                                         session_cache_bytes=args.session_cache),
                              registry, executor=server.executor)
            print(f"Hops endpoints: {hops.url}/", file=sys.stderr, flush=True)
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGTERM, signal.SIGINT):
            try:
                loop.add_signal_handler(sig, stop.set)
            except (NotImplementedError, RuntimeError):  # e.g. Windows, or not main thread
                pass
        try:
            await stop.wait()
        finally:
            if hops is not None:
                await asyncio.to_thread(hops.close)
            # cancels every run (process workers are ended), closes every connection (1001)
            await server.close()
        print("fabflow serve: stopped", file=sys.stderr)

    try:
        asyncio.run(main())
    except KeyboardInterrupt:
        print("fabflow serve: stopped", file=sys.stderr)
    except OSError as exc:
        print(f"fabflow serve: {exc}", file=sys.stderr)
        return 1
    return 0


def _parse_set(items: list[str]) -> dict:
    import yaml

    out = {}
    for it in items:
        key, sep, val = it.partition("=")
        if not sep or not key:
            raise ValueError(f"--set {it!r}: expected NODE.PARAM=VALUE")
        out[key.strip()] = yaml.safe_load(val)
    return out


def _parse_inputs(items: list[str]) -> dict[str, Path]:
    out = {}
    for it in items:
        name, sep, path = it.partition("=")
        if not sep or not name or not path:
            raise ValueError(f"--input {it!r}: expected NAME=PATH")
        out[name.strip()] = Path(path)
    return out


class _Progress:
    def __init__(self, quiet: bool) -> None:
        self.quiet = quiet
        self.t0 = time.perf_counter()

    def __call__(self, m: dict) -> None:
        if self.quiet:
            return
        t = m.get("type")
        dt = time.perf_counter() - self.t0
        if t == "node_progress":
            msg = f" {m['message']}" if m.get("message") else ""
            print(f"\r[{dt:7.2f}s] {m['node']}: {100 * m['fraction']:5.1f}%{msg}"[:120],
                  end="", file=sys.stderr, flush=True)
        elif t == "node_finished":
            how = "cached" if m.get("cached") else f"{m.get('seconds') or 0:.2f}s"
            print(f"\r[{dt:7.2f}s] {m['node']}: done ({how})".ljust(60), file=sys.stderr)
        elif t == "node_failed":
            print(f"\r[{dt:7.2f}s] {m['node']}: FAILED: {m['error']}", file=sys.stderr)
        elif t == "node_skipped":
            print(f"\r[{dt:7.2f}s] {m['node']}: skipped", file=sys.stderr)
        elif t == "warning":
            print(f"\r[{dt:7.2f}s] warning ({m.get('node') or 'run'}): {m['message']}",
                  file=sys.stderr)
        elif t == "cancelled":
            print(f"\r[{dt:7.2f}s] cancelled: {m.get('reason')}", file=sys.stderr)


async def send_async(args: argparse.Namespace) -> int:
    """``fabflow send``: read inputs, run on the server, write outputs. Returns an exit code."""
    from fabflow.engine.types import read_value, write_value

    from .client import AsyncClient, BridgeError

    url = args.url or os.environ.get("FABFLOW_URL") or f"ws://127.0.0.1:{DEFAULT_PORT}"
    token = args.token if args.token is not None else os.environ.get("FABFLOW_TOKEN") or None
    try:
        overrides = _parse_set(args.set)
        input_files = _parse_inputs(args.input)
    except Exception as exc:  # noqa: BLE001
        print(f"fabflow send: {exc}", file=sys.stderr)
        return 2
    graph_arg = args.graph
    local = Path(graph_arg)
    yaml_text = None
    name = graph_arg
    if args.inline:
        if not local.is_file():
            print(f"fabflow send: --inline needs a local graph file, {graph_arg!r} is not one",
                  file=sys.stderr)
            return 2
        yaml_text = local.read_text()
    elif graph_arg.endswith((".yaml", ".yml")):
        name = local.stem
    try:
        client = await AsyncClient.connect(url, token, client_name="fabflow-send")
    except (TimeoutError, OSError, BridgeError) as exc:
        print(f"fabflow send: cannot connect to {url}: {exc}", file=sys.stderr)
        return 1
    progress = _Progress(args.quiet)
    try:
        inputs: dict[str, Any] = {}
        if input_files:
            if yaml_text is not None:
                from fabflow.engine.graph import parse_graph

                desc = parse_graph(yaml_text, source=str(local), base_dir=local.parent).describe()
            else:
                desc = await client.describe_graph(name)
            types = {i["name"]: i.get("type", "Any") for i in desc["inputs"]}
            from fabflow.engine.registry import default_registry

            default_registry()  # node modules register their port types (Mesh, ...)
            for iname, path in input_files.items():
                if iname not in types:
                    print(f"fabflow send: graph {name!r} has no input {iname!r} (inputs: "
                          f"{', '.join(types) or 'none'})", file=sys.stderr)
                    return 2
                try:
                    inputs[iname] = read_value(path, types[iname])
                except Exception as exc:  # noqa: BLE001
                    print(f"fabflow send: --input {iname}={path}: {type(exc).__name__}: {exc}",
                          file=sys.stderr)
                    return 2
        handle = await client.run(name if yaml_text is None else None, yaml=yaml_text,
                                  inputs=inputs, overrides=overrides, run_id=args.run_id,
                                  array_encoding="json" if args.json_arrays else "binary",
                                  on_event=progress)
        try:
            res = await handle.result(args.timeout)
        except (asyncio.CancelledError, KeyboardInterrupt):
            await handle.cancel()
            raise
        except TimeoutError:
            await handle.cancel()
            print(f"fabflow send: timed out after {args.timeout}s (run cancelled)",
                  file=sys.stderr)
            return 1
    except BridgeError as exc:
        problems = (exc.details or {}).get("problems", [])
        if problems:
            print(f"fabflow send: {exc.code}: {len(problems)} problem"
                  f"{'s' if len(problems) > 1 else ''}", file=sys.stderr)
            for p in problems:
                print(f"  {p.get('file')}:{p.get('line')}:{p.get('col')}: {p.get('message')}",
                      file=sys.stderr)
        else:
            print(f"fabflow send: {exc}", file=sys.stderr)
        return 1
    finally:
        await client.close()
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        written = []
        for oname, value in res.outputs.items():
            try:
                written += [str(p) for p in write_value(value, out, oname)]
            except Exception as exc:  # noqa: BLE001
                print(f"fabflow send: cannot write output {oname!r}: {exc}", file=sys.stderr)
        (out / "run.json").write_text(json.dumps({
            "run_id": res.run_id, "graph": name, "ok": res.ok, "cancelled": res.cancelled,
            "seconds": res.seconds, "error": res.error, "missing": res.missing,
            "counts": res.counts, "nodes": res.nodes}, indent=2))
        if not args.quiet:
            for w in written:
                print(f"wrote {w}", file=sys.stderr)
    elif not args.quiet:
        for oname, value in res.outputs.items():
            print(f"{oname}: {_summary(value)}")
    status = "ok" if res.ok else ("cancelled" if res.cancelled else "FAILED")
    if not args.quiet:
        c = res.counts
        print(f"run {res.run_id}: {status} in {res.seconds:.2f}s ("
              + ", ".join(f"{v} {k}" for k, v in sorted(c.items())) + ")", file=sys.stderr)
    if res.error:
        print(f"fabflow send: {res.error}", file=sys.stderr)
    return 0 if res.ok else 1


def _summary(v: Any) -> str:
    import numpy as np

    if isinstance(v, np.ndarray):
        return f"array {v.dtype} {list(v.shape)}"
    if isinstance(v, (int, float, str, bool)) or v is None:
        return repr(v)
    return type(v).__name__


def send_main(args: argparse.Namespace) -> int:
    try:
        return asyncio.run(send_async(args))
    except KeyboardInterrupt:
        print("fabflow send: interrupted", file=sys.stderr)
        return 130


def main(argv: list[str] | None = None) -> int:
    """Stand-alone entry: ``python -m fabflow.server.cli serve|send ...``."""
    ap = argparse.ArgumentParser(prog="fabflow-bridge")
    sub = ap.add_subparsers(dest="cmd", required=True)
    add_serve_arguments(sub.add_parser("serve", help="start the WebSocket bridge"))
    add_send_arguments(sub.add_parser("send", help="run a graph on a bridge server"))
    a = ap.parse_args(argv)
    return serve_main(a) if a.cmd == "serve" else send_main(a)


if __name__ == "__main__":
    sys.exit(main())
