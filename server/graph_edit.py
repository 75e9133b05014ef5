"""The editor's graph model: YAML text <-> plain JSON, and saving edits back into the file.

The editor works on a graph as plain JSON, the YAML file parsed as it is written (``model``:
``{fabflow, name, description, inputs, nodes: {id: {type, in, params, map?}}, outputs, ui}``).
Three pure functions, no I/O:

* :func:`text_to_model` -- a graph file's text as that JSON;
* :func:`model_to_yaml` -- a model as YAML text for the engine's parser (validation, runs);
* :func:`apply_model` -- a model written back *into the original text* with ruamel.yaml's
  round trip, changing only what differs, so comments, key order, quoting and flow style of
  every untouched part stay as they were (an unchanged model gives the text back byte for
  byte). ruamel re-emits a whole document (re-wrapping long lines and hand-wrapped flow
  mappings), so the edit is carried over as a three-way merge: the lines ruamel changes for
  the edit (its text of the original vs its text of the edited tree) replace the matching
  lines of the original; every other line stays as written. The editor's layout lives in the
  optional top-level ``ui:`` section, which the engine ignores.
"""

from __future__ import annotations

import datetime
import io
import math
from typing import Any

import yaml

__all__ = ["text_to_model", "model_to_yaml", "apply_model", "plain_json", "EditError"]


class EditError(ValueError):
    """A model that cannot be written as a graph file (the message says why)."""


