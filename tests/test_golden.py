"""The simulator's behaviour against its version (`crjax.datasets.dataset.SIMULATOR_VERSION`, the
datasets' identity): checksums of a small rollout and a small rendered frame for each
version; and the importer's against its own (`crjax.datasets.own_scenes.IMPORTER_VERSION`):
a checksum of one imported home. A change that makes walks, scenes or frames come out
differently fails here until the version is bumped and its checksums are added; a refactor
passes untouched.

Poses are compared in whole millimetres and milliradians, depth in millimetres and RGB in
steps of 16, so that a last-bit difference of another CPU's floating point does not
count as a change of behaviour (actions and bumps are compared exactly)."""
import hashlib

import jax
import jax.numpy as jnp
import numpy as np

from crjax.config import CameraConfig, WalkConfig
from crjax.datasets.dataset import SIMULATOR_VERSION
from crjax.datasets.own_scenes import IMPORTER_VERSION
from crjax.render import make_renderer
from crjax.scene import procedural, stack_scenes
from crjax.sim.walk import rollout

GOLDEN = {
    1: {"walk": "e07262dc46fc69b5767e10561be1df6779c03f4d918f1b6d647d1766ebffda49",
        "frame": "e500ce813dcb5d8346397706b1d18c01e967b338b05775e098f48d976b07b9b7"},
}


GOLDEN_IMPORT = {
    1: "ab88411e6a569668d5c524d4f090900cc52c83e3c46244a9713baeaa0d20e810",
}


def _digest(*arrays) -> str:
    h = hashlib.sha256()
    for a in arrays:
        a = np.ascontiguousarray(a)
        h.update(str(a.dtype).encode() + str(a.shape).encode() + a.tobytes())
    return h.hexdigest()


def checksums() -> dict:
    scene = procedural.procedural_scene(3, grid=(96, 96), cell=0.05, homes="compact")
    traj = rollout(jax.random.key(7), stack_scenes([scene]),
                   WalkConfig(steps=60, walks_per_scene=3), scene_ids=jnp.asarray([3]))
    pose = np.asarray(traj.pose)
    walk = _digest(np.asarray(traj.action).astype(np.int8), np.asarray(traj.collided),
                   np.round(pose * 1000).astype(np.int64))
    out = make_renderer(CameraConfig(width=32, height=32))(scene, jnp.asarray(pose[0, 0, 30]))
    frame = _digest(np.asarray(out.rgb) // 16, np.round(np.asarray(out.depth) * 1000)
                    .astype(np.int64))
    return {"walk": walk, "frame": frame}


def import_checksum() -> str:
    """One corpus home (tests/home_meshes.py), turned off the lattice, imported at 5 cm."""
    from crjax.scene.mesh import import_mesh
    from home_meshes import corpus

    scene = import_mesh(corpus()["turned"].mesh, cell=0.05)[0]
    return _digest(np.round(np.asarray(scene.height) * 1000).astype(np.int64),
                   np.asarray(scene.material), np.asarray(scene.reachable),
                   np.round(np.asarray(scene.obstacle_dist) * 1000).astype(np.int64),
                   np.round(np.asarray(scene.origin) * 1000).astype(np.int64))


def test_an_import_matches_the_importer_version():
    got = import_checksum()
    assert GOLDEN_IMPORT.get(IMPORTER_VERSION) == got, (
        f"the importer makes something else of a mesh than version {IMPORTER_VERSION}: "
        f"if that is meant, bump crjax.datasets.own_scenes.IMPORTER_VERSION and add "
        f"GOLDEN_IMPORT[...] = {got!r}")


def test_behaviour_matches_the_simulator_version():
    got = checksums()
    assert SIMULATOR_VERSION in GOLDEN, f"add GOLDEN[{SIMULATOR_VERSION}] = {got}"
    assert got == GOLDEN[SIMULATOR_VERSION], (
        f"the simulator behaves differently from version {SIMULATOR_VERSION}: if that is "
        f"meant, bump crjax.datasets.dataset.SIMULATOR_VERSION and add GOLDEN[...] = {got}")


if __name__ == "__main__":  # print the checksums of the current behaviour
    print(checksums(), import_checksum())
