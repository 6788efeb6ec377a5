# Training scenes of examples/python/ppo.py: the procedural corpus at
# seed 7 (1,000 scenes), disjoint from the evaluation corpus of
# suites/waymax.yaml and suites/ppo-onnx.yaml (seed 2024). Only the scenes
# and sim settings are read (harness.VecEnv); the agent row is required by
# the suite format and never runs.
name: ppo-train
seed: 7
scenarios:
  - name: procedural
    kind: procedural
    count: 1000
agents:
  - kind: constant_velocity
