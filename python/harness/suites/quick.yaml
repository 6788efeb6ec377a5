# The env definition behind the built-in name "quick"
# (harness.VecEnv("quick"), gymnasium.make("harness/Quick-v0")): the scenes
# and sim settings of the repository's suites/quick.yaml (48 procedural
# scenes, seed 42), shipped inside the package. python/tests/test_gym.py
# checks the scene ids against suites/quick.yaml.
name: quick-env
seed: 42
scenarios:
  - name: procedural
    kind: procedural
    count: 48
agents:
  - kind: constant_velocity
