"""The finite element side (DOLFINx): external operator, SNES solve, specimens, meshes, output."""
