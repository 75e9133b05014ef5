"""Node wrappers of the sculpt domain (registered through the fabflow.nodes entry point)."""
