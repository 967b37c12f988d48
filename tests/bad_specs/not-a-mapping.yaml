# expect: a spec is a mapping of roles to components, not a list
- suite: blocksworld
- environment: logical
