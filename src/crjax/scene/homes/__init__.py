"""The pieces of the procedural home generator; `crjax.scene.procedural` puts them together
and is the public entry point (`generate_home`, `procedural_scene`).

- `style`: the splits' seed ranges and the home presets (`HomeStyle`, `PRESETS`);
- `geometry`: integer cell rectangles and the per-home constants (`HomeContext`);
- `navmask`: the host-side navigable mask (`navigable_cells`);
- `layout`: the records of a generated home (`HomeLayout`, `Room`, `Doorway`, `Furniture`);
- `floor_plan`: footprint partition into rooms and hallways, and the rooms' kinds;
- `doors`: the doorways between rooms (spanning tree plus loops);
- `furniture`: the furniture groups and the programs of each room kind;
- `placement`: placing the groups in a room under the connectivity rules;
- `paint`: the height and material arrays, furniture drawing and the safety net.

Every module draws from the home's one `numpy.random.Generator` (`HomeContext.rng`) in a
fixed order, so a seed gives the same home whatever the module layout.
"""
