"""The rendering stage: cameras, shading, the numpy ray caster, sprites and the process's view cache."""
