"""Stability: the force-balance LP of §3.1 and Algorithm 2, robot loads (§3.1.5), per-block
verdicts. No process yet.
"""
