"""Node wrappers of the mesh domain (registered through the fabflow.nodes entry point)."""
