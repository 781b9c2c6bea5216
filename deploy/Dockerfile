# The swarm runtime in one image: every compose service (world, robot1..robot5; with
# docker-compose.secure.yml also pki, router, monitor) runs one process from it. Build
# context: the repository root.
#   docker build -f deploy/Dockerfile -t swarm-formation .
FROM python:3.12-slim

ENV PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1

WORKDIR /app
# Only what the package needs (pyproject.toml names README.md as its readme; setup.py builds
# the optional C kernels).
COPY pyproject.toml setup.py README.md ./
COPY swarm ./swarm
COPY agents ./agents
COPY sim_world ./sim_world
COPY launcher ./launcher
COPY deploy ./deploy
# A C compiler for the kernels (without one they are left out and numpy does their work,
# slower); it goes once they are built.
RUN apt-get update && apt-get install -y --no-install-recommends gcc libc6-dev \
    && rm -rf /var/lib/apt/lists/*
# The `secure` extra (cryptography) lets the pki service of docker-compose.secure.yml make
# certificates without relying on an openssl command in the image.
RUN pip install ".[secure]" && swarm scenarios >/dev/null \
    && python -c "from launcher.secure import certificate_backend as b; assert b() == 'cryptography'" \
    && python -c "import sim_world._lidar_kernel, sim_world._physics_kernel, agents._avoidance_kernel, swarm._perception_kernel, swarm._wire_kernel" \
    && apt-get purge -y --auto-remove gcc libc6-dev

# Run folders go to the /runs volume (see docker-compose.yml).
VOLUME ["/runs"]
CMD ["swarm", "--help"]
