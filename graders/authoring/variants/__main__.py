"""`python -m graders.authoring.variants [EX ...]`: the kill matrix (see __init__.py)."""

import sys

from graders.authoring.variants import main

sys.exit(main())
