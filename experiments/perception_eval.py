"""Runs `jaxcur-perception-eval` (jaxcur.apps.perception_eval) from a checkout."""

import sys

from jaxcur.apps.perception_eval import main

if __name__ == "__main__":
    sys.exit(main())
