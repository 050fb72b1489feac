# The re-grasp study's stitches (app.study.generator): realistic suturing geometry drawn from a seed.
#
# World frame: the tissue surface is z = 0 with its normal +z; the port axis runs from the RCM to its
# foot, the world origin. Every range is sampled uniformly (the entry point uniformly over the disc's
# area); each stitch's needle is drawn with equal weight from `needles`.
name: default
description: "Every real needle family; RCM 8-15 cm from the tissue; tissue normal 0-60 deg from the port axis; entry within 3 cm of the port axis' foot; dVRK joint limits"
needles: [half-17mm, half-26mm, three-eighths-19mm]
rcm_distance_m: [0.08, 0.15]      # RCM to the foot of the port axis, along it
port_tilt_deg: [0.0, 60.0]        # angle between the tissue normal and the port axis (pointing back up it)
stitch_direction_deg: [0.0, 360.0]  # insertion-to-exit direction in the tissue plane, from world +x
entry_disc_radius_m: 0.03         # the insertion point lies within this distance of the port axis' foot
limit_profile: dvrk
samples: 51
duration_s: 2.0                   # the realistic presets' pace (robots/scenarios/sh26-port.yaml)
