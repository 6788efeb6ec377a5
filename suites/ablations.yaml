# CIMRL ablations (SPEC "CIMRL", issue item 5) as extra rows on the Waymax
# setting: each row is CIMRL over BC + lattice priors with one mechanism
# switched off or one setting changed, trained with the same budget and
# seeds as suites/waymax.yaml's cimrl row (so `cimrl` reuses its checkpoint).
name: ablations
description: >
  CIMRL ablations on 400 procedural scenes: no Tree Backup (one-step
  targets), no suppression, no recovery policy, eps_risk 0.3 (the
  shipped 0.05).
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
  - name: cimrl
    kind: cimrl
    params: { train: { priors: bc_heuristic, iterations: 30, rule_prior_weight: 100, eps_risk: 0.05 } }
  - name: cimrl-one-step
    kind: cimrl
    params: { train: { priors: bc_heuristic, iterations: 30, rule_prior_weight: 100, eps_risk: 0.05, tree_backup: false } }
  - name: cimrl-no-suppression
    kind: cimrl
    params: { train: { priors: bc_heuristic, iterations: 30, rule_prior_weight: 100, eps_risk: 0.05, suppress_tau: 0.0 } }
  - name: cimrl-no-recovery
    kind: cimrl
    params: { train: { priors: bc_heuristic, iterations: 30, rule_prior_weight: 100, eps_risk: 0.05, recovery: false } }
  - name: cimrl-eps-0.3
    kind: cimrl
    params: { train: { priors: bc_heuristic, iterations: 30, rule_prior_weight: 100, eps_risk: 0.3 } }
tables:
  - name: CIMRL ablations
    kind: summary
    metrics: [log_ade, collision, at_fault_collision, offroad, progress_ratio, stuck]
  - name: Relative to full CIMRL (rate / CIMRL rate x 100)
    kind: relative
    baseline: cimrl
    metrics: [collision, offroad, stuck]
