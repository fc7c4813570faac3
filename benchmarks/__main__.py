"""``python -m benchmarks [--quick] …``: the same as ``eqscan bench`` (:mod:`eqscan.bench`)."""

import sys

from eqscan.bench.__main__ import main

if __name__ == "__main__":
    sys.exit(main())
