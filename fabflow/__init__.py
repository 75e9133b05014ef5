"""fabflow: a node-based dataflow engine for fabrication-aware design."""

__version__ = "0.1.0"
