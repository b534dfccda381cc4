"""Runs `jaxcur-aggregate` (jaxcur.apps.aggregate) from a checkout."""

import sys

from jaxcur.apps.aggregate import main

if __name__ == "__main__":
    sys.exit(main())
