fabflow: 1
name: field-geodesic-bust
description: >
  Heat-method geodesic distances on the bust from five source points (crown, nose, back of the
  head, both cheeks); the nearest-source label splits the head into geodesic patches.
inputs:
  surface: {type: Mesh, default: {node: mesh.primitive, params: {shape: bust}}}
nodes:
  geodesic:
    type: field.geodesic
    in:
      mesh: $surface
      sources:
        value:
          - {points: [[0.0, 0.0, 0.25]]}
          - {points: [[0.0, -0.09, 0.15]]}
          - {points: [[0.0, 0.07, 0.15]]}
          - {points: [[-0.07, 0.0, 0.13]]}
          - {points: [[0.07, 0.0, 0.13]]}
  distance_lines:
    type: field.isolines
    in: {field: geodesic.distance}
    params: {spacing: 0.01}
outputs:
  distance: geodesic.distance
  patches: geodesic.nearest
  distance_lines: distance_lines
