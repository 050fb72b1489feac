"""NeedleGuide: haptic-guided needle grasping for the dVRK (Selvaggio et al., IROS 2019).

Rooms (dependencies point one way): ``models -> kinematics -> grasp -> optimiser``; ``control`` and
``sim`` use those; ``reports`` draws figures; ``cli`` is the command line. Nothing in these rooms
imports zenoh, viser or FastAPI.
"""

__version__ = "0.1.0"
