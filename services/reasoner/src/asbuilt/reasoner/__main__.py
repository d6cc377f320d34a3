"""`python -m asbuilt.reasoner` runs the reasoner service."""

import sys

from .main import main

sys.exit(main())
