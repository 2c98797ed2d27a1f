"""The bundled LQR autopilot (talks to the plant only over MAVLink)."""
