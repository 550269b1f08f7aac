# wallfollow on Docker Compose: a zenoh router and one container per service, all clients of it.
#
#   docker compose --profile sim up --build        # simulator
#   docker compose --profile car up --build        # a real ROS 2 car (set WF_CAR_CONNECT / params below)
#   docker compose --profile replay up --build     # a real recording (put it in ./recordings)
#
# Every service is a zenoh client of `router` (WF_ZENOH_MODE=client, WF_CONNECT=tcp/router:7447), so
# containers may run on different hosts as long as they reach the router. The same topology runs
# without Docker as plain processes: `wallfollow up --router`.
name: wallfollow

x-wallfollow: &wallfollow
  image: wallfollow:latest
  build: .
  restart: unless-stopped
  depends_on: [router]
  environment: &wf-env
    WF_ZENOH_MODE: client
    WF_CONNECT: tcp/router:7447
    WF_CAR: car0
  stop_signal: SIGINT
  stop_grace_period: 5s

services:
  router:
    # zenohd, the same release as the eclipse-zenoh wheel the configs in deploy/zenoh were checked
    # with (services accept any 1.x: eclipse-zenoh>=1.4,<2 in pyproject.toml).
    image: eclipse/zenoh:1.10.2
    # Secured (see SECURITY.md): mount deploy/zenoh and start zenohd with a config, e.g.
    #   volumes: ["./deploy/zenoh:/etc/zenoh:ro"]
    #   command: ["-c", "/etc/zenoh/router-tls.json5"]
    # and give each service WF_ZENOH_CONFIG plus its WF_ZENOH_USER / WF_ZENOH_PASSWORD.
    restart: unless-stopped
    ports:
      - "7447:7447"   # other hosts (a laptop dashboard, the car) connect here

  sim_bridge:
    <<: *wallfollow
    profiles: [sim]
    command: ["service", "sim_bridge"]

  car_bridge:
    <<: *wallfollow
    profiles: [car]
    command: ["service", "car_bridge"]
    environment:
      <<: *wf-env
      # backend rmw_zenoh (ROS 2 on zenoh) or ros2dds (zenoh-bridge-ros2dds); the car's router.
      WF_PARAMS: '{"car_bridge": {"backend": "rmw_zenoh", "car_connect": ["tcp/car.local:7447"], "drive_topic": "/vesc/low_level/input/navigation"}}'

  replay_bridge:
    <<: *wallfollow
    profiles: [replay]
    command: ["service", "replay_bridge"]
    volumes:
      - ./recordings:/recordings:ro
    environment:
      <<: *wf-env
      WF_PARAMS: '{"replay_bridge": {"source": "/recordings/aces-corrected.log.gz"}}'

  perception:
    <<: *wallfollow
    command: ["service", "perception"]

  controller:
    <<: *wallfollow
    command: ["service", "controller"]

  safety:
    <<: *wallfollow
    command: ["service", "safety"]

  mux:
    <<: *wallfollow
    command: ["service", "mux"]

  dashboard:
    <<: *wallfollow
    command: ["service", "dashboard"]
    ports:
      - "8080:8080"
    environment:
      <<: *wf-env
      WF_PARAMS: '{"dashboard": {"host": "0.0.0.0", "port": 8080}}'
