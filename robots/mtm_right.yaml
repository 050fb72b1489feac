# dVRK MTM (right), standard DH: frame_i = frame_{i-1} . RotZ(theta) . TransZ(d) . TransX(a) . RotX(alpha),
# theta = q + theta_offset. Source: sawIntuitiveResearchKit share/kinematic/MTMR.json.
# No public, licensed set of MTM inertial parameters exists: the masses, centres of mass and inertias
# below are plausible approximations (a few kg proximal, tens of grams at the wrist), chosen for a
# simulator, not identified on a real arm. Each link's inertial data is expressed in its DH frame i.
name: mtm-right
kind: mtm
convention: standard_dh
joints:
  - {name: outer_yaw,      type: revolute, alpha_deg:  90.0, a_m: 0.0,    theta_offset_deg: -90.0, d_m: 0.0,
     lower_deg: -65.0, upper_deg: 40.0,
     inertia: {mass_kg: 1.20, com_m: [0.0, -0.02, 0.0], diag_kgm2: [0.0060, 0.0040, 0.0060]}}
  - {name: shoulder_pitch, type: revolute, alpha_deg:   0.0, a_m: 0.2794, theta_offset_deg: -90.0, d_m: 0.0,
     lower_deg: -18.0, upper_deg: 65.0,
     inertia: {mass_kg: 0.90, com_m: [-0.14, 0.0, 0.0], diag_kgm2: [0.0008, 0.0062, 0.0062]}}
  - {name: elbow_pitch,    type: revolute, alpha_deg: -90.0, a_m: 0.3645, theta_offset_deg:  90.0, d_m: 0.0,
     lower_deg: -35.0, upper_deg: 48.0,
     inertia: {mass_kg: 0.60, com_m: [-0.18, 0.0, 0.0], diag_kgm2: [0.0005, 0.0070, 0.0070]}}
  - {name: wrist_platform, type: revolute, alpha_deg:  90.0, a_m: 0.0,    theta_offset_deg:   0.0, d_m: 0.1506,
     lower_deg: -95.0, upper_deg: 205.0,
     inertia: {mass_kg: 0.25, com_m: [0.0, -0.04, 0.0], diag_kgm2: [0.00060, 0.00030, 0.00060]}}
  - {name: wrist_pitch,    type: revolute, alpha_deg: -90.0, a_m: 0.0,    theta_offset_deg:   0.0, d_m: 0.0,
     lower_deg: -95.0, upper_deg: 185.0,
     inertia: {mass_kg: 0.10, com_m: [0.0, 0.0, 0.02], diag_kgm2: [0.00012, 0.00012, 0.00006]}}
  - {name: wrist_yaw,      type: revolute, alpha_deg:  90.0, a_m: 0.0,    theta_offset_deg: -90.0, d_m: 0.0,
     lower_deg: -45.0, upper_deg: 45.0,
     inertia: {mass_kg: 0.05, com_m: [0.0, 0.01, 0.0], diag_kgm2: [0.00004, 0.00004, 0.00003]}}
  - {name: wrist_roll,     type: revolute, alpha_deg:   0.0, a_m: 0.0,    theta_offset_deg:  90.0, d_m: 0.0,
     lower_deg: -480.0, upper_deg: 450.0,
     inertia: {mass_kg: 0.03, com_m: [0.0, 0.0, 0.01], diag_kgm2: [0.00002, 0.00002, 0.00001]}}
# Viscous joint friction B_m of eq. (19) [N.m.s/rad], approximate.
friction_viscous: [0.020, 0.020, 0.015, 0.004, 0.003, 0.002, 0.001]
gripper: {name: gripper, lower_deg: 0.0, upper_deg: 60.0}
