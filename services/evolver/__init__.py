"""Evolver: support material (simple columns, tree supports, §3.2.1) over the bus."""
