"""Node wrappers of the frame domain (registered through the fabflow.nodes entry point)."""
