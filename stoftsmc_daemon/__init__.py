"""stoftsmc: discrete-time STO-FTSMC drive controller for 6-DoF arms over CAN."""

__version__ = "0.1.0"
