# Curved suture needles as circular arcs. The grasp abscissa n in [0, 1] runs from the tail (n = 0)
# to the tip (n = 1) along the arc (Selvaggio et al. 2019, eq. 5 generalised from a half circle to
# any arc). radius = arc_length / arc_angle.
needles:
  - name: paper-sim
    description: "Half-circle needle implied by the paper's experiment points (radius 0.11 m, about ten times a real one)"
    radius_m: 0.11
    arc_deg: 180.0
  - name: half-26mm
    description: "1/2-circle needle, 26 mm arc length (SH-size taper point)"
    arc_length_m: 0.026
    arc_deg: 180.0
  - name: half-17mm
    description: "1/2-circle needle, 17 mm arc length (RB-1 size)"
    arc_length_m: 0.017
    arc_deg: 180.0
  - name: three-eighths-19mm
    description: "3/8-circle needle, 19 mm arc length (PS-2 / FS-2 size)"
    arc_length_m: 0.019
    arc_deg: 135.0
