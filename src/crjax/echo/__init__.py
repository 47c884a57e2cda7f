"""Sound: what the agent hears of the room, from a scene and a pose (beside `render/`,
which gives what it sees). Geometric acoustics on the heightfield's surfaces, one stage
per module:

- `signal`: the echo settings (`EchoConfig`) and the emitted chirp.
- `trace`: rays in three dimensions through a heightfield scene, to the first surface.
- `specular`: the specular reflections to a given order, as image sources found by rays
  and checked path by path (visibility included).
- `bands`: what depends on frequency, in octave bands: the materials' absorption (a
  table with its source), the air's, the head's shadow at each ear.
- `response`: the binaural impulse response at a pose, the chirp's recording and its
  log-magnitude spectrogram.
- `diffuse`: stochastic ray tracing of sound energy (the diffuse tail, in bands) and
  the reverberation time it decays at (T30).
- `features`: what the echo models hear, the binaural spectrogram at a pose, computed on
  the fly from scene and pose as frames are (datasets store no sound).
"""
