# The BlocksWorld++ curriculum in PyBullet with the known reference domain, perceived by
# camera: every observation carries the 640x480 top-down TinyRenderer image, and the
# `apriltag` perception reads the blocks' poses from the AprilTags on their top faces
# (OpenCV), with the image's own intrinsics and extrinsics. The planner gets the task's
# ground-truth problem; the goal checker reads the simulated state.
#   climb-cli compose specs/blocksworld-pp-known-apriltag.yaml --task basic-stack-3
# Needs the climb-apriltag plugin (pip install -e plugins/climb-apriltag).
name: blocksworld-pp-known-apriltag
suite: {backend: blocksworld-pp, seed: 0}
environment:
  backend: pybullet
  render: true       # the top-down camera image in every observation
  frames: true       # PNG frames per action and an episode GIF in <run dir>/frames/<task id>/
skills: panda
planner: {backend: fast-downward, timeout_s: 60}
domain: ground-truth
perception: apriltag   # the world prints each tag with its top along the block's +y, as apriltag assumes
