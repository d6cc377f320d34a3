"""`python -m asbuilt.gateway` runs the gateway service."""

import sys

from .main import main

sys.exit(main())
