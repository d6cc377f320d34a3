"""`python -m asbuilt.orchestrator` runs the orchestrator service."""

import sys

from .main import main

sys.exit(main())
