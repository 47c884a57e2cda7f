"""`python -m crjax.bench` runs the whole benchmark table (`crjax.bench.suite`)."""
import sys

from crjax.bench.suite import main

sys.exit(main())
