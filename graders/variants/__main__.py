"""`python -m graders.variants [EX ...]`: the kill matrix (see graders/variants/__init__.py)."""

import sys

from graders.variants import main

sys.exit(main())
