"""Runs `jaxcur-fake-so101` (jaxcur.apps.fake_so101) from a checkout."""

import sys

from jaxcur.apps.fake_so101 import main

if __name__ == "__main__":
    sys.exit(main())
