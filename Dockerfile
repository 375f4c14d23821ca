# syntax=docker/dockerfile:1
# One image for the four mavline services; compose.yaml picks each container's command
# (`python -m services.<name>`). Python 3.11, as in development, so the same binary wheels are used.

FROM python:3.11-slim-bookworm AS build
ENV PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1
RUN python -m venv /opt/mavline
WORKDIR /src
# The dependencies first, read from pyproject.toml, so that this (large: pybullet, OpenCV) layer is rebuilt only
# when pyproject.toml changes, not on every code change.
COPY pyproject.toml ./
RUN python -c "import tomllib; deps = tomllib.load(open('pyproject.toml', 'rb'))['project']['dependencies']; \
print('\n'.join(deps))" > requirements.txt \
    && /opt/mavline/bin/pip install -r requirements.txt
# Then the project itself, as a regular (not editable) install: the image needs no source tree.
COPY README.md ./
COPY common ./common
COPY services ./services
RUN /opt/mavline/bin/pip install --no-deps .

FROM python:3.11-slim-bookworm
COPY --from=build /opt/mavline /opt/mavline
ENV PATH=/opt/mavline/bin:$PATH \
    PYTHONUNBUFFERED=1 \
    PYTHONDONTWRITEBYTECODE=1
# compose runs the containers as MAVLINE_UID:MAVLINE_GID (default 1000:1000, this user) so that the run folders
# written into the bind-mounted ./runs belong to the host user.
RUN groupadd --gid 1000 mavline && useradd --uid 1000 --gid mavline --create-home --shell /usr/sbin/nologin mavline
WORKDIR /app
# The Zenoh configuration files (compose mounts the repository's over them, read-only) and the run folder.
COPY config/zenoh ./config/zenoh
RUN mkdir runs && chown mavline:mavline runs
USER mavline
CMD ["mavline", "--help"]
