"""Simulated hardware: pybullet physics behind CiA 402 drive emulators on a CAN bus."""
