"""A headless MuJoCo twin of the UR cell, driven by the ``ur`` skill library."""
