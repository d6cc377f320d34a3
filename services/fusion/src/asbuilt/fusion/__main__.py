"""`python -m asbuilt.fusion` runs the fusion service."""

import sys

from .main import main

sys.exit(main())
