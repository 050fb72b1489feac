# dVRK PSM (Classic) with the large needle driver, as a modified-DH (Craig) chain.
# Source: jhu-dvrk sawIntuitiveResearchKit share/kinematic/PSM.json and
# share/tool/LARGE_NEEDLE_DRIVER_400006.json. Angles in degrees, lengths in metres.
# Modified DH: frame_i = frame_{i-1} . RotX(alpha) . TransX(a) . RotZ(theta) . TransZ(d);
# revolute: theta = q + theta_offset; prismatic: d = q + d_offset.
name: psm-classic-lnd
kind: psm
convention: modified_dh
joints:
  - {name: outer_yaw,         type: revolute,  alpha_deg:  90.0, a_m: 0.0,    theta_offset_deg:  90.0, d_m: 0.0}
  - {name: outer_pitch,       type: revolute,  alpha_deg: -90.0, a_m: 0.0,    theta_offset_deg: -90.0, d_m: 0.0}
  - {name: outer_insertion,   type: prismatic, alpha_deg:  90.0, a_m: 0.0,    theta_offset_deg:   0.0, d_m: -0.4318}
  - {name: outer_roll,        type: revolute,  alpha_deg:   0.0, a_m: 0.0,    theta_offset_deg:   0.0, d_m: 0.4162}
  - {name: outer_wrist_pitch, type: revolute,  alpha_deg: -90.0, a_m: 0.0,    theta_offset_deg: -90.0, d_m: 0.0}
  - {name: outer_wrist_yaw,   type: revolute,  alpha_deg: -90.0, a_m: 0.0091, theta_offset_deg: -90.0, d_m: 0.0}
# Tool tip after joint 6: pure rotation (rows), no translation. z_tip leaves the jaws (approach),
# x_tip is the jaw hinge (x_tip = -z_6): a needle held across the jaws has its tangent along x_tip.
tool_tip:
  rotation: [[0.0, -1.0, 0.0], [0.0, 0.0, 1.0], [-1.0, 0.0, 0.0]]
  translation_m: [0.0, 0.0, 0.0]
# Where the jaws hold a needle, along z_tip from the hinge (the tool tip above). The dVRK's
# share/tool/LARGE_NEEDLE_DRIVER_400006.json puts the tool tip on the wrist-yaw axis (its
# "tooltip-offset" is a pure rotation) and gives no jaw length, and we found no published jaw
# dimension of Intuitive's 8 mm Large Needle Driver (400006). 10 mm is an estimate, of the order of
# the 8 mm shaft's diameter, to be replaced by a measurement of a real instrument; the needle is
# held mid-jaw. This one value places the needle
# for the optimiser's kernel, the simulator's jaw contact, grasp acceptance, the dashboard's ghost
# and the published grasp; a scenario may override the distance (grasp_distance_m).
grasp:
  jaw_length_m: 0.010
  grasp_distance_m: 0.005
  source: "estimate: mid-jaw of the ~10 mm jaws of Intuitive's 8 mm Large Needle Driver (400006)"
# The dVRK inverse kinematics refuses targets this close to the remote centre of motion.
rcm_exclusion_radius_m: 0.001
jaw: {name: jaw, lower_deg: -40.0, upper_deg: 80.0}
limit_profiles:
  paper:
    source: "Selvaggio et al., IROS 2019, Table II"
    limits:
      outer_yaw:         {lower: -60.0,  upper: 60.0,  unit: deg}
      outer_pitch:       {lower: -90.0,  upper: 90.0,  unit: deg}
      outer_insertion:   {lower: 0.05,   upper: 0.25,  unit: m}
      outer_roll:        {lower: -180.0, upper: 180.0, unit: deg}
      outer_wrist_pitch: {lower: -90.0,  upper: 90.0,  unit: deg}
      outer_wrist_yaw:   {lower: -90.0,  upper: 90.0,  unit: deg}
  dvrk:
    source: "dVRK software limits (sawIntuitiveResearchKit PSM.json + LARGE_NEEDLE_DRIVER_400006.json)"
    limits:
      outer_yaw:         {lower: -1.588, upper: 1.588, unit: rad}
      outer_pitch:       {lower: -0.925, upper: 0.925, unit: rad}
      outer_insertion:   {lower: 0.0,    upper: 0.240, unit: m}
      outer_roll:        {lower: -4.538, upper: 4.538, unit: rad}
      outer_wrist_pitch: {lower: -1.396, upper: 1.396, unit: rad}
      outer_wrist_yaw:   {lower: -1.396, upper: 1.396, unit: rad}
