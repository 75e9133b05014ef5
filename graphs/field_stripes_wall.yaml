fabflow: 1
name: field-stripes-wall
description: >
  Knöppel direction field aligned with the principal curvature of the bulged wall, the two
  orthogonal stripe families of that field (Knöppel 2015) and their isolines.
inputs:
  surface: {type: Mesh, default: {node: mesh.primitive, params: {shape: wall, resolution: 100}}}
  spacing: {type: float, default: 0.1}
nodes:
  curvature:
    type: field.curvature
    in: {mesh: $surface}
  directions:
    type: field.direction
    in: {mesh: $surface, vectors: curvature.d1}
    params: {n: 2, alignment: 0.5}
  stripes:
    type: field.stripes
    in: {field: directions}
    params: {spacing: $spacing}
  stripes_90:
    type: field.stripes
    in: {field: directions}
    params: {spacing: $spacing, rotate: 90}
  lines:
    type: field.isolines
    in: {stripes: stripes}
  lines_90:
    type: field.isolines
    in: {stripes: stripes_90}
outputs:
  directions: directions
  stripes: stripes
  stripes_90: stripes_90
  lines: lines
  lines_90: lines_90
