# Stub: the full deployment (Zenoh router, Dockerfile, healthchecks, run folder on the host) is its own issue.
# Each service runs as `python -m services.<name>`; they join over Zenoh peer-to-peer through camera_sim's endpoint.
name: mavline
services:
  camera_sim:
    image: mavline:dev
    command: ["python", "-m", "services.camera_sim", "--listen", "tcp/0.0.0.0:7447", "--world", "env1"]
  detector:
    image: mavline:dev
    command: ["python", "-m", "services.detector", "--connect", "tcp/camera_sim:7447"]
  navigator:
    image: mavline:dev
    command: ["python", "-m", "services.navigator", "--connect", "tcp/camera_sim:7447"]
  monitor:
    image: mavline:dev
    command: ["python", "-m", "services.monitor", "--connect", "tcp/camera_sim:7447", "--world", "env1"]
