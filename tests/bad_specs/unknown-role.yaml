# expect: robot: unknown key
# at: 6
name: unknown-role
suite: blocksworld
environment: logical
robot: ur5e
domain: ground-truth
