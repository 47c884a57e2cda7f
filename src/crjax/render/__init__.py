"""A 2.5D column ray caster for heightfield scenes: RGB, z-depth and floor maps.

`make_renderer(camera)` returns a pure `render_fn(scene, pose) -> RenderOutput` that
jit-compiles once per image shape and vmaps over poses and scenes. Its cost grows with
image width x (image height + march length), not with pixels x march steps, and not with
the number of triangles. Pixels whose ray hits nothing within the march or the grid (or
only beyond `max_depth`) get depth `max_depth`, floor False and black. Outside the grid
there is nothing (as in `scene.export.to_mesh`); `make_scene` seals the border, so rays
normally end on it.

The stages, one module each:

- `rays`: camera rays and the vertical planes they are marched in.
- `plan`: `RenderPlan`, the static constants of one renderer.
- `march`: the closed-form march of each plane through the grid and the per-pixel
  first-blocker search.
- `hit`: each pixel's hit on the found cell (exact at pitch 0, slab tests of the two
  bracketing planes' cells otherwise), the ceiling, the hit class.
- `textures`, `shade`: procedural material textures, light and colour.
- `renderer`: `RenderOutput`, `make_renderer` (the stages in order) and its chunked vmap.
- `cache`: the one renderer cache (`cached_renderer`, `jitted_renderer`) and `render`.
- `xla`: in-bounds gathers and the materialisation barrier the stages use on XLA:CPU.
"""
from .cache import cached_renderer, jitted_renderer, render
from .plan import DEFAULT_MARCH_CELLS, RenderPlan, make_plan
from .rays import PLANE_OVERSAMPLE, ray_directions
from .renderer import RenderOutput, make_renderer

__all__ = ["DEFAULT_MARCH_CELLS", "PLANE_OVERSAMPLE", "RenderOutput", "RenderPlan",
           "cached_renderer", "jitted_renderer", "make_plan", "make_renderer",
           "ray_directions", "render"]
