"""A second renderer (Blender Cycles) for held-out frames the twin did not make."""
