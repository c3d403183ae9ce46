"""The fleet: many robots and many structures on one site (§5.1): handoffs, village scenes."""
