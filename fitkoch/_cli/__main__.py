"""`python -m fitkoch._cli`: the command line (as `python -m fitkoch`)."""

import sys

from fitkoch._cli import main

sys.exit(main())
