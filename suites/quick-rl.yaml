# The RL regression gate (minutes): CIMRL over the BC + lattice priors
# must collide less than BC (highest prob) on held-out procedural scenes.
# Both learned agents use exactly the configs of suites/waymax.yaml, so
# they share its checkpoints (cache keys) and train only when the cache is
# cold. Run by the README test command through tests/integration/quick_rl.rs,
# so CI gates on it.
name: quick-rl
description: >
  CIMRL (BC + lattice priors, short training) against BC on 96 held-out procedural
  scenes; gates on collision.
seed: 4242
scenarios:
  - name: procedural
    kind: procedural
    count: 96
agents:
  - name: bc-highest
    kind: bc_highest
    params:
      train: { scenes: 200, seed: 7, steps: 1500, batch: 64, lr: 0.001 }
  - name: cimrl
    kind: cimrl
    params:
      train: { priors: bc_heuristic, iterations: 30 }
tables:
  - name: CIMRL against BC
    kind: summary
    metrics: [log_ade, collision, at_fault_collision, offroad, progress_ratio, stuck]
gates:
  - { name: cimrl-collides-less-than-bc, agent: cimrl, metric: collision, below_agent: bc-highest }
