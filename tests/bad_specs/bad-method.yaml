# expect: unknown method 'climbing' (did you mean "climb"?)
# at: 6
name: bad-method
suite: blocksworld
environment: logical
method: climbing
