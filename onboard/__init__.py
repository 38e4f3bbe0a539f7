"""Onboard service of the dual-arm tracked robot: model, teleop, safety, planning, motors, link, record."""
