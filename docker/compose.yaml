# Multi-host NeedleGuide with the simulated dVRK: a standard Zenoh router and one container per
# service. Each service connects to the router over TLS with its own user (docker/zenoh/*.json5);
# the router's access-control list lets only the guidance service command the master.
# Secrets (certificates, credentials.txt, per-service client configs) are mounted from ./secrets.
name: needleguide
x-service: &service
  build: { context: .., dockerfile: docker/Dockerfile }
  image: needleguide:latest
  restart: unless-stopped
  depends_on: [router]
  environment:
    NEEDLEGUIDE_SCENARIO: paper-exp1
  read_only: true
  tmpfs: [/tmp]
services:
  router:
    image: eclipse/zenoh:1.10.2
    command: ["-c", "/config/router.json5"]
    volumes:
      - ./zenoh/router.json5:/config/router.json5:ro
      - ./secrets:/secrets:ro
    ports: ["7447:7447"]
    restart: unless-stopped
  sim:
    <<: *service
    command: ["service", "sim", "--connect", "tls/router:7447"]
    environment: { NEEDLEGUIDE_SCENARIO: paper-exp1, NEEDLEGUIDE_ZENOH_CONFIG: /secrets/sim.json5 }
    volumes: ["./secrets:/secrets:ro"]
  optimiser:
    <<: *service
    command: ["service", "optimiser", "--connect", "tls/router:7447"]
    environment: { NEEDLEGUIDE_SCENARIO: paper-exp1, NEEDLEGUIDE_ZENOH_CONFIG: /secrets/optimiser.json5 }
    volumes: ["./secrets:/secrets:ro"]
  guidance:
    <<: *service
    command: ["service", "guidance", "--connect", "tls/router:7447"]
    environment: { NEEDLEGUIDE_SCENARIO: paper-exp1, NEEDLEGUIDE_ZENOH_CONFIG: /secrets/guidance.json5 }
    volumes: ["./secrets:/secrets:ro"]
  grasp:
    <<: *service
    command: ["service", "grasp", "--connect", "tls/router:7447"]
    environment: { NEEDLEGUIDE_SCENARIO: paper-exp1, NEEDLEGUIDE_ZENOH_CONFIG: /secrets/grasp.json5 }
    volumes: ["./secrets:/secrets:ro"]
