fabflow: 1
name: fem-wall-loadcases
description: >
  The bulged wall under the thesis's 300 N load cases: one analysis with two cases (vertical:
  down on the top edge; shear: along +x on the top edge; fixed bottom edge), each with its own
  results plus their smooth-maximum envelope, and the cantilever variant (fixed on one side,
  300 N down on the free side). The OPT membrane is used because the in-plane cases lock with
  constant-strain triangles on coarse meshes.
inputs:
  surface: {type: Mesh, default: {node: mesh.primitive, params: {shape: wall}}}
nodes:
  supports:
    type: fem.supports
    in: {mesh: $surface}
    params: {preset: wall}
  loads:
    type: fem.loads
    in: {mesh: $surface}
    params: {preset: wall_all}
  fem:
    type: fem.shell
    in: {mesh: $surface, supports: supports, loads: loads}
    params: {thickness: 0.006, membrane: opt}
  cantilever_supports:
    type: fem.supports
    in: {mesh: $surface}
    params: {preset: wall_cantilever}
  cantilever_loads:
    type: fem.loads
    in: {mesh: $surface}
    params: {preset: wall_cantilever}
  cantilever:
    type: fem.shell
    in: {mesh: $surface, supports: cantilever_supports, loads: cantilever_loads}
    params: {thickness: 0.006, membrane: opt}
outputs:
  result: fem.result
  envelope: fem.envelope
  report: fem.report
  cantilever: cantilever.result
  cantilever_report: cantilever.report
