"""Fleet: many robots and many structures, climb supports, gated waves, village scenes (§5.1). No
process yet.
"""
