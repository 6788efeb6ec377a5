# Data-parallel training (issue 15): suites/waymax.yaml's BC and CIMRL
# rows trained with each batch in one pass (the default, the paper suites'
# bytes) and split into two groups that run their forward and backward on
# the two cores (BC `train.shards: 2`, CIMRL `train.update_shards: 2`). The
# split keeps the loss and changes only the float summation order, so the
# weights differ in the last bits and the rows should agree within their
# intervals; the training lines printed when the suite resolves give the
# speed of each (samples/s, updates/s). Each sharded row trains once
# (about a minute each on 2 cores) and is cached like the others.
name: update-shards
description: >
  BC and CIMRL trained in one pass per batch and in two data-parallel
  groups, on suites/waymax.yaml's 400 procedural scenes.
seed: 2024
scenarios:
  - name: procedural
    kind: procedural
    count: 400
agents:
  - name: bc-highest
    kind: bc_highest
    params:
      train: { scenes: 200, seed: 7, steps: 1500, batch: 64, lr: 0.001 }
  - name: bc-highest-2shards
    kind: bc_highest
    params:
      train: { scenes: 200, seed: 7, steps: 1500, batch: 64, lr: 0.001, shards: 2 }
  - name: cimrl
    kind: cimrl
    params:
      train: { priors: bc_heuristic, iterations: 30, rule_prior_weight: 100, eps_risk: 0.05 }
  - name: cimrl-2shards
    kind: cimrl
    params:
      train: { priors: bc_heuristic, iterations: 30, rule_prior_weight: 100, eps_risk: 0.05, update_shards: 2 }
tables:
  - name: One pass against two data-parallel groups
    kind: summary
    metrics: [log_ade, collision, offroad, stuck]
