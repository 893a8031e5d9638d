"""`python -m fitkoch`: the command line (see `fitkoch._cli`)."""

import sys

from fitkoch._cli import main

if __name__ == "__main__":  # not when a worker process imports this module (spawn)
    sys.exit(main())
