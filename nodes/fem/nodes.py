"""Node wrappers of the fem domain (registered through the fabflow.nodes entry point)."""
