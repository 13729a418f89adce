"""Meshes and what is measured on them directly: loading, cleaning, parts, neighbours, triangles, rigid fits."""
