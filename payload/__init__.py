"""payload: onboard landing-site identification (camera -> U-Net -> E1/E2 -> MAVLink LANDING_TARGET)."""

__version__ = "0.1.0"
