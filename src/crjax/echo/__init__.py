"""Sound: what the agent hears of the room, from a scene and a pose (beside `render/`,
which gives what it sees).

- `trace`: rays in three dimensions through a heightfield scene, to the first surface.
"""
