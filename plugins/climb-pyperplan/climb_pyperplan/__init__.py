"""pyperplan for CLIMB, reached through unified-planning (``up-pyperplan``)."""
