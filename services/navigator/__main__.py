"""``python -m services.navigator``: run the navigator service (see services/navigator/shell.py)."""

import sys

from services.navigator.shell import main

if __name__ == "__main__":
    sys.exit(main())
