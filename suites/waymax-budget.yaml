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
      train: { priors: bc_heuristic, iterations: 30, eps_risk: 0.05, imitation_weight: 1.0, task_logit_scale: 10 }
  - name: cimrl-60it
    kind: cimrl
    replicates: 3
    params:
      train: { priors: bc_heuristic, iterations: 60, eps_risk: 0.05, imitation_weight: 1.0, task_logit_scale: 10 }
  - name: cimrl-120it
    kind: cimrl
    replicates: 3
    params:
      train: { priors: bc_heuristic, iterations: 120, eps_risk: 0.05, imitation_weight: 1.0, task_logit_scale: 10 }
  - name: cimrl-4x-scenes
    kind: cimrl
    replicates: 3
    params:
      train: { priors: bc_heuristic, iterations: 30, scenes: 1280, eps_risk: 0.05, imitation_weight: 1.0, task_logit_scale: 10 }
tables:
  - name: CIMRL against training iterations
    kind: summary
    metrics: [log_ade, collision, offroad]
    tradeoff: { x: iterations, points: { cimrl-30it: 30, cimrl-60it: 60, cimrl-120it: 120 } }
  - name: CIMRL at 1x and 4x training scenes
    kind: summary
    metrics: [log_ade, collision, offroad]
    tradeoff: { x: training scenes, points: { cimrl-30it: 320, cimrl-4x-scenes: 1280 } }
#
# Measured with the imitation term (suites/waymax.yaml's row since session
# 12), 3 runs each, log ADE / collision / offroad:
# - validation scenes (--seed 2025): 30 it 3.02 m / 0.58% / 0.08%; 60 it
#   2.74 / 0.83 / 0.42; 120 it 2.61 / 1.42 / 0.58; 4x scenes 3.19 / 0.75 /
#   0.58;
# - this suite's scenes (seed 2024): 30 it 3.05 / 1.00 / 0.17; 60 it 2.87
#   / 2.08 / 0.33; 120 it 2.70 / 1.92 / 0.50; 4x scenes 3.24 / 1.25 / 0.42.
# Log ADE improves with iterations, collision and offroad do not (the
# intervals overlap): the budget target (never worse on either) is missed
# on collision, so the shipped row stays at 30 iterations.
