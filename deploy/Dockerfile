# The swarm runtime in one image: every compose service (world, robot1..robot5; with
# docker-compose.secure.yml also pki, router, monitor) runs one process from it. Build
# context: the repository root.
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
# The `secure` extra (cryptography) lets the pki service of docker-compose.secure.yml make
# certificates without relying on an openssl command in the image.
RUN pip install ".[secure]" && swarm scenarios >/dev/null \
    && python -c "from launcher.secure import certificate_backend as b; assert b() == 'cryptography'"

# Run folders go to the /runs volume (see docker-compose.yml).
VOLUME ["/runs"]
CMD ["swarm", "--help"]
