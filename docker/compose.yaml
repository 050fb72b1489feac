# Multi-host NeedleGuide with the simulated dVRK: a standard Zenoh router and one container per
# service. Each service connects to the router over TLS with its own user (docker/zenoh/*.json5);
# the router's access-control list lets only the guidance service command the master.
# Secrets (certificates, credentials.txt, per-service client configs) are mounted from ./secrets.
# Browsers reach the system only through the front door (api): it shares the dashboard's network
# namespace, where viser listens on 127.0.0.1 only, and is published on the host's loopback (put a
# TLS reverse proxy in front of it for other machines, and list its origin in api.env).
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
  dashboard:
    <<: *service
    command: ["service", "dashboard", "--connect", "tls/router:7447"]
    environment:
      NEEDLEGUIDE_SCENARIO: paper-exp1
      NEEDLEGUIDE_ZENOH_CONFIG: /secrets/dashboard.json5
      NEEDLEGUIDE_DASHBOARD_PORT: "8080"
    env_file: [./secrets/dashboard.env]  # NEEDLEGUIDE_DASHBOARD_SECRET, the same in api (app/dashboard/gate.py)
    volumes: ["./secrets:/secrets:ro"]
    ports: ["127.0.0.1:8470:8470"]  # the front door's port: api runs in this container's network namespace
  api:
    <<: *service
    command: ["service", "api", "--connect", "tls/router:7447"]
    network_mode: "service:dashboard"  # reaches viser on 127.0.0.1:8080; nothing else can
    depends_on: [router, dashboard]
    environment:
      NEEDLEGUIDE_SCENARIO: paper-exp1
      NEEDLEGUIDE_ZENOH_CONFIG: /secrets/api.json5
      NEEDLEGUIDE_DASHBOARD_PORT: "8080"
      NEEDLEGUIDE_API_HOST: 0.0.0.0  # inside the namespace; published on the host's 127.0.0.1 only (above)
      NEEDLEGUIDE_API_PORT: "8470"
      NEEDLEGUIDE_API_DATABASE_URL: sqlite:////records/needleguide.sqlite3
      NEEDLEGUIDE_API_RECORDINGS_DIR: /recordings
    # NEEDLEGUIDE_API_TOKENS (token -> role, user), NEEDLEGUIDE_API_ALLOWED_ORIGINS; the dashboard's secret
    env_file: [./secrets/api.env, ./secrets/dashboard.env]
    volumes: ["./secrets:/secrets:ro", "records:/records", "recordings:/recordings:ro"]
volumes:
  records: {}
  recordings: {}
