# The compose demo with the secure profile (deploy/secure/README.md): Zenoh TLS with mutual
# authentication and Zenoh's access control. Standalone, not an override of
# docker-compose.yml: every service's command, volumes and dependencies differ.
#
#   docker compose -f deploy/docker-compose.secure.yml up --build --abort-on-container-exit \
#       --exit-code-from world world robot1 robot2 robot3 robot4 robot5
#
# Name the six services: compose then watches only them (pki and router start as their
# dependencies), so the one-shot pki finishing does not abort the run; the world's exit
# ends it and gives its exit code (0: the mission succeeded). SCENARIO=open-field for a quick one.
#
# - pki (one-shot, no network): makes (or reuses) the CA in the `pki` volume, issues one
#   certificate per process and writes one folder per process -- its key, its certificate, the
#   CA certificate, its zenoh config -- each into that process's own volume. The CA key stays
#   in `pki`, which no other service mounts; a service mounts only its own folder, read-only,
#   at the path pki wrote it (/certs/<name>), so the paths in its config are valid there.
# - router: the only Zenoh router, TLS only (tls/router:7447), mTLS, the ACL; healthy once
#   it accepts connections.
# - world, robot1..robot5: TLS clients of the router, one certificate each (CN world,
#   robot-N), started once pki has completed successfully and the router is healthy.
# - monitor (profile "monitor", read-only): docker compose -f deploy/docker-compose.secure.yml
#   run --rm --no-deps monitor, while a mission runs.
# tests/lan/test_compose.py validates this file and runs these commands as written, one
# network namespace per service, and checks that the ACL is in force.

x-swarm: &swarm
  image: swarm-formation:latest
  build: {context: .., dockerfile: deploy/Dockerfile}
  environment:
    PYTHONUNBUFFERED: "1"
    # zenoh TCP links linger 10 s on close; more receive threads keep traffic flowing when
    # a link dies (docs/deployment.md).
    ZENOH_RUNTIME: "(rx: (worker_threads: 4))"
  init: true
  stop_signal: SIGTERM

x-client-deps: &client-deps
  pki: {condition: service_completed_successfully}
  router: {condition: service_healthy}

services:
  pki:
    <<: *swarm
    command: [python, -m, launcher.secure, bundles, --certs, /pki, --out, /certs,
              --robots, "1-5", --router, "router:7447"]
    network_mode: none  # it needs none: the CA never faces a network
    volumes:
      - pki:/pki
      - certs-router:/certs/router
      - certs-world:/certs/world
      - certs-robot1:/certs/robot-1
      - certs-robot2:/certs/robot-2
      - certs-robot3:/certs/robot-3
      - certs-robot4:/certs/robot-4
      - certs-robot5:/certs/robot-5
      - certs-monitor:/certs/monitor

  router:
    <<: *swarm
    networks: [swarmnet]
    command: [python, -m, launcher.secure, router, /certs/router/router.json5]
    volumes: [certs-router:/certs/router:ro]
    depends_on:
      pki: {condition: service_completed_successfully}
    healthcheck:
      test: [CMD, bash, -c, "exec 3<>/dev/tcp/router/7447"]
      interval: 1s
      timeout: 3s
      retries: 30

  world:
    <<: *swarm
    networks: [swarmnet]
    command:
      - swarm
      - world
      - --scenario
      - ${SCENARIO:-paper-fig16}
      - --out
      - /runs/${SCENARIO:-paper-fig16}
      - --zenoh-config
      - /certs/world/world.json5
      - --startup-timeout
      - "120"
    volumes: [runs:/runs, certs-world:/certs/world:ro]
    depends_on: *client-deps

  robot1:
    <<: *swarm
    networks: [swarmnet]
    command: [swarm, robot, --nrid, "1", --zenoh-config, /certs/robot-1/robot-1.json5,
              --mission-timeout, "120"]
    volumes: [certs-robot1:/certs/robot-1:ro]
    depends_on: *client-deps

  robot2:
    <<: *swarm
    networks: [swarmnet]
    command: [swarm, robot, --nrid, "2", --zenoh-config, /certs/robot-2/robot-2.json5,
              --mission-timeout, "120"]
    volumes: [certs-robot2:/certs/robot-2:ro]
    depends_on: *client-deps

  robot3:
    <<: *swarm
    networks: [swarmnet]
    command: [swarm, robot, --nrid, "3", --zenoh-config, /certs/robot-3/robot-3.json5,
              --mission-timeout, "120"]
    volumes: [certs-robot3:/certs/robot-3:ro]
    depends_on: *client-deps

  robot4:
    <<: *swarm
    networks: [swarmnet]
    command: [swarm, robot, --nrid, "4", --zenoh-config, /certs/robot-4/robot-4.json5,
              --mission-timeout, "120"]
    volumes: [certs-robot4:/certs/robot-4:ro]
    depends_on: *client-deps

  robot5:
    <<: *swarm
    networks: [swarmnet]
    command: [swarm, robot, --nrid, "5", --zenoh-config, /certs/robot-5/robot-5.json5,
              --mission-timeout, "120"]
    volumes: [certs-robot5:/certs/robot-5:ro]
    depends_on: *client-deps

  monitor:
    <<: *swarm
    networks: [swarmnet]
    command: [swarm, monitor, --zenoh-config, /certs/monitor/monitor.json5]
    volumes: [certs-monitor:/certs/monitor:ro]
    depends_on: *client-deps
    profiles: [monitor]

networks:
  swarmnet: {}

volumes:
  runs: {}
  pki: {}
  certs-router: {}
  certs-world: {}
  certs-robot1: {}
  certs-robot2: {}
  certs-robot3: {}
  certs-robot4: {}
  certs-robot5: {}
  certs-monitor: {}
