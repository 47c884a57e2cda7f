"""Scenes: the `Scene` pytree, procedural homes, import/export and ground truth."""
from . import materials
from .core import (
    Scene,
    SceneError,
    centre_clearance,
    clearance_lower_bound,
    distance_at,
    distance_function,
    fit_to_grid,
    index_scene,
    lattice_edt,
    make_scene,
    navigable,
    obstacle_mask,
    obstacle_vertices,
    stack_scenes,
)
from .export import export_glb, to_mesh
from .mesh import from_heightmap, from_mesh, load_mesh

__all__ = ["from_heightmap", "from_mesh", "load_mesh", "export_glb", "to_mesh", "Scene",
           "SceneError", "materials", "make_scene", "fit_to_grid", "stack_scenes", "index_scene",
           "obstacle_mask", "navigable", "distance_function", "distance_at",
           "centre_clearance", "clearance_lower_bound", "lattice_edt", "obstacle_vertices"]
