"""Planner: block patterns (§3.2.2), the masked RL and search sequence planners (§3.3, App. B),
patches. No process yet.
"""
