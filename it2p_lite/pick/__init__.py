"""Baxter picks the block (lesson 08, ``notebooks/08_pixel_to_pick.ipynb``).

Modules: ``kinematics`` (the camera model, inverse kinematics, the pick trajectory) ·
``server`` (the meshcat server's life) · ``scene`` (drawing, playback, snapshots).
"""
