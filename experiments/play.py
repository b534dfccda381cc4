"""Runs `jaxcur-play` (jaxcur.apps.play) from a checkout."""

import sys

from jaxcur.apps.play import main

if __name__ == "__main__":
    sys.exit(main())
