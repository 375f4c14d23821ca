"""``python -m services.monitor``: run the monitor service (see services/monitor/shell.py)."""

import sys

from services.monitor.shell import main

if __name__ == "__main__":
    sys.exit(main())
