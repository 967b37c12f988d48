"""Fast Downward for CLIMB, reached through unified-planning (``up-fast-downward``)."""
