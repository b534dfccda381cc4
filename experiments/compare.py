"""Runs `jaxcur-compare` (jaxcur.apps.compare) from a checkout."""

import sys

from jaxcur.apps.compare import main

if __name__ == "__main__":
    sys.exit(main())
