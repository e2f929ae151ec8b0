# Orbit Teleop in a container, installed exactly as the README does (make + the pinned lock file).
FROM python:3.11-slim-bookworm
# make and g++ for the install (the compiled core); Mesa EGL (llvmpipe) for the rendered head camera of the dynamic simulation.
RUN apt-get update && apt-get install -y --no-install-recommends make g++ libegl1 libegl-mesa0 libgl1-mesa-dri \
    && rm -rf /var/lib/apt/lists/*
WORKDIR /opt/orbit-teleop
COPY . .
RUN make .venv/.installed
ENV PATH=/opt/orbit-teleop/.venv/bin:$PATH
EXPOSE 8080
# Inside a container the app listens on every interface, to be reachable through the published port, and so asks
# for a token: give it in the environment (a command line shows in `docker inspect`), or read the random one the
# log prints. `docker stop` sends SIGTERM: the open recording is closed with its index well within its 10 s.
#   docker run -p 8080:8080 -e ORBIT_TELEOP_TOKEN=<at least 16 characters> -v $PWD/sessions:/opt/orbit-teleop/sessions \
#     orbit-teleop
# then open http://localhost:8080/?token=<the token>
CMD ["orbit-teleop", "serve", "--host", "0.0.0.0", "--port", "8080"]
