"""The pybullet digital twin of the paper's test room, with automatic ground truth.

The room (floor, 5×4 m carpet, walls) is made of planes and is ray-cast analytically with numpy
and OpenCV (exact for planes, a few ms a frame); the objects (car, distractors) are rendered by
pybullet and composited by depth. See :mod:`nser.sim.twin`.
"""
