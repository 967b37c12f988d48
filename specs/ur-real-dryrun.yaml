# The UR arm on the BlocksWorld++ curriculum, in DRY RUN against the in-process fake
# robot (interface: fake): every command the skills make is checked against the
# safety limits and written to <run dir>/ur-commands.jsonl, and nothing is sent.
# The workspace box below stops short of the far edge of the table (x <= 0.60 m), so
# the commands to blocks beyond it are refused, saying which limit and by how much.
#   climb-cli compose specs/ur-real-dryrun.yaml
# For the real robot: interface: rtde (the default), host: <robot IP>, a camera and its
# calibration; dry_run: false AND armed: true to move it (docs/real-robot.md).
name: ur-real-dryrun
suite: {backend: blocksworld-pp, seed: 0}
skills: ur
environment:
  backend: ur
  interface: fake        # rtde: the real robot through ur_rtde
  host: ""               # the robot's address, e.g. 192.168.1.10
  dry_run: true          # check and record every command; send none
  armed: false           # moving the hardware needs dry_run: false AND armed: true
  workspace: {min: [0.15, -0.40, 0.005], max: [0.60, 0.40, 0.45]}
  max_speed: 0.25        # m/s
  max_accel: 1.2         # m/s^2
  speed: 0.15
  accel: 0.5
planner: {backend: fast-downward, timeout_s: 60}
domain: ground-truth
perception: ground-truth
