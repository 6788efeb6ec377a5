# suites/inhouse.yaml with reactive traffic: every other vehicle follows
# its logged path under IDM instead of replaying the log, so a planner
# that slows down (for a stalled car, a cut-in) is not rear-ended by a
# non-reactive follower. Same scenes, agents and checkpoints as inhouse.
name: inhouse-reactive
description: >
  Long-tail flavoured closed-loop evaluation with reactive (IDM) traffic: 100 mined hard procedural
  scenes, 100 cut-ins, 100 stalled-vehicle scenes and 100 blocked-lane
  scenes; rates relative to BC.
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
  # The agents of suites/inhouse.yaml, unchanged (the same checkpoints);
  # why each setting is what it is, and its figures, are noted there.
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
  - name: heuristic-best
    kind: heuristic_best
    params: { lattice: { min_lane_change_distance: 8 } }
  - kind: idm
tables:
  - name: In-house comparison (relative to BC = 100)
    kind: relative
    baseline: bc
    metrics: [collision, stuck]
    paper: inhouse
    paper_rows: { bc: BC, cimrl-bc: CIMRL (BC), cimrl-bc-heuristics: CIMRL (BC+Heuristics) }
  - name: Absolute rates
    kind: summary
    metrics: [collision, at_fault_collision, offroad, progress_ratio, stuck]
sim: { other_agents: { idm: {} } }
