name: sh26-demo
description: "Realistic, learned from demonstration: the sh26-port stitch as a sampled needle trajectory (uneven pace, drift, wobble)"
needle: half-26mm
limit_profile: dvrk
samples: 51
stitch:
  trajectory_file: ../trajectories/sh26-demo.json
  duration_s: 2.0
rcm_pose_world:
  position_m: [0.0, 0.08, 0.10]
  rpy_deg: [-38.66, 0.0, 0.0]
z0: [0.3333, 0.0]  # the surgeon's rule of thumb, a third of the way from the swage (app.grasp.rules)
notes: "Made by tools/make_demo_trajectory.py from sh26-port."
