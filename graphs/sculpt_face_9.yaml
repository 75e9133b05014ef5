fabflow: 1
name: sculpt-face-9
description: >
  RobotSculptor's face in its 9-patch style (thesis Table 5.1): graphs/sculpt_face.yaml
  with 9 strokes: the forehead in two halves, each eye, the nose, the mouth and the chin apart, two cheeks. Everything else (shape, toolpaths, planning of every patch,
  program, carved preview, reports) as there; its inputs pass through.
inputs:
  plan_patches:
    type: list
    default: {value: [0, 1, 2, 3, 4, 5, 6, 7, 8]}
    description: "patches to plan, in planning order (0/1 forehead halves, 2/3 eyes, 4 nose, 5 mouth, 6 chin, 7/8 cheeks)"
  plan_stride: {type: int, default: 3, description: "plan every n-th sample of each toolpath"}
  plan_max_samples: {type: int, default: 250, description: "per patch, thin further to about this many samples (0: off)"}
  plan_iters: {type: int, default: 25, description: "planner stage-1 iterations (stage 2: 10 per fade round)"}
  sim_voxel: {type: float, default: 0.001, description: "voxel of the carved preview, metres"}
nodes:
  face:
    type: sculpt_face.yaml
    params:
      plan_patches: $plan_patches
      plan_stride: $plan_stride
      plan_max_samples: $plan_max_samples
      plan_iters: $plan_iters
      sim_voxel: $sim_voxel
      title: "face, 9-patch style: stroke patches, paths along each patch's long axis"
      strokes:
        - [[-0.0350, 0.0550, 0.0228], [-0.0100, 0.0600, 0.0286]]  # left forehead
        - [[0.0100, 0.0600, 0.0286], [0.0350, 0.0550, 0.0228]]  # right forehead
        - [[-0.0320, 0.0160, 0.0322], [-0.0160, 0.0160, 0.0335]]  # left eye
        - [[0.0160, 0.0160, 0.0335], [0.0320, 0.0160, 0.0322]]  # right eye
        - [[0.0000, 0.0080, 0.0390], [0.0000, -0.0080, 0.0453], [0.0000, -0.0220, 0.0500]]  # nose
        - [[-0.0140, -0.0490, 0.0333], [0.0000, -0.0490, 0.0349], [0.0140, -0.0490, 0.0333]]  # mouth
        - [[-0.0120, -0.0710, 0.0234], [0.0000, -0.0720, 0.0243], [0.0120, -0.0710, 0.0234]]  # chin
        - [[-0.0380, 0.0000, 0.0349], [-0.0360, -0.0300, 0.0328]]  # left cheek
        - [[0.0380, 0.0000, 0.0349], [0.0360, -0.0300, 0.0328]]  # right cheek
outputs:
  target: face.target
  layout: face.layout
  strokes: face.strokes
  paths: face.paths
  field: face.field
  paths_report: face.paths_report
  poses: face.poses
  preview: face.preview
  tool: face.tool
  stock: face.stock
  plan_trajectories: face.plan_trajectories
  plan_reports: face.plan_reports
  carved_workpiece: face.carved_workpiece
  trajectory: face.trajectory
  program: face.program
  carved: face.carved
  deviation: face.deviation
  simulate_report: face.simulate_report
  patch_deviation: face.patch_deviation
  report: face.report
