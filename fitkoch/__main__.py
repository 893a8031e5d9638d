"""`python -m fitkoch`: the command line (see `fitkoch._cli`)."""

import sys

from fitkoch._cli import main

sys.exit(main())
