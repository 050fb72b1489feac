name: sh26-port
description: "Realistic: 1/2-circle needle of 26 mm arc, 16.6 mm bite, RCM 13 cm from the site at a 39 deg port angle"
needle: half-26mm
limit_profile: dvrk
samples: 51
stitch:
  insertion_point_m: [-0.008276, 0.0, 0.0]
  exit_point_m: [0.008276, 0.0, 0.0]
  tissue_normal: [0.0, 0.0, 1.0]
  duration_s: 2.0
rcm_pose_world:
  position_m: [0.0, 0.08, 0.10]
  rpy_deg: [-38.66, 0.0, 0.0]
z0: [0.3333, 0.0]  # the surgeon's rule of thumb, a third of the way from the swage (app.grasp.rules)
notes: "World frame: tissue surface z = 0, bite along +x. The PSM base (RCM) sits up and to +y; its -z axis (the shaft at zero joints) points at the stitch site."
