fabflow: 1
name: sculpt-face-7
description: >
  RobotSculptor's face in its 7-patch style (thesis Table 5.1): graphs/sculpt_face.yaml
  with 7 strokes: each eye its own patch (forehead, left eye, right eye, nose, mouth with chin, two cheeks). Everything else (shape, toolpaths, planning of every patch,
  program, carved preview, reports) as there; its inputs pass through.
inputs:
  plan_patches:
    type: list
    default: {value: [0, 1, 2, 3, 4, 5, 6]}
    description: "patches to plan, in planning order (0 forehead, 1/2 left/right eye, 3 nose, 4 mouth and chin, 5/6 cheeks)"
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
      title: "face, 7-patch style: stroke patches, paths along each patch's long axis"
      strokes:
        - [[-0.0300, 0.0570, 0.0243], [0.0000, 0.0600, 0.0293], [0.0300, 0.0570, 0.0243]]  # forehead
        - [[-0.0320, 0.0160, 0.0322], [-0.0160, 0.0160, 0.0335]]  # left eye
        - [[0.0160, 0.0160, 0.0335], [0.0320, 0.0160, 0.0322]]  # right eye
        - [[0.0000, 0.0080, 0.0390], [0.0000, -0.0080, 0.0453], [0.0000, -0.0220, 0.0500]]  # nose
        - [[0.0000, -0.0450, 0.0371], [0.0000, -0.0580, 0.0330], [0.0000, -0.0720, 0.0243]]  # mouth and chin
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
