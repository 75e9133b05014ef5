"""The geometry core shared by every domain: halfedge structure, discrete operators, vertex
frames, boundary loops, normals and corner angles. Imports only numpy, scipy, trimesh and
:mod:`fabflow.nodes.errors`; never the engine."""
