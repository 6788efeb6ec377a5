# The training-budget curve of suites/inhouse.yaml's two CIMRL rows: each
# at 1x / 2x / 4x its iterations (30 / 60 / 120), three training runs each
# (the 1x rows share suites/inhouse-seeds.yaml's first three checkpoints).
# The network kept is the best on the trainer's held-out scenes
# (`select_best`). Not used to choose any setting.
name: inhouse-budget
description: >
  suites/inhouse.yaml's scenes; CIMRL (BC) and CIMRL (BC+Heuristics) at
  1x, 2x and 4x their training iterations, three training runs each.
seed: 77
scenarios:
  - name: mined-top-10pct
    kind: long_tail
    params:
      base: { kind: procedural, count: 1000 }
      top_percent: 10
  - name: cut-in
    kind: cut_in
    count: 100
    params:
      base: { kind: procedural, params: { families: { straight: 1, curved: 1, merge: 0, intersection: 0 } } }
  - name: stalled
    kind: event
    count: 100
    params:
      event: stalled
      base: { kind: procedural, params: { families: { straight: 1, curved: 1, merge: 0, intersection: 0 } } }
  - name: blocked-lane
    kind: procedural
    count: 100
    params:
      families: { straight: 1, curved: 1, merge: 0, intersection: 0 }
      event_probability: { hard_brake: 0, cut_in: 0, stalled: 0, blocked_lane: 1 }
agents:
  - name: bc
    kind: bc_highest
    params: &bc
      train:
        scenes: 200
        seed: 7
        steps: 1500
        batch: 64
        lr: 0.001
        procedural: { event_probability: { hard_brake: 0.1, cut_in: 0.1, stalled: 0.05, blocked_lane: 0.3 } }
  - name: heuristic-best
    kind: heuristic_best
    params: { lattice: { min_lane_change_distance: 8 } }
  - name: cimrl-bc-30it
    kind: cimrl
    replicates: 3
    params:
      train:
        priors: bc
        bc: *bc
        prior_weight: 0.5
        iterations: 30
        eps_risk: 0.3
        procedural: { event_probability: { hard_brake: 0.2, cut_in: 0.3, stalled: 0.2, blocked_lane: 0.3 } }
  - name: cimrl-bc-60it
    kind: cimrl
    replicates: 3
    params:
      train:
        priors: bc
        bc: *bc
        prior_weight: 0.5
        iterations: 60
        eps_risk: 0.3
        procedural: { event_probability: { hard_brake: 0.2, cut_in: 0.3, stalled: 0.2, blocked_lane: 0.3 } }
  - name: cimrl-bc-120it
    kind: cimrl
    replicates: 3
    params:
      train:
        priors: bc
        bc: *bc
        prior_weight: 0.5
        iterations: 120
        eps_risk: 0.3
        procedural: { event_probability: { hard_brake: 0.2, cut_in: 0.3, stalled: 0.2, blocked_lane: 0.3 } }
  - name: cimrl-bch-30it
    kind: cimrl
    replicates: 3
    params:
      train:
        priors: bc_heuristic
        bc: *bc
        prior_weight: 0
        rule_prior_weight: 100
        iterations: 30
        suppress_rho: 0.03
        eps_risk: 0.1
        procedural: { event_probability: { hard_brake: 0.2, cut_in: 0.3, stalled: 0.2, blocked_lane: 0.3 } }
        lattice: { min_lane_change_distance: 8 }
  - name: cimrl-bch-60it
    kind: cimrl
    replicates: 3
    params:
      train:
        priors: bc_heuristic
        bc: *bc
        prior_weight: 0
        rule_prior_weight: 100
        iterations: 60
        suppress_rho: 0.03
        eps_risk: 0.1
        procedural: { event_probability: { hard_brake: 0.2, cut_in: 0.3, stalled: 0.2, blocked_lane: 0.3 } }
        lattice: { min_lane_change_distance: 8 }
  - name: cimrl-bch-120it
    kind: cimrl
    replicates: 3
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
  - name: CIMRL (BC) against training iterations
    kind: summary
    metrics: [collision, stuck]
    tradeoff: { x: iterations, points: { cimrl-bc-30it: 30, cimrl-bc-60it: 60, cimrl-bc-120it: 120 } }
  - name: CIMRL (BC+Heuristics) against training iterations
    kind: summary
    metrics: [collision, stuck]
    tradeoff: { x: iterations, points: { cimrl-bch-30it: 30, cimrl-bch-60it: 60, cimrl-bch-120it: 120 } }
