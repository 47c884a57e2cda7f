"""crjax: Collision Replay in JAX."""
__version__ = "0.1.0"

from . import config  # noqa: E402,F401
