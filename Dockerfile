# Orbit Teleop in a container, installed exactly as the README does (make + the pinned lock file).
FROM python:3.11-slim-bookworm
RUN apt-get update && apt-get install -y --no-install-recommends make && rm -rf /var/lib/apt/lists/*
WORKDIR /opt/orbit-teleop
COPY . .
RUN make .venv/.installed
ENV PATH=/opt/orbit-teleop/.venv/bin:$PATH
EXPOSE 8080
# The browser app (`serve`) comes with the UI; until then the container runs the default scenario headless.
CMD ["orbit-teleop", "run", "scenarios/g1_yaw_90.toml", "--out", "/tmp/run"]
