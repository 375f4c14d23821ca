"""``python -m services.camera_sim``: run the simulator service (see services/camera_sim/shell.py)."""

import sys

from services.camera_sim.shell import main

if __name__ == "__main__":
    sys.exit(main())
