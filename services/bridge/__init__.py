"""Bridge: the hardware link to the robot (§5.3.2): macros, joints, pause and resume. No process
yet.
"""
