# The env definition behind the built-in name "waymax"
# (harness.VecEnv("waymax"), gymnasium.make("harness/Waymax-v0")): the
# scenes and sim settings of the repository's suites/waymax.yaml (400
# procedural scenes, seed 2024, action repeat 5, log-playback traffic),
# shipped inside the package so an installed wheel needs no checkout.
# python/tests/test_gym.py checks the scene ids against suites/waymax.yaml.
name: waymax-env
seed: 2024
scenarios:
  - name: procedural
    kind: procedural
    count: 400
agents:
  - kind: constant_velocity
