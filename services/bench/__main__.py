"""``python -m services.bench``: run the benchmark suite (same as ``mavline bench``)."""

import sys

from services.bench.suite import main

if __name__ == "__main__":
    sys.exit(main())
