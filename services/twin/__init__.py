"""Twin: the MILAbot v2 model, kinematics, locomotion, stance A* and placements (Chapter 4). No
process yet.
"""
