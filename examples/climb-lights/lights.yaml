name: lights-known
suite: {backend: lights, count: 3}
environment: {backend: lights-world, flicker: 2.5}
domain: ground-truth
