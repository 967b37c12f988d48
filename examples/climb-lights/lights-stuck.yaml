name: lights-stuck
suite: {backend: lights, count: 3}
environment: {backend: lights-world, stuck: l3}
domain: ground-truth
