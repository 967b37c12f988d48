"""climb-pybullet: a headless PyBullet world for CLIMB (Franka Panda, AprilTag cubes,
the BlocksWorld++ skills and curriculum). Nothing heavy is imported here."""
