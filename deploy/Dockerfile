# The swarm runtime in one image: every compose service (world, robot1..robot5) runs one
# `swarm` process from it. Build context: the repository root.
#   docker build -f deploy/Dockerfile -t swarm-formation .
FROM python:3.12-slim

ENV PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1

WORKDIR /app
# Only what the package needs (pyproject.toml names README.md as its readme).
COPY pyproject.toml README.md ./
COPY swarm ./swarm
COPY agents ./agents
COPY sim_world ./sim_world
COPY launcher ./launcher
COPY deploy ./deploy
RUN pip install . && swarm scenarios >/dev/null

# Run folders go to the /runs volume (see docker-compose.yml).
VOLUME ["/runs"]
CMD ["swarm", "--help"]
