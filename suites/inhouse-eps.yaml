# The eps_risk trade-off of suites/inhouse.yaml's CIMRL (BC+Heuristics)
# row at 30 iterations (its budget when eps was chosen; the row now trains
# 120, chosen after eps, see suites/inhouse.yaml): the same config at six
# risk thresholds (0.05-0.5; Q_risk is a
# discounted violation probability, calibrated, see the report's risk
# calibration section), each trained three times. Per eps: collision and
# stuck with replicate bands (tradeoff-*.png) and, from each trainer's
# held-out calibration rollouts, how often the filter removed a candidate
# and how often no candidate passed (recovery acted). The shipped eps of
# suites/inhouse.yaml was chosen on this suite at `--seed 78` (validation
# scenes); run at its own seed (77) it reports, it does not choose.
name: inhouse-eps
description: >
  suites/inhouse.yaml's scenes; CIMRL (BC+Heuristics) at eps_risk 0.05,
  0.1, 0.2, 0.3, 0.4 and 0.5, three training runs each, against BC and
  heuristic-best.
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
  - name: cimrl-eps-0.05
    kind: cimrl
    replicates: 3
    params:
      train:
        priors: bc_heuristic
        bc: *bc
        prior_weight: 0
        rule_prior_weight: 100
        suppress_rho: 0.03
        iterations: 30
        eps_risk: 0.05
        procedural: { event_probability: { hard_brake: 0.2, cut_in: 0.3, stalled: 0.2, blocked_lane: 0.3 } }
        lattice: { min_lane_change_distance: 8 }
  - name: cimrl-eps-0.1
    kind: cimrl
    replicates: 3
    params:
      train:
        priors: bc_heuristic
        bc: *bc
        prior_weight: 0
        rule_prior_weight: 100
        suppress_rho: 0.03
        iterations: 30
        eps_risk: 0.1
        procedural: { event_probability: { hard_brake: 0.2, cut_in: 0.3, stalled: 0.2, blocked_lane: 0.3 } }
        lattice: { min_lane_change_distance: 8 }
  - name: cimrl-eps-0.2
    kind: cimrl
    replicates: 3
    params:
      train:
        priors: bc_heuristic
        bc: *bc
        prior_weight: 0
        rule_prior_weight: 100
        suppress_rho: 0.03
        iterations: 30
        eps_risk: 0.2
        procedural: { event_probability: { hard_brake: 0.2, cut_in: 0.3, stalled: 0.2, blocked_lane: 0.3 } }
        lattice: { min_lane_change_distance: 8 }
  - name: cimrl-eps-0.3
    kind: cimrl
    replicates: 3
    params:
      train:
        priors: bc_heuristic
        bc: *bc
        prior_weight: 0
        rule_prior_weight: 100
        suppress_rho: 0.03
        iterations: 30
        eps_risk: 0.3
        procedural: { event_probability: { hard_brake: 0.2, cut_in: 0.3, stalled: 0.2, blocked_lane: 0.3 } }
        lattice: { min_lane_change_distance: 8 }
  - name: cimrl-eps-0.4
    kind: cimrl
    replicates: 3
    params:
      train:
        priors: bc_heuristic
        bc: *bc
        prior_weight: 0
        rule_prior_weight: 100
        suppress_rho: 0.03
        iterations: 30
        eps_risk: 0.4
        procedural: { event_probability: { hard_brake: 0.2, cut_in: 0.3, stalled: 0.2, blocked_lane: 0.3 } }
        lattice: { min_lane_change_distance: 8 }
  - name: cimrl-eps-0.5
    kind: cimrl
    replicates: 3
    params:
      train:
        priors: bc_heuristic
        bc: *bc
        prior_weight: 0
        rule_prior_weight: 100
        suppress_rho: 0.03
        iterations: 30
        eps_risk: 0.5
        procedural: { event_probability: { hard_brake: 0.2, cut_in: 0.3, stalled: 0.2, blocked_lane: 0.3 } }
        lattice: { min_lane_change_distance: 8 }
tables:
  - name: CIMRL (BC+Heuristics) against eps_risk
    kind: summary
    metrics: [collision, stuck]
    tradeoff: { x: eps_risk, points: { cimrl-eps-0.05: 0.05, cimrl-eps-0.1: 0.1, cimrl-eps-0.2: 0.2, cimrl-eps-0.3: 0.3, cimrl-eps-0.4: 0.4, cimrl-eps-0.5: 0.5 } }
  - name: All rates
    kind: summary
    metrics: [collision, at_fault_collision, offroad, progress_ratio, stuck]
