"""Evolver: supports (§3.2.1), target repair (§3.4, Algorithm 1), probe builds. No process yet."""
