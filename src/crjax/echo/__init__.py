"""Sound: what the agent hears of the room, from a scene and a pose (beside `render/`,
which gives what it sees). Geometric acoustics on the heightfield's surfaces, one stage
per module:

- `signal`: the echo settings (`EchoConfig`) and the emitted chirp.
- `trace`: rays in three dimensions through a heightfield scene, to the first surface.
- `specular`: the specular reflections to a given order, as image sources found by rays
  and checked path by path (visibility included).
"""
