"""Draw a graph as Mermaid or Graphviz DOT text (subgraphs as clusters)."""

from __future__ import annotations

from .graph import Graph, Lit, Ref

__all__ = ["to_mermaid", "to_dot"]


def _mid(prefix: str, name: str) -> str:
    return (prefix + name).replace("/", "__").replace("$", "in_").replace("-", "_")


def _edges(g: Graph, prefix: str = ""):
    """(src id, dst id, label) triples; inputs appear as ``$name`` nodes."""
    for n in g.nodes.values():
        for port, r in n.inputs.items():
            if isinstance(r, Ref):
                src = f"${r.input}" if r.input is not None else r.node
                label = port if r.port is None else f"{r.port} -> {port}"
                yield _mid(prefix, src), _mid(prefix, n.id), label
        if n.subgraph is not None:
            yield from _edges(n.subgraph, prefix + n.id + "/")


def to_mermaid(g: Graph) -> str:
    lines = ["flowchart LR"]

    def body(g: Graph, prefix: str, indent: str) -> None:
        for gi in g.inputs.values():
            lines.append(f'{indent}{_mid(prefix, "$" + gi.name)}(["${gi.name}: {gi.type}"])')
        for n in g.nodes.values():
            if n.subgraph is not None:
                lines.append(f'{indent}subgraph {_mid(prefix, n.id)}_sub["{n.id}: {n.type}"]')
                body(n.subgraph, prefix + n.id + "/", indent + "  ")
                lines.append(f"{indent}end")
            lits = ", ".join(f"{k}={v.value!r}" for k, v in n.inputs.items()
                             if isinstance(v, Lit))
            extra = f"<br/>{lits}" if lits else ""
            lines.append(f'{indent}{_mid(prefix, n.id)}["{n.id}<br/><i>{n.type}</i>{extra}"]')

    body(g, "", "  ")
    for s, d, label in _edges(g):
        lines.append(f"  {s} -->|{label}| {d}")
    for name, r in g.outputs.items():
        src = f"${r.input}" if r.input is not None else r.node
        lines.append(f'  out_{name}[/"{name}"/]')
        lines.append(f"  {_mid('', src)} --> out_{name}")
    return "\n".join(lines)


def to_dot(g: Graph) -> str:
    lines = [f'digraph "{g.name}" {{', "  rankdir=LR;", "  node [shape=box, fontname=Helvetica];"]

    def body(g: Graph, prefix: str, indent: str) -> None:
        for gi in g.inputs.values():
            lines.append(f'{indent}{_mid(prefix, "$" + gi.name)} '
                         f'[label="${gi.name}\\n{gi.type}", shape=ellipse];')
        for n in g.nodes.values():
            lines.append(f'{indent}{_mid(prefix, n.id)} [label="{n.id}\\n{n.type}"];')
            if n.subgraph is not None:
                lines.append(f"{indent}subgraph cluster_{_mid(prefix, n.id)} {{")
                lines.append(f'{indent}  label="{n.id}";')
                body(n.subgraph, prefix + n.id + "/", indent + "  ")
                lines.append(f"{indent}}}")

    body(g, "", "  ")
    for s, d, label in _edges(g):
        lines.append(f'  {s} -> {d} [label="{label}"];')
    for name, r in g.outputs.items():
        src = f"${r.input}" if r.input is not None else r.node
        lines.append(f'  out_{name} [label="{name}", shape=parallelogram];')
        lines.append(f"  {_mid('', src)} -> out_{name};")
    lines.append("}")
    return "\n".join(lines)
