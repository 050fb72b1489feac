name: paper-exp1
description: "Selvaggio et al. 2019, experiment 1: the grasp z = [0.15, 0] drives the roll joint into its limit"
needle: paper-sim
limit_profile: paper
# The paper's hinge grasp: the needle held at the tool tip, on the wrist-yaw axis (d = 0), over the
# paper's whole needle (eq. 12 with n in [0, 1]).
grasp_distance_m: 0.0
grasp_box: {n_min: 0.0, n_max: 1.0}
samples: 51
stitch:
  insertion_point_m: [-0.08, -0.08, -0.106]
  exit_point_m: [0.14, -0.08, -0.106]
  centre_m: [0.03, -0.08, -0.105]
  tissue_normal: [0.0, 0.0, 1.0]
  duration_s: 1.0
rcm_pose_world:
  position_m: [-0.0218, 0.0328, 0.0095]
  rpy_deg: [68.4, 31.2, 179.6]
cost:
  joint_limit_lambda: 1.0
  manipulability_weight: 1.0
z0: [0.0, 0.0]