def plain_json(v: Any) -> Any:
    """A YAML value as JSON a browser can parse: string keys, finite numbers (non-finite ones
    become null), dates as ISO strings."""
    if isinstance(v, dict):
        return {str(k): plain_json(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [plain_json(x) for x in v]
    if isinstance(v, bool) or v is None or isinstance(v, (int, str)):
        return v
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    if isinstance(v, (datetime.date, datetime.datetime)):
        return v.isoformat()
    if isinstance(v, bytes):
        return v.decode("latin-1")
    return str(v)


def text_to_model(text: str) -> dict:
    """A graph file's text (already checked by the engine's limits) as the editor's model."""
    Loader = getattr(yaml, "CSafeLoader", yaml.SafeLoader)  # noqa: N806
    doc = yaml.load(text, Loader=Loader)  # noqa: S506 - a safe loader
    if not isinstance(doc, dict):
        raise EditError("a graph file must be a YAML mapping with 'nodes:'")
    return plain_json(doc)


class _NoAliasDumper(getattr(yaml, "CSafeDumper", yaml.SafeDumper)):
    def ignore_aliases(self, data: Any) -> bool:
        return True


def model_to_yaml(model: dict) -> str:
    """A model as YAML text (no anchors or aliases) for the engine's parser."""
    if not isinstance(model, dict):
        raise EditError("a graph model must be a JSON object")
    try:
        return yaml.dump(model, Dumper=_NoAliasDumper, sort_keys=False, allow_unicode=True,
                         default_flow_style=None, width=100)
    except yaml.YAMLError as exc:
        raise EditError(f"the model cannot be written as YAML: {exc}") from None


# ---------------------------------------------------------------------------------------------
# saving: the round trip
def _ruamel():
    from ruamel.yaml import YAML

    y = YAML(typ="rt")
    y.preserve_quotes = True
    y.width = 100
    y.indent(mapping=2, sequence=4, offset=2)
    return y


def apply_model(original_text: str, model: dict) -> str:
    """``original_text`` with ``model`` written into it (see the module docstring)."""
    if not isinstance(model, dict):
        raise EditError("a graph model must be a JSON object")
    y = _ruamel()
    doc = y.load(original_text) if original_text.strip() else None
    if doc is None:
        from ruamel.yaml.comments import CommentedMap

        doc = CommentedMap()
    if not hasattr(doc, "keys"):
        raise EditError("the original file is not a YAML mapping")
    if plain_json(_to_plain(doc)) == model:
        return original_text
    base = _dump(y, doc)           # the original as ruamel writes it
    _merge_map(doc, model)
    new = _dump(y, doc)            # the edited graph as ruamel writes it
    # ruamel re-emits the whole document: long lines re-wrapped, hand-wrapped flow mappings
    # re-flowed. Only what the edit changed should change, so the edit (base -> new) is
    # applied to the original text as a three-way merge; the result is checked, and ruamel's
    # own text is the fallback.
    merged = "".join(_merge3(original_text.splitlines(keepends=True),
                             base.splitlines(keepends=True), new.splitlines(keepends=True)))
    try:
        if text_to_model(merged) == model:
            return merged
    except (yaml.YAMLError, EditError):
        pass
    return new


def _dump(y: Any, doc: Any) -> str:
    buf = io.StringIO()
    y.dump(doc, buf)
    return buf.getvalue()


def _matches(x: list[str], y: list[str]) -> dict[int, int]:
    import difflib

    sm = difflib.SequenceMatcher(None, x, y, autojunk=False)
    out = {}
    for i, j, n in sm.get_matching_blocks():
        for k in range(n):
            out[i + k] = j + k
    return out


def _merge3(orig: list[str], base: list[str], new: list[str]) -> list[str]:
    """diff3: ``orig`` and ``new`` both derive from ``base`` (``orig`` by formatting only,
    ``new`` by the edit). Between lines all three share, a chunk the edit left alone keeps the
    original's text; a chunk it changed takes the new text (trailing spaces of ruamel's wrapped
    flow mappings stripped)."""
    ma, mn = _matches(base, orig), _matches(base, new)
    out: list[str] = []
    ia = ib = inew = 0

    def chunk(ja: int, jb: int, jn: int) -> None:
        a, b, n = orig[ia:ja], base[ib:jb], new[inew:jn]
        if n == b:
            out.extend(a)
        else:
            out.extend(_rstrip(x) for x in n)

    for jb in range(len(base)):
        ja, jn = ma.get(jb), mn.get(jb)
        if ja is None or jn is None or ja < ia or jn < inew:
            continue
        chunk(ja, jb, jn)
        out.append(orig[ja])
        ia, ib, inew = ja + 1, jb + 1, jn + 1
    chunk(len(orig), len(base), len(new))
    return out


def _rstrip(line: str) -> str:
    body = line.rstrip("\n").rstrip("\r")
    return body.rstrip(" ") + line[len(body):]


def _to_plain(v: Any) -> Any:
    if hasattr(v, "items"):
        return {k: _to_plain(x) for k, x in v.items()}
    if isinstance(v, list):
        return [_to_plain(x) for x in v]
    return v


def _same(old: Any, new: Any) -> bool:
    return plain_json(_to_plain(old)) == new


def _merge_map(doc: Any, new: dict) -> None:
    """Update the ruamel mapping ``doc`` in place to equal ``new``: keys that vanished are
    deleted, changed values replaced (mappings merged recursively, so their comments and order
    survive), new keys appended in the model's order."""
    for k in [k for k in doc if str(k) not in new]:
        del doc[k]
    keys = {str(k): k for k in doc}
    for k, v in new.items():
        if k in keys:
            old = doc[keys[k]]
            if _same(old, v):
                continue
            if hasattr(old, "items") and isinstance(v, dict):
                _merge_map(old, v)
                continue
            if isinstance(old, list) and isinstance(v, list) and len(old) == len(v):
                _merge_list(old, v)
                continue
            doc[keys[k]] = _fresh(v, old)
        else:
            doc[_scalar(k)] = _fresh(v, None)


def _scalar(v: Any) -> Any:
    """A new string as ruamel should write it: quoted when a YAML 1.1 reader (PyYAML, which
    the engine uses; ruamel writes YAML 1.2) would read the plain form as something else
    (``yes``, ``on``, ``0777``, ``1_000``, ``a: b``)."""
    if not isinstance(v, str):
        return v
    Loader = getattr(yaml, "CSafeLoader", yaml.SafeLoader)  # noqa: N806
    try:
        back = yaml.load(v, Loader=Loader)  # noqa: S506 - a safe loader
    except yaml.YAMLError:
        back = None
    if isinstance(back, str) and back == v:
        return v
    from ruamel.yaml.scalarstring import DoubleQuotedScalarString

    return DoubleQuotedScalarString(v)


def _merge_list(old: list, new: list) -> None:
    for i, v in enumerate(new):
        if _same(old[i], v):
            continue
        if hasattr(old[i], "items") and isinstance(v, dict):
            _merge_map(old[i], v)
        elif isinstance(old[i], list) and isinstance(v, list) and len(old[i]) == len(v):
            _merge_list(old[i], v)
        else:
            old[i] = _fresh(v, old[i])


def _fresh(v: Any, like: Any) -> Any:
    """A new value for the tree: mappings and lists as ruamel containers, written in flow
    style (``{a: 1}``, ``[1, 2]``) when short and flat, like the hand-written graphs."""
    from ruamel.yaml.comments import CommentedMap, CommentedSeq

    if isinstance(v, dict):
        m = CommentedMap()
        for k, x in v.items():
            m[_scalar(k)] = _fresh(x, None)
        if _flat(v) and (like is None or _is_flow(like)):
            m.fa.set_flow_style()
        elif _is_flow(like):
            m.fa.set_flow_style()
        return m
    if isinstance(v, list):
        s = CommentedSeq(_fresh(x, None) for x in v)
        if _flat(v) or _is_flow(like):
            s.fa.set_flow_style()
        return s
    if isinstance(v, float) and isinstance(like, float) and v == like:
        return like  # keep the original spelling (1e-3 vs 0.001)
    return _scalar(v)


def _is_flow(v: Any) -> bool:
    fa = getattr(v, "fa", None)
    return bool(fa is not None and fa.flow_style())


def _flat(v: Any, limit: int = 8) -> bool:
    """Short and without nested containers (beyond small lists of numbers)."""
    if isinstance(v, dict):
        return len(v) <= limit and all(
            not isinstance(x, (dict, list)) or (isinstance(x, list) and _flat(x, 4))
            for x in v.values())
    if isinstance(v, list):
        return len(v) <= 16 and all(not isinstance(x, (dict, list)) or
                                    (isinstance(x, list) and len(x) <= 4 and
                                     all(not isinstance(y, (dict, list)) for y in x))
                                    for x in v)
    return True
