# Curved suture needles as circular arcs. The grasp abscissa n in [0, 1] runs from the tail (n = 0)
# to the tip (n = 1) along the arc (Selvaggio et al. 2019, eq. 5 generalised from a half circle to
# any arc). radius = arc_length / arc_angle.
#
# usable_n is the usable grasp range, fractions of the arc from the swage: no closer than 15 % of the
# arc to the swage, no closer than 30 % to the point. Surgical teaching: grasp the needle's body, at
# right angles, at the junction of its proximal and middle thirds (MSD Manual, Professional Edition,
# "How To Repair a Laceration With Simple Interrupted Sutures"); never on the point, which the jaws
# would dull and which must stay free to enter tissue, and not on the swage, which holds the suture
# and bends. The 15 % and 30 % margins are this project's choice around that teaching: they keep the
# jaws on the body and leave the optimiser room to trade a little of it for the robot's joints. The
# paper's needle keeps the paper's [0, 1].
needles:
  - name: paper-sim
    description: "Half-circle needle implied by the paper's experiment points (radius 0.11 m, about ten times a real one)"
    radius_m: 0.11
    arc_deg: 180.0
    usable_n: [0.0, 1.0]
    usable_source: "Selvaggio et al., IROS 2019, eq. (12): the whole needle"
  - name: half-26mm
    description: "1/2-circle needle, 26 mm arc length (SH-size taper point)"
    arc_length_m: 0.026
    arc_deg: 180.0
    usable_n: [0.15, 0.70]
    usable_source: "surgical practice: 15 % of the arc clear of the swage, 30 % clear of the point, around the teaching to grasp at the junction of the proximal and middle thirds (MSD Manual)"
  - name: half-17mm
    description: "1/2-circle needle, 17 mm arc length (RB-1 size)"
    arc_length_m: 0.017
    arc_deg: 180.0
    usable_n: [0.15, 0.70]
    usable_source: "surgical practice: 15 % of the arc clear of the swage, 30 % clear of the point, around the teaching to grasp at the junction of the proximal and middle thirds (MSD Manual)"
  - name: three-eighths-19mm
    description: "3/8-circle needle, 19 mm arc length (PS-2 / FS-2 size)"
    arc_length_m: 0.019
    arc_deg: 135.0
    usable_n: [0.15, 0.70]
    usable_source: "surgical practice: 15 % of the arc clear of the swage, 30 % clear of the point, around the teaching to grasp at the junction of the proximal and middle thirds (MSD Manual)"
