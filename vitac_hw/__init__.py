"""vitac-hw: design kit and calibration toolkit for 3D-ViTac-style piezoresistive tactile pads."""

__version__ = "0.1.0"
