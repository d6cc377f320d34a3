"""`python -m asbuilt.localiser` runs the localiser service."""

import sys

from .main import main

sys.exit(main())
