name: paper-exp2
description: "Selvaggio et al. 2019, experiment 2: a nearby stitch brings the robot close to a singularity"
needle: paper-sim
limit_profile: paper
# The paper's hinge grasp: the needle held at the tool tip, on the wrist-yaw axis (d = 0), over the
# paper's whole needle (eq. 12 with n in [0, 1]).
grasp_distance_m: 0.0
grasp_box: {n_min: 0.0, n_max: 1.0}
samples: 51
stitch:
  # The paper moves experiment 1's stitch to y = -0.01. On our PSM placement that stitch only grazes
  # limits (peak 20 rad/s, 2.7x experiment 3's optimum), never a singularity: the yaw and insertion
  # limits stop it first. So experiment 1's stitch is turned 34.09 deg about the vertical through its
  # centre and moved by (-49.7, +25.9, -64.4) mm; then the grasp [0, 0] passes the shaft within
  # 4.5 deg of the outer-yaw axis (q2 = 85.5 deg) and the wrist pitch within 2.4 deg of 90 deg.
  # Found by tools/exp2_search.py; see docs/grasp-optimiser.md.
  insertion_point_m: [-0.11079, -0.04575, -0.17036]
  exit_point_m: [0.07141, 0.07755, -0.17036]
  centre_m: [-0.01969, 0.01590, -0.16936]
  tissue_normal: [0.0, 0.0, 1.0]
  duration_s: 1.0
rcm_pose_world:
  position_m: [-0.0218, 0.0328, 0.0095]
  rpy_deg: [68.4, 31.2, 179.6]
cost:
  joint_limit_lambda: 1.0
  manipulability_weight: 1.0
z0: [0.0, 0.0]
