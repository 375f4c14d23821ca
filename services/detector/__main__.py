"""``python -m services.detector``: run the detector service (same as ``mavline detector``)."""

import sys

from services.detector.shell import main

if __name__ == "__main__":
    sys.exit(main())
