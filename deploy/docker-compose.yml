# Five robots and the world, one `swarm` process per container, on one compose network.
#
#   docker compose -f deploy/docker-compose.yml up --build --abort-on-container-exit --exit-code-from world
#
# runs the paper mission (scenario paper-fig16; SCENARIO=open-field for a quick one) and
# leaves the run folder in the `runs` volume. Multicast does not cross Docker's networking, so
# discovery is explicit: every robot connects to the world's endpoint tcp/world:7447 and gossip
# introduces the robots to each other. Every process listens on its own service name (a
# concrete address), never 0.0.0.0, so no unreachable address is ever advertised.
# The world runs lockstep (deterministic, as fast as the containers allow); add "--realtime"
# to its command for wall-clock pacing (about 250 s of wall clock for paper-fig16).
# tests/lan/test_compose.py validates this file and runs these commands as written, one
# network namespace per service. The same with TLS, mutual authentication and the ACL:
# docker-compose.secure.yml.

services:
  world:
    image: swarm-formation:latest
    build: {context: .., dockerfile: deploy/Dockerfile}
    command:
      - swarm
      - world
      - --scenario
      - ${SCENARIO:-paper-fig16}
      - --out
      - /runs/${SCENARIO:-paper-fig16}
      - --listen
      - tcp/world:7447
      - --no-multicast
      - --lease-ms
      - "1000"
      - --startup-timeout
      - "120"
    environment: &env
      PYTHONUNBUFFERED: "1"
      # zenoh TCP links linger 10 s on close; more receive threads keep traffic flowing when
      # a peer's link dies (docs/deployment.md).
      ZENOH_RUNTIME: "(rx: (worker_threads: 4))"
    networks: [swarmnet]
    volumes:
      - runs:/runs
    init: true
    stop_signal: SIGTERM

  robot1:
    image: swarm-formation:latest
    build: {context: .., dockerfile: deploy/Dockerfile}
    command: [swarm, robot, --nrid, "1", --connect, tcp/world:7447, --listen, tcp/robot1:7447,
              --no-multicast, --lease-ms, "1000", --mission-timeout, "120"]
    environment: *env
    networks: [swarmnet]
    depends_on: [world]
    init: true
    stop_signal: SIGTERM

  robot2:
    image: swarm-formation:latest
    build: {context: .., dockerfile: deploy/Dockerfile}
    command: [swarm, robot, --nrid, "2", --connect, tcp/world:7447, --listen, tcp/robot2:7447,
              --no-multicast, --lease-ms, "1000", --mission-timeout, "120"]
    environment: *env
    networks: [swarmnet]
    depends_on: [world]
    init: true
    stop_signal: SIGTERM

  robot3:
    image: swarm-formation:latest
    build: {context: .., dockerfile: deploy/Dockerfile}
    command: [swarm, robot, --nrid, "3", --connect, tcp/world:7447, --listen, tcp/robot3:7447,
              --no-multicast, --lease-ms, "1000", --mission-timeout, "120"]
    environment: *env
    networks: [swarmnet]
    depends_on: [world]
    init: true
    stop_signal: SIGTERM

  robot4:
    image: swarm-formation:latest
    build: {context: .., dockerfile: deploy/Dockerfile}
    command: [swarm, robot, --nrid, "4", --connect, tcp/world:7447, --listen, tcp/robot4:7447,
              --no-multicast, --lease-ms, "1000", --mission-timeout, "120"]
    environment: *env
    networks: [swarmnet]
    depends_on: [world]
    init: true
    stop_signal: SIGTERM

  robot5:
    image: swarm-formation:latest
    build: {context: .., dockerfile: deploy/Dockerfile}
    command: [swarm, robot, --nrid, "5", --connect, tcp/world:7447, --listen, tcp/robot5:7447,
              --no-multicast, --lease-ms, "1000", --mission-timeout, "120"]
    environment: *env
    networks: [swarmnet]
    depends_on: [world]
    init: true
    stop_signal: SIGTERM

networks:
  swarmnet: {}

volumes:
  runs: {}
