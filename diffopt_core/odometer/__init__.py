"""The body odometer: from a window of camera-independent local pose, per-frame foot contacts, root velocity in
the heading frame, root height and yaw rate (WHAM / GVHMR in spirit, trained here on the project's mocap).

`load_default_odometer()` returns the shipped model (None when no checkpoint is installed); `predict` runs it on
world-oriented joints at any frame rate. MODEL_CARD.md says how the checkpoint was made.
"""

from diffopt_core.odometer.model import (BodyOdometer, OdometerOutput, load_default_odometer, load_named_odometer,
                                          load_odometer, save_odometer)

__all__ = ["BodyOdometer", "OdometerOutput", "load_default_odometer", "load_named_odometer", "load_odometer", "save_odometer"]
