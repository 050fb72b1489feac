# NeedleGuide on a real dVRK 2.x: the same services without the simulator, and zenoh-bridge-ros2dds
# on the robot PC exposing the dVRK's ROS 2 topics (CRTK names, CDR payloads) on the router.
# Usage: docker compose -f compose.yaml -f compose.dvrk.yaml up   (the sim service is disabled).
services:
  sim:
    profiles: [simulator-only]
  bridge:
    image: eclipse/zenoh-bridge-ros2dds:1.10.2
    command: ["-e", "tls/router:7447", "-c", "/secrets/bridge.json5"]
    network_mode: host
    volumes: ["./secrets:/secrets:ro"]
    restart: unless-stopped
  optimiser:
    environment: { NEEDLEGUIDE_PROFILE: dvrk, NEEDLEGUIDE_ZENOH_CONFIG: /secrets/optimiser.json5 }
  guidance:
    environment: { NEEDLEGUIDE_PROFILE: dvrk, NEEDLEGUIDE_ZENOH_CONFIG: /secrets/guidance.json5 }
  grasp:
    environment: { NEEDLEGUIDE_PROFILE: dvrk, NEEDLEGUIDE_ZENOH_CONFIG: /secrets/grasp.json5 }
  dashboard:
    environment: { NEEDLEGUIDE_PROFILE: dvrk, NEEDLEGUIDE_ZENOH_CONFIG: /secrets/dashboard.json5 }
  api:
    environment: { NEEDLEGUIDE_PROFILE: dvrk, NEEDLEGUIDE_ZENOH_CONFIG: /secrets/api.json5 }
