"""`python -m asbuilt.vlm_worker` runs one worker instance."""

import sys

from .main import main

sys.exit(main())
