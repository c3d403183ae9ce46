"""Planner: block patterns (greedy, staggered MIP, §3.2.2) over the bus; sequence planning next."""
