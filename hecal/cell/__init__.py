"""The cell model: world files, robot and camera models, UR and pan-tilt kinematics, reach checks, speed limits."""
