# wallfollow on Docker Compose: a secured zenoh router and one container per service, all clients of it.
#
#   docker compose --profile sim up --build        # simulator
#   docker compose --profile car up --build        # a real ROS 2 car (set WF_CAR_CONNECT / params below)
#   docker compose --profile replay up --build     # a real recording (put it in ./recordings)
#
# Secure by default (SECURITY.md): on first start `security-init` runs `wallfollow security init`
# into the `zenoh-secrets` volume (random passwords, a throwaway CA and router certificate, every
# config; an existing volume is kept as it is), and nothing secret is in this repository. The
# router runs deploy's `router-secure` config: TLS only, a login per user, the access-control list.
# Every service logs in as itself (WF_ZENOH_USER = its name) with its password read from its 0600
# file (WF_ZENOH_PASSWORD_FILE), never from the environment. The dashboard is published on the
# Docker host's loopback only: reach it with `ssh -L 8080:127.0.0.1:8080 HOST`.
# Other hosts (the car, a laptop) reach the router on 7447 over TLS with a login: give the router
# certificate their name for it with WF_ROUTER_SAN=<ip or name> before the first start, copy
# tls/ca.pem and credentials/<user>.env from the volume to them (SECURITY.md, "Deploying").
# The open topology (no login) is for a laptop only: `wallfollow up`, on 127.0.0.1.
name: wallfollow

x-wallfollow: &wallfollow
  image: wallfollow:latest
  build: .
  restart: unless-stopped
  depends_on: [router]
  volumes: &wf-volumes
    - zenoh-secrets:/etc/wallfollow/zenoh:ro
  environment: &wf-env
    WF_ZENOH_MODE: client
    WF_CONNECT: tls/router:7447
    WF_ZENOH_CONFIG: /etc/wallfollow/zenoh/client-tls.json5
    WF_CAR: car0
  stop_signal: SIGINT
  stop_grace_period: 5s

services:
  security-init:
    # First start only: credentials, certificates and configs into the volume (kept afterwards).
    image: wallfollow:latest
    build: .
    command: ["security", "init", "/etc/wallfollow/zenoh", "--host", "router", "--san", "${WF_ROUTER_SAN:-localhost}", "--keep-existing"]
    volumes:
      - zenoh-secrets:/etc/wallfollow/zenoh
    restart: "no"

  router:
    # zenohd, the same release as the eclipse-zenoh wheel the configs were checked with (services
    # accept any 1.x: eclipse-zenoh>=1.4,<2 in pyproject.toml). It listens on tls/router:7447, the
    # container's own address on the compose network, as router-secure.json5 says.
    image: eclipse/zenoh:1.10.2
    command: ["-c", "/etc/wallfollow/zenoh/router-secure.json5"]
    depends_on:
      security-init:
        condition: service_completed_successfully
    volumes:
      - zenoh-secrets:/etc/wallfollow/zenoh:ro
    restart: unless-stopped
    ports:
      - "7447:7447"   # TLS + login + access-control list only; the car and other hosts connect here

  sim_bridge:
    <<: *wallfollow
    profiles: [sim]
    command: ["service", "sim_bridge"]
    environment:
      <<: *wf-env
      WF_ZENOH_USER: sim_bridge
      WF_ZENOH_PASSWORD_FILE: /etc/wallfollow/zenoh/credentials/sim_bridge.env

  car_bridge:
    <<: *wallfollow
    profiles: [car]
    command: ["service", "car_bridge"]
    environment:
      <<: *wf-env
      WF_ZENOH_USER: car_bridge
      WF_ZENOH_PASSWORD_FILE: /etc/wallfollow/zenoh/credentials/car_bridge.env
      # backend rmw_zenoh (ROS 2 on zenoh) or ros2dds (zenoh-bridge-ros2dds); the car's router.
      WF_PARAMS: '{"car_bridge": {"backend": "rmw_zenoh", "car_connect": ["tcp/car.local:7447"], "drive_topic": "/vesc/low_level/input/navigation"}}'

  replay_bridge:
    <<: *wallfollow
    profiles: [replay]
    command: ["service", "replay_bridge"]
    volumes:
      - zenoh-secrets:/etc/wallfollow/zenoh:ro
      - ./recordings:/recordings:ro
    environment:
      <<: *wf-env
      WF_ZENOH_USER: replay_bridge
      WF_ZENOH_PASSWORD_FILE: /etc/wallfollow/zenoh/credentials/replay_bridge.env
      WF_PARAMS: '{"replay_bridge": {"source": "/recordings/aces-corrected.log.gz"}}'

  perception:
    <<: *wallfollow
    command: ["service", "perception"]
    environment:
      <<: *wf-env
      WF_ZENOH_USER: perception
      WF_ZENOH_PASSWORD_FILE: /etc/wallfollow/zenoh/credentials/perception.env

  controller:
    <<: *wallfollow
    command: ["service", "controller"]
    environment:
      <<: *wf-env
      WF_ZENOH_USER: controller
      WF_ZENOH_PASSWORD_FILE: /etc/wallfollow/zenoh/credentials/controller.env

  safety:
    <<: *wallfollow
    command: ["service", "safety"]
    environment:
      <<: *wf-env
      WF_ZENOH_USER: safety
      WF_ZENOH_PASSWORD_FILE: /etc/wallfollow/zenoh/credentials/safety.env

  recovery:
    <<: *wallfollow
    command: ["service", "recovery"]
    environment:
      <<: *wf-env
      WF_ZENOH_USER: recovery
      WF_ZENOH_PASSWORD_FILE: /etc/wallfollow/zenoh/credentials/recovery.env

  mux:
    <<: *wallfollow
    command: ["service", "mux"]
    volumes:
      - zenoh-secrets:/etc/wallfollow/zenoh:ro
      - mux-state:/var/lib/wallfollow   # the e-stop latch survives a restart
    environment:
      <<: *wf-env
      WF_ZENOH_USER: mux
      WF_ZENOH_PASSWORD_FILE: /etc/wallfollow/zenoh/credentials/mux.env
      WF_STATE_DIR: /var/lib/wallfollow

  dashboard:
    <<: *wallfollow
    command: ["service", "dashboard"]
    ports:
      - "127.0.0.1:8080:8080"   # the Docker host's loopback only (binding 0.0.0.0 is inside the container)
    environment:
      <<: *wf-env
      WF_ZENOH_USER: dashboard
      WF_ZENOH_PASSWORD_FILE: /etc/wallfollow/zenoh/credentials/dashboard.env
      WF_PARAMS: '{"dashboard": {"host": "0.0.0.0", "port": 8080}}'
      WF_RECORD_DIR: /var/lib/wallfollow/recordings
    volumes:
      - zenoh-secrets:/etc/wallfollow/zenoh:ro
      - recordings:/var/lib/wallfollow/recordings   # recordings made from the page outlive the container

volumes:
  zenoh-secrets: {}
  mux-state: {}
  recordings: {}
