"""`python -m payload` is the same as the `payload` console script."""

import sys

from payload.cli import main

sys.exit(main())
