"""The stage entry points a notebook reaches for: `import crjax.walk`, `from crjax import
walk`, and `crjax.<stage>` on first use, without `import crjax` starting JAX."""
import subprocess
import sys


def test_walk_and_the_stages_import_as_a_notebook_writes_them():
    code = """
import sys
import crjax
assert "jax" not in sys.modules, "import crjax must not start JAX (crjax.hostflags)"
import crjax.walk
import crjax.sim.walk
assert crjax.walk is crjax.sim.walk and sys.modules["crjax.walk"] is crjax.sim.walk
from crjax import walk
assert walk is crjax.sim.walk and callable(walk.rollout)
assert callable(crjax.scene.make_scene) and callable(crjax.render.render)
assert "walk" in dir(crjax) and "datasets" in dir(crjax)
try:
    crjax.nothing
except AttributeError as e:
    assert "no attribute 'nothing'" in str(e)
else:
    raise AssertionError("crjax.nothing")
print("ok")
"""
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0 and r.stdout.strip() == "ok", r.stderr[-3000:]
