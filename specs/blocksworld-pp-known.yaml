# The BlocksWorld++ curriculum in PyBullet, planned with the known reference domain:
# Fast Downward plans each task's ground-truth problem, the simulated Franka Panda
# carries the plan out, and the goal checker reads the simulated state.
#   climb-cli compose specs/blocksworld-pp-known.yaml
# Frames: a PNG per action and an animated GIF per task (one frame per action, after the
# reset frame) in <run dir>/frames/<task id>/ (or set frames_dir); frames: false skips them.
name: blocksworld-pp-known
suite: {backend: blocksworld-pp, seed: 0}
environment:
  backend: pybullet
  render: false      # true puts the 640x480 top-down camera image in every observation (AprilTag perception)
  frames: true       # PNG frames per action and an episode GIF
skills: panda
planner: {backend: fast-downward, timeout_s: 60}
domain: ground-truth
perception: ground-truth
