"""Matching two meshes: the options, the pipeline's stages, the routes for large and multi-part meshes, the result."""
