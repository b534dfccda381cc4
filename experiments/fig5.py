"""Runs `jaxcur-fig5` (jaxcur.apps.fig5) from a checkout."""

import sys

from jaxcur.apps.fig5 import main

if __name__ == "__main__":
    sys.exit(main())
