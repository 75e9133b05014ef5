"""The fabflow dataflow engine. Knows nothing about geometry.

Public API for node authors: :func:`node`, :class:`Range`, :class:`Context`, :class:`NodeError`,
:class:`Cancelled`, :class:`PortType`, :class:`Report`.
"""

from .node import Cancelled, Context, NodeError, NodeSpec, Range, node
from .types import PortType, Report, fingerprint

__all__ = ["node", "Range", "Context", "NodeError", "Cancelled", "NodeSpec", "PortType",
           "Report", "fingerprint"]
