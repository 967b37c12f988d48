# expect: no domain file or model store at
# at: 6
name: missing-domain
suite: blocksworld
environment: logical
domain: nowhere/domain.pddl
