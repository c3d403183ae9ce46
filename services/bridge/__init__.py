"""Bridge: the hardware link to the robot (§5.3.2): named macros generated from the twin's clip
library, joints, pause and resume, dry run, acknowledgements and heartbeats (§7.1), and a robot
emulator that speaks the same protocol over a real WebSocket.
"""
