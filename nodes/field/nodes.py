"""Node wrappers of the field domain (registered through the fabflow.nodes entry point)."""
