"""Camera perception for CLIMB: block poses from AprilTag 36h11 tags on their top faces.

``climb_apriltag.perception.AprilTagPerception`` is the component (registered as
``apriltag``); ``climb_apriltag.testing`` builds small rendered PyBullet scenes of
tagged blocks for tests, benchmarks and docs.
"""
