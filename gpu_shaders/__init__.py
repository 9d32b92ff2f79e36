"""GLSL shader families (one per method) and their create-info builders; runtime.py is
the GPU layer they share. Importing a family module needs Blender's gpu module."""
