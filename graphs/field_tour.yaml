fabflow: 1
name: field-tour
description: >
  Every geometry node once: remesh the bust, its principal curvature, a cross field (n = 4)
  guided by it, a Laplace field between two boundary segments with its isolines, a Poisson
  field whose gradient follows the minimum-curvature direction, and the letter G as a texture
  field on the wall.
inputs:
  bust: {type: Mesh, default: {node: mesh.primitive, params: {shape: bust}}}
  wall: {type: Mesh, default: {node: mesh.primitive, params: {shape: wall}}}
nodes:
  remeshed:
    type: mesh.remesh
    in: {mesh: $bust}
    params: {relative_length: 1.25, iterations: 3}
  curvature:
    type: field.curvature
    in: {mesh: remeshed.mesh}
  cross:
    type: field.direction
    in: {mesh: remeshed.mesh, vectors: curvature.d1}
    params: {n: 4, alignment: 0.9}
  grid:
    type: mesh.primitive
    params: {shape: grid}
  laplace:
    type: field.laplace
    in:
      mesh: grid
      constraints:
        value:
          - {boundary_segment: [[0.0, 0.0, 0.0], [0.0, 1.0, 0.0]], value: 0.0}
          - {boundary_segment: [[1.0, 1.0, 0.0], [1.0, 0.0, 0.0]], value: 1.0}
  laplace_lines:
    type: field.isolines
    in: {field: laplace}
    params: {count: 9}
  poisson:
    type: field.poisson
    in: {mesh: remeshed.mesh, guidance: curvature.d2}
  poisson_lines:
    type: field.isolines
    in: {field: poisson}
    params: {count: 15}
  letter:
    type: field.texture
    in: {mesh: $wall}
    params: {letter: G}
outputs:
  remesh_report: remeshed.report
  mean_curvature: curvature.mean
  cross: cross
  laplace_lines: laplace_lines
  poisson_lines: poisson_lines
  letter: letter
