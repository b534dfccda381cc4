"""Runs `jaxcur-figures` (jaxcur.apps.figures) from a checkout."""

import sys

from jaxcur.apps.figures import main

if __name__ == "__main__":
    sys.exit(main())
