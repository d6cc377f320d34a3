"""`python -m asbuilt.vlm_broker` runs the broker."""

import sys

from .main import main

sys.exit(main())
