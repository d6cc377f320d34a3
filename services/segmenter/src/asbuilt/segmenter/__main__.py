"""`python -m asbuilt.segmenter` runs the segmenter service."""

import sys

from .main import main

sys.exit(main())
