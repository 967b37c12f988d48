# expect: run_dir: expected a directory path
# at: 6
name: run-dir
suite: blocksworld
environment: logical
run_dir: [a, b]
domain: ground-truth
