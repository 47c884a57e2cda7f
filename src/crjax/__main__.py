"""`python -m crjax ...`: the command line (`crjax.cli`)."""
import sys

from .cli import main

if __name__ == "__main__":
    sys.exit(main())
