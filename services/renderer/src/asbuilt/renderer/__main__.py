"""`python -m asbuilt.renderer` runs the renderer service."""

import sys

from .main import main

sys.exit(main())
