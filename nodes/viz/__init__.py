"""Pictures of meshes, fields and polylines (see :mod:`fabflow.nodes.viz.render`)."""
