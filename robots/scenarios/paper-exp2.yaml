name: paper-exp2
description: "Selvaggio et al. 2019, experiment 2: a nearby stitch brings the robot close to a singularity"
needle: paper-sim
limit_profile: paper
samples: 51
stitch:
  insertion_point_m: [-0.08, -0.01, -0.106]
  exit_point_m: [0.14, -0.01, -0.106]
  centre_m: [0.03, -0.01, -0.105]
  tissue_normal: [0.0, 0.0, 1.0]
  duration_s: 1.0
rcm_pose_world:
  position_m: [-0.0218, 0.0328, 0.0095]
  rpy_deg: [68.4, 31.2, 179.6]
cost:
  joint_limit_lambda: 1.0
  manipulability_weight: 1.0
z0: [0.0, 0.0]
