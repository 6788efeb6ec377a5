# The RL regression gates (minutes), on held-out scenes:
# - CIMRL over the BC + lattice priors (suites/waymax.yaml's config) must
#   collide less than BC (highest prob);
# - both CIMRL rows of the in-house suites (trained on event-rich scenes
#   with blocked lanes, over the in-house BC's candidates) must be stuck
#   less often than that BC.
# Every learned agent uses exactly the config of the suite it comes from,
# so they share its checkpoints (cache keys) and train only when the cache
# is cold. Run by the README test command through
# tests/integration/quick_rl.rs, so CI gates on collision and stuck.
name: quick-rl
description: >
  CIMRL against BC on 96 held-out procedural scenes and 48 blocked-lane
  scenes; gates on collision and stuck.
seed: 4242
scenarios:
  - name: procedural
    kind: procedural
    count: 96
  - name: blocked-lane
    kind: procedural
    count: 48
    params:
      families: { straight: 1, curved: 1, merge: 0, intersection: 0 }
      event_probability: { hard_brake: 0, cut_in: 0, stalled: 0, blocked_lane: 1 }
agents:
  - name: bc-highest
    kind: bc_highest
    params:
      train: { scenes: 200, seed: 7, steps: 1500, batch: 64, lr: 0.001 }
  - name: cimrl
    kind: cimrl
    params:
      train: { priors: bc_heuristic, iterations: 30, rule_prior_weight: 100, eps_risk: 0.05 }
  # The in-house rows (suites/inhouse.yaml's BC, trained with blocked lanes
  # among its scenes, and the two CIMRL rows over its candidates).
  - name: bc-inhouse
    kind: bc_highest
    params: &bc
      train:
        scenes: 200
        seed: 7
        steps: 1500
        batch: 64
        lr: 0.001
        procedural: { event_probability: { hard_brake: 0.1, cut_in: 0.1, stalled: 0.05, blocked_lane: 0.3 } }
  - name: cimrl-bc
    kind: cimrl
    params:
      train:
        priors: bc
        bc: *bc
        prior_weight: 0.5
        iterations: 30
        eps_risk: 0.3
        procedural: { event_probability: { hard_brake: 0.2, cut_in: 0.3, stalled: 0.2, blocked_lane: 0.3 } }
  - name: cimrl-bc-heuristics
    kind: cimrl
    params:
      train:
        priors: bc_heuristic
        bc: *bc
        prior_weight: 0
        rule_prior_weight: 100
        iterations: 120
        suppress_rho: 0.03
        eps_risk: 0.1
        procedural: { event_probability: { hard_brake: 0.2, cut_in: 0.3, stalled: 0.2, blocked_lane: 0.3 } }
        lattice: { min_lane_change_distance: 8 }
tables:
  - name: CIMRL against BC
    kind: summary
    metrics: [log_ade, collision, at_fault_collision, offroad, progress_ratio, stuck]
gates:
  - { name: cimrl-collides-less-than-bc, agent: cimrl, metric: collision, below_agent: bc-highest }
  - { name: cimrl-heuristics-stuck-less-than-bc, agent: cimrl-bc-heuristics, metric: stuck, below_agent: bc-inhouse }
  - { name: cimrl-bc-stuck-less-than-bc, agent: cimrl-bc, metric: stuck, below_agent: bc-inhouse }
