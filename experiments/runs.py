"""Runs `jaxcur-runs` (jaxcur.apps.runs) from a checkout."""

import sys

from jaxcur.apps.runs import main

if __name__ == "__main__":
    sys.exit(main())
