"""Evolver: supports (§3.2.1), target repair (§3.4, Algorithm 1) and probe builds. No process yet."""
