"""Voxeliser: mesh to occupied cells at 75 mm (§2.1.1) and the benchmark structures of Table D.3."""
