"""The ``fabflow`` command line: run, validate, nodes, graph, serve, send, hops.

Errors are one clear line per problem and a non-zero exit code, never a bare traceback:
2 for an invalid graph or command line, 1 when a node failed, 130 when interrupted.
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
import time
from pathlib import Path
from typing import Any

import yaml

from fabflow.engine.graph import Graph, GraphError, load_graph
from fabflow.engine.registry import default_registry
from fabflow.engine.run import CancelToken, Engine, Event, RunResult
from fabflow.engine.types import TYPE_REGISTRY, Report, read_value, write_value


def _fail(msg: str, code: int = 2) -> int:
    print(f"fabflow: error: {msg}", file=sys.stderr)
    return code


def _pairs(items: list[str], what: str) -> dict[str, str]:
    out = {}
    for it in items or []:
        key, sep, value = it.partition("=")
        if not sep or not key:
            raise ValueError(f"{what} {it!r} must look like NAME=VALUE")
        out[key.strip()] = value
    return out


def _plugins(modules: list[str] | None) -> None:
    """Load extra node modules (``--plugin pkg.mod``) into the default registry."""
    reg = default_registry()
    for m in modules or []:
        reg.add_module(m)


def _load(path: str) -> Graph | None:
    default_registry()
    try:
        g = load_graph(path)
    except GraphError as exc:
        for p in exc.problems:
            print(str(p), file=sys.stderr)
        n = len(exc.problems)
        print(f"fabflow: {path}: {n} problem{'s' * (n != 1)}", file=sys.stderr)
        return None
    for w in g.warnings:
        print(str(w), file=sys.stderr)
    return g


def _read_inputs(g: Graph, pairs: dict[str, str]) -> dict[str, Any]:
    inputs = {}
    for name, path in pairs.items():
        if name not in g.inputs:
            raise ValueError(f"--input {name}: the graph has no input {name!r} "
                             f"(it has: {', '.join(g.inputs) or 'none'})")
        if not Path(path).is_file():
            raise ValueError(f"--input {name}: file {path!r} not found")
        tname = g.inputs[name].type
        try:
            inputs[name] = read_value(
                Path(path), tname if tname in TYPE_REGISTRY else None,
                warn=lambda m, name=name: print(f"fabflow: warning: --input {name}: {m}",
                                                file=sys.stderr))
        except Exception as exc:
            raise ValueError(f"--input {name}: cannot read {path!r} as {tname}: {exc}") from None
    return inputs


class _Progress:
    """A tqdm bar over the graph's nodes, with the running node's own progress."""

    def __init__(self, total: int, enabled: bool) -> None:
        self.bar = None
        if enabled:
            from tqdm import tqdm

            self.bar = tqdm(total=total, unit="node", file=sys.stderr, leave=True,
                            dynamic_ncols=True)
        self.lock = threading.Lock()
        self.failures: list[str] = []
        self.warnings: list[str] = []

    def __call__(self, ev: Event) -> None:
        with self.lock:
            if ev.kind in ("node_finished", "node_failed", "node_skipped") and self.bar:
                self.bar.update(1)
            if ev.kind == "node_started" and self.bar:
                self.bar.set_postfix_str(ev.node or "", refresh=False)
            elif ev.kind == "node_progress" and self.bar:
                msg = ev.data.get("message") or ""
                self.bar.set_postfix_str(f"{ev.node} {100 * ev.data['fraction']:.0f}% {msg}")
            elif ev.kind == "node_failed" and not ev.data.get("cancelled"):
                self.failures.append(f"node {ev.node!r} failed: {ev.data.get('error')}")
            elif ev.kind == "warning":
                self.warnings.append(f"node {ev.node!r}: warning: {ev.data.get('message')}")

    def close(self) -> None:
        if self.bar:
            self.bar.close()


def _print_report(name: str, rep: Report, verbose: bool = False) -> None:
    """A report's table when it has one (its figures and checks otherwise).

    ``verbose`` adds every check with its details (``ok name key=value ...``) below the table.
    Without it, a failed check the table has no row for is still named.
    """
    print(f"\n{name}: {rep.title or 'report'}  [{'PASS' if rep.passed else 'FAIL'}]")
    table = [list(r.values()) if isinstance(r, dict) else list(r) for r in rep.table]
    if table and isinstance(rep.table[0], dict):  # records: their keys make the header
        table.insert(0, list(rep.table[0]))
    if table:
        rows = [[str(x) for x in r] for r in table]
        widths = [max(len(r[i]) for r in rows if i < len(r)) for i in range(len(rows[0]))]
        for r in rows:
            print("  " + "  ".join(x.ljust(w) for x, w in zip(r, widths, strict=False)))
    else:
        for k, v in rep.figures.items():
            print(f"  {k:<32} {v}")
    in_table = {str(r[0]).strip() for r in table if r}
    for k, c in rep.checks.items():
        passed = c.get("passed", True)
        if rep.table and not verbose and (passed or k in in_table):
            continue
        detail = ", ".join(f"{a}={b}" for a, b in c.items() if a != "passed" and
                           not isinstance(b, (list, dict)))
        print(f"  {'ok  ' if passed else 'FAIL'} {k:<28} {detail}")


def cmd_run(a: argparse.Namespace) -> int:
    _plugins(a.plugin)
    g = _load(a.graph)
    if g is None:
        return 2
    try:
        overrides = {k: yaml.safe_load(v) for k, v in _pairs(a.set, "--set").items()}
        inputs = _read_inputs(g, _pairs(a.input, "--input"))
    except ValueError as exc:
        return _fail(str(exc))
    engine = Engine(cache_dir=a.cache)
    if a.explain:
        try:
            rows = engine.explain(g, inputs, overrides, a.output or None)
        except GraphError as exc:
            for p in exc.problems:
                print(str(p), file=sys.stderr)
            return 2
        for r in rows:
            print(f"{r['action']:<10} {r['node']:<28} {r['type']:<22} {'; '.join(r['reasons'])}")
        n = sum(r["action"] == "recompute" for r in rows)
        print(f"{n} of {len(rows)} nodes would recompute")
        return 0
    from fabflow.engine.graph import flatten

    try:
        flat, outs = flatten(g, inputs, overrides)
        flat, _ = Engine._prune(g, flat, outs, a.output or None)
    except GraphError as exc:
        for p in exc.problems:
            print(str(p), file=sys.stderr)
        return 2
    progress = _Progress(len(flat), not a.no_progress and sys.stderr.isatty() or a.progress)
    token = CancelToken()
    t0 = time.time()
    try:
        res = engine.run(g, inputs, overrides, executor=a.executor, on_event=progress,
                         cancel=token, workers=a.workers, scheduler=a.scheduler,
                         outputs=a.output or None)
    except GraphError as exc:
        progress.close()
        for p in exc.problems:
            print(str(p), file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        token.cancel()
        progress.close()
        return _fail("interrupted", 130)
    finally:
        progress.close()
    for w in progress.warnings:
        print(w, file=sys.stderr)
    for f in progress.failures:
        print(f, file=sys.stderr)
    if a.out:
        _write_outputs(g, res, Path(a.out))
    for name, v in res.outputs.items():
        if isinstance(v, Report):
            _print_report(name, v, a.verbose)
        elif isinstance(v, list) and v and all(isinstance(x, Report) for x in v):
            for i, rep in enumerate(v):  # a mapped node: one report per item (unit, patch)
                _print_report(f"{name}[{i}]", rep, a.verbose)
    state = "cancelled" if res.cancelled else ("ok" if res.ok else "failed")
    print(f"{g.name}: {state} in {time.time() - t0:.2f} s: {res.count('computed')} computed, "
          f"{res.count('cached')} cached, {res.count('failed')} failed, "
          f"{res.count('skipped')} skipped" + (f"; results in {a.out}" if a.out else ""),
          file=sys.stderr)
    if res.cancelled:
        return 130
    return 0 if res.ok else 1


def _write_outputs(g: Graph, res: RunResult, out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    files: dict[str, list[str]] = {}
    errors: dict[str, str] = {}
    for name, v in res.outputs.items():
        try:
            files[name] = [str(p.relative_to(out)) for p in write_value(v, out, name)]
        except Exception as exc:  # one unwritable output must not lose the others
            errors[name] = f"{type(exc).__name__}: {exc}"
            print(f"fabflow: could not write output {name!r}: {exc}", file=sys.stderr)
    doc = {"graph": g.name, "source": g.source, **res.to_json(), "files": files,
           "write_errors": errors}
    (out / "run.json").write_text(json.dumps(doc, indent=2))


def cmd_validate(a: argparse.Namespace) -> int:
    _plugins(a.plugin)
    code = 0
    for path in a.graphs:
        g = _load(path)
        if g is None:
            code = 2
        else:
            print(f"{path}: ok ({len(g.nodes)} nodes, {len(g.inputs)} inputs, "
                  f"{len(g.outputs)} outputs)")
    return code


def cmd_nodes(a: argparse.Namespace) -> int:
    _plugins(a.plugin)
    reg = default_registry()
    if a.json:
        print(json.dumps({"nodes": reg.catalogue(), "load_errors": reg.load_errors}, indent=2))
        return 0
    for name in reg.names():
        spec = reg.specs[name]
        first = (spec.doc.splitlines() or [""])[0]
        print(f"{name:<26} v{spec.version}  {first}")
    for ep, err in reg.load_errors.items():
        print(f"fabflow: warning: node module {ep!r} failed to load: {err}", file=sys.stderr)
    return 0


def cmd_graph(a: argparse.Namespace) -> int:
    g = _load(a.graph)
    if g is None:
        return 2
    from fabflow.engine.draw import to_dot, to_mermaid

    print(to_mermaid(g) if a.format == "mermaid" else to_dot(g))
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="fabflow", description="Fabrication-aware dataflow graphs.")
    sub = p.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run", help="run a graph")
    r.add_argument("graph")
    r.add_argument("--set", action="append", default=[], metavar="NODE.PARAM=VALUE",
                   help="override a param (VALUE is YAML); NAME=VALUE sets a graph input")
    r.add_argument("--input", action="append", default=[], metavar="NAME=PATH",
                   help="a graph input from a file, read by the input's type")
    r.add_argument("--out", help="write each output as <name>.<ext> and run.json here")
    r.add_argument("--executor", choices=["serial", "process", "dask"], default="process")
    r.add_argument("--workers", type=int, default=None)
    r.add_argument("--scheduler", help="Dask scheduler address (default: a LocalCluster)")
    r.add_argument("--cache", help="on-disk cache folder (kept between runs)")
    r.add_argument("--output", action="append", default=[], metavar="NAME",
                   help="compute only this graph output and what it needs (repeatable)")
    r.add_argument("--explain", action="store_true",
                   help="dry run: list what would recompute and why")
    r.add_argument("--no-progress", action="store_true")
    r.add_argument("--progress", action="store_true", help="show the bar even without a tty")
    r.add_argument("-v", "--verbose", action="store_true",
                   help="print every check of a report with its details, not only its table")
    r.set_defaults(func=cmd_run)
    plugin_help = "also load the nodes of this Python module (repeatable)"
    r.add_argument("--plugin", action="append", default=[], help=plugin_help)
    v = sub.add_parser("validate", help="check graphs without running them")
    v.add_argument("graphs", nargs="+")
    v.add_argument("--plugin", action="append", default=[], help=plugin_help)
    v.set_defaults(func=cmd_validate)
    n = sub.add_parser("nodes", help="list node types")
    n.add_argument("--json", action="store_true", help="the full catalogue as JSON")
    n.add_argument("--plugin", action="append", default=[], help=plugin_help)
    n.set_defaults(func=cmd_nodes)
    gr = sub.add_parser("graph", help="draw a graph")
    gr.add_argument("graph")
    gr.add_argument("--format", choices=["mermaid", "dot"], default="mermaid")
    gr.set_defaults(func=cmd_graph)
    from fabflow.server import cli as server_cli

    s = sub.add_parser("serve", help="start the WebSocket bridge")
    server_cli.add_serve_arguments(s)
    s.set_defaults(func=server_cli.serve_main)
    c = sub.add_parser("send", help="run a graph on a fabflow server")
    server_cli.add_send_arguments(c)
    c.set_defaults(func=server_cli.send_main)
    from fabflow.server import hops_cli

    h = sub.add_parser("hops", help="serve the graphs to Grasshopper's Hops component (HTTP)")
    hops_cli.add_hops_arguments(h)
    h.set_defaults(func=hops_cli.hops_main)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        return _fail("interrupted", 130)
    except BrokenPipeError:
        return 0


if __name__ == "__main__":
    sys.exit(main())
