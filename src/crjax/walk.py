"""`crjax.walk` is `crjax.sim.walk` (the noisy random walks): importing this module
puts that one in its place, so `import crjax.walk` and `from crjax import walk` give the
same module object as `import crjax.sim.walk`."""
import sys

from crjax.sim import walk as _walk

sys.modules[__name__] = _walk
