# The training-budget curve of suites/waymax.yaml's CIMRL row: the same
# config at 1x / 2x / 4x its iterations (30 / 60 / 120) and at 4x its
# training scenes (1,280 instead of 320), each trained three times
# (`replicates: 3`; replicate 0 of the 1x row is suites/waymax.yaml's
# checkpoint). The network kept is the best on the trainer's held-out
# scenes (`select_best`), so a longer run can only keep a network it
# evaluated; the table and the trade-off plots say whether that shows on
# this suite's scenes. Not used to choose any setting.
name: waymax-budget
description: >
  suites/waymax.yaml's CIMRL at 1x, 2x and 4x its training iterations and
  at 4x its training scenes, three training runs each.
seed: 2024
scenarios:
  - include: waymax.yaml
agents:
  - name: heuristic-best
    kind: heuristic_best
  - name: cimrl-30it
    kind: cimrl
    replicates: 3
    params:
      train: { priors: bc_heuristic, iterations: 30, rule_prior_weight: 100, eps_risk: 0.05 }
  - name: cimrl-60it
    kind: cimrl
    replicates: 3
    params:
      train: { priors: bc_heuristic, iterations: 60, rule_prior_weight: 100, eps_risk: 0.05 }
  - name: cimrl-120it
    kind: cimrl
    replicates: 3
    params:
      train: { priors: bc_heuristic, iterations: 120, rule_prior_weight: 100, eps_risk: 0.05 }
  - name: cimrl-4x-scenes
    kind: cimrl
    replicates: 3
    params:
      train: { priors: bc_heuristic, iterations: 30, scenes: 1280, rule_prior_weight: 100, eps_risk: 0.05 }
tables:
  - name: CIMRL against training iterations
    kind: summary
    metrics: [log_ade, collision, offroad]
    tradeoff: { x: iterations, points: { cimrl-30it: 30, cimrl-60it: 60, cimrl-120it: 120 } }
  - name: CIMRL at 1x and 4x training scenes
    kind: summary
    metrics: [log_ade, collision, offroad]
    tradeoff: { x: training scenes, points: { cimrl-30it: 320, cimrl-4x-scenes: 1280 } }
