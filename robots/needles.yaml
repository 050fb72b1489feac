# Curved suture needles as circular arcs. The grasp abscissa n in [0, 1] runs from the tail (n = 0)
# to the tip (n = 1) along the arc (Selvaggio et al. 2019, eq. 5 generalised from a half circle to
# any arc). radius = arc_length / arc_angle.
#
# usable_n is the usable grasp range, fractions of the arc from the swage: no closer than 15 % of the
# arc to the swage, no closer than 30 % to the point. Surgical teaching: the Ethicon Wound Closure
# Manual says to grasp a needle one quarter to one half of the way from the swage to the point, never
# at the swage (the weakest part, which holds the suture) and never near the point (which must stay
# free to enter tissue, and is blunted by the jaws); the common rule of thumb is "one third from the
# swage". [0.15, 0.70] contains that teaching's zone with a margin either side, so the optimiser may
# trade a little of it for the robot's joints. The paper's needle keeps the paper's [0, 1].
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
    usable_source: "surgical practice: 15 % of the arc clear of the swage, 30 % clear of the point (Ethicon Wound Closure Manual: grasp 1/4 to 1/2 of the way from the swage)"
  - name: half-17mm
    description: "1/2-circle needle, 17 mm arc length (RB-1 size)"
    arc_length_m: 0.017
    arc_deg: 180.0
    usable_n: [0.15, 0.70]
    usable_source: "surgical practice: 15 % of the arc clear of the swage, 30 % clear of the point (Ethicon Wound Closure Manual: grasp 1/4 to 1/2 of the way from the swage)"
  - name: three-eighths-19mm
    description: "3/8-circle needle, 19 mm arc length (PS-2 / FS-2 size)"
    arc_length_m: 0.019
    arc_deg: 135.0
    usable_n: [0.15, 0.70]
    usable_source: "surgical practice: 15 % of the arc clear of the swage, 30 % clear of the point (Ethicon Wound Closure Manual: grasp 1/4 to 1/2 of the way from the swage)"
