"""Pure-Python device layouts (no gmsh)."""
