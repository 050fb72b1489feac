name: ps2-port
description: "Realistic: 3/8-circle needle of 19 mm arc, 14.9 mm bite, RCM 13 cm from the site at a 39 deg port angle"
needle: three-eighths-19mm
limit_profile: dvrk
samples: 51
stitch:
  insertion_point_m: [-0.007450, 0.0, 0.0]
  exit_point_m: [0.007450, 0.0, 0.0]
  centre_m: [0.0, 0.0, 0.003086]  # r cos(67.5 deg) above the tissue: the 135 deg arc dips 5.0 mm below it
  tissue_normal: [0.0, 0.0, 1.0]
  duration_s: 2.0
rcm_pose_world:
  position_m: [0.0, 0.08, 0.10]
  rpy_deg: [-38.66, 0.0, 0.0]
z0: [0.3333, 0.0]  # the surgeon's rule of thumb, a third of the way from the swage (app.grasp.rules)
notes: "sh26-port's port with a 3/8-circle needle (PS-2 / FS-2 size): the bite is the arc's chord, 2 r sin(67.5 deg) with r = 19 mm / (3 pi / 4)."
