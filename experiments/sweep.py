"""Runs `jaxcur-sweep` (jaxcur.apps.sweep) from a checkout."""

import sys

from jaxcur.apps.sweep import main

if __name__ == "__main__":
    sys.exit(main())
