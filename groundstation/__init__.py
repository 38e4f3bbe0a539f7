"""Ground-station joystick app: gamepad -> MAVLink MANUAL_CONTROL, HUD, scripted sessions."""
