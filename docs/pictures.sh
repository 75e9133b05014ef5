#!/usr/bin/env bash
# Regenerate the README's pictures (docs/img/) from the example graphs.
set -euo pipefail
cd "$(dirname "$0")/.."
F=.venv/bin/fabflow
out=out/pictures
img=docs/img
mkdir -p "$img"
run() { "$F" run "graphs/$1.yaml" --out "$out/$1" "${@:2}" >/dev/null; }
pick() { cp "$out/$1" "$img/$2"; }

run field_stripes_wall
pick field_stripes_wall/lines.png stripes_wall.png
pick field_stripes_wall/directions.png directions_wall.png
run field_geodesic_bust
pick field_geodesic_bust/patches.png geodesic_patches_bust.png
pick field_geodesic_bust/distance_lines.png geodesic_lines_bust.png
run field_tour
pick field_tour/cross.png cross_field_bust.png
pick field_tour/poisson_lines.png poisson_lines_bust.png
pick field_tour/laplace_lines.png laplace_lines_grid.png
pick field_tour/letter.png texture_letter_wall.png
pick field_tour/mean_curvature.png mean_curvature_bust.png
run fem_shell
pick fem_shell/result.png fem_stool.png
run frameform_stool
pick frameform_stool/stripes_stripes.png frameform_stool_stripes.png
pick frameform_stool/cuts.png frameform_stool_cuts.png
pick frameform_stool/parameterizations_0_u.png frameform_stool_param_u.png
pick frameform_stool/frames_0.png frameform_stool_frame.png
pick frameform_stool/optimized_0.png frameform_stool_optimized.png
pick frameform_stool/history_0.png frameform_stool_history.png
pick frameform_stool/whole_optimized.png frameform_stool_whole.png
run frameform_wall_topology
pick frameform_wall_topology/optimized_0.png frameform_wall_topology.png
# the relief with its defaults: all six patches planned (about 2-4 min on 2 shared cores)
run sculpt_relief
pick sculpt_relief/crossing_preview.png sculpt_relief_crossing.png
pick sculpt_relief/parallel_preview.png sculpt_relief_parallel.png
pick sculpt_relief/dense_preview.png sculpt_relief_dense.png
pick sculpt_relief/trajectory.png sculpt_relief_trajectory.png
pick sculpt_relief/deviation.png sculpt_relief_deviation.png
pick sculpt_relief/tool.png sculpt_tool.png
# the thesis's models: strokes -> patches -> toolpaths -> tool frames; the eye and the face in
# its three styles also planned (every patch, the graphs' defaults: 1.5-4 min each on 2 shared
# cores) and carved: the clay beside its signed deviation (sculpt.simulate); the torso and the
# Moebius ring plan for longer (bench/bench_sculpt_models.py measures them)
for m in sculpt_eye sculpt_face sculpt_face_7 sculpt_face_9; do
  run "$m"
  pick "$m/preview.png" "${m}_preview.png"
  pick "$m/deviation.png" "${m}_carved.png"
done
for m in sculpt_torso sculpt_mobius; do
  run "$m" --output preview
  pick "$m/preview.png" "${m}_preview.png"
done
# the editor (issue #15): screenshots the browser tests take in headless Chromium (a real
# server, the stool's stripes computed in the page's session; about 1 min)
FABFLOW_PICTURES="$img" .venv/bin/python -m pytest -q -p no:cacheprovider \
  tests/server/browser/test_editor_canvas.py -k test_thickness_slider_reruns_downstream_only
# the editor's 3D viewer (issue #15): the stool's optimized unit frames coloured by their von
# Mises stress ratio (the whole stool graph runs in the page's session, FrameForm II included:
# 82-106 s at load 5-8) and a stroke being drawn on the bust's patches (sculpt_bust layout, ~10 s)
FABFLOW_PICTURES="$img" .venv/bin/python -m pytest -q -p no:cacheprovider -m "slow or not slow" \
  tests/server/browser/test_editor_viewer.py \
  -k "test_picture_optimized_stool_frame or test_stroke_drawn_in_the_editor_reruns_sculpt_decompose"
# the stool as Grasshopper's Hops component, drawn from its description (GET /frameform_stool)
.venv/bin/python docs/draw_hops_component.py graphs/frameform_stool.yaml "$img/hops_stool_component.png"
ls -l "$img"
