"""Runs `jaxcur-bench` (jaxcur.apps.bench) from a checkout."""

import sys

from jaxcur.apps.bench import main

if __name__ == "__main__":
    sys.exit(main())
