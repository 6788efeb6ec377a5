# The training-seed spread of suites/inhouse.yaml: the same scenes (its
# sources, included) and the same configs, with the CIMRL rows trained at
# three seeds (11 is the default that suites/inhouse.yaml uses) and BC at
# two. A single training run's stuck rate moves by several points with
# the seed, so a claim about stuck needs this table, not one row. The
# seed-11 rows and `bc` share suites/inhouse.yaml's checkpoints. With
# `--seed 78` (other scenes of the same families) it is the validation run
# the in-house eps_risk was chosen on.
name: inhouse-seeds
description: >
  suites/inhouse.yaml's scenes and learned rows at several training seeds.
seed: 77
scenarios:
  - include: inhouse.yaml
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
  - name: bc-seed8
    kind: bc_highest
    params:
      train:
        scenes: 200
        seed: 8
        steps: 1500
        batch: 64
        lr: 0.001
        procedural: { event_probability: { hard_brake: 0.1, cut_in: 0.1, stalled: 0.05, blocked_lane: 0.3 } }
  - name: cimrl-bc-seed11
    kind: cimrl
    params:
      train:
        priors: bc
        bc: *bc
        prior_weight: 0.5
        iterations: 30
        seed: 11
        eps_risk: 2.0
        procedural: { event_probability: { hard_brake: 0.2, cut_in: 0.3, stalled: 0.2, blocked_lane: 0.3 } }
  - name: cimrl-bc-seed13
    kind: cimrl
    params:
      train:
        priors: bc
        bc: *bc
        prior_weight: 0.5
        iterations: 30
        seed: 13
        eps_risk: 2.0
        procedural: { event_probability: { hard_brake: 0.2, cut_in: 0.3, stalled: 0.2, blocked_lane: 0.3 } }
  - name: cimrl-bc-seed17
    kind: cimrl
    params:
      train:
        priors: bc
        bc: *bc
        prior_weight: 0.5
        iterations: 30
        seed: 17
        eps_risk: 2.0
        procedural: { event_probability: { hard_brake: 0.2, cut_in: 0.3, stalled: 0.2, blocked_lane: 0.3 } }
  - name: cimrl-bc-heuristics-seed11
    kind: cimrl
    params:
      train:
        priors: bc_heuristic
        bc: *bc
        prior_weight: 0
        iterations: 30
        suppress_rho: 0.03
        seed: 11
        eps_risk: 2.0
        procedural: { event_probability: { hard_brake: 0.2, cut_in: 0.3, stalled: 0.2, blocked_lane: 0.3 } }
        lattice: { min_lane_change_distance: 8 }
  - name: cimrl-bc-heuristics-seed13
    kind: cimrl
    params:
      train:
        priors: bc_heuristic
        bc: *bc
        prior_weight: 0
        iterations: 30
        suppress_rho: 0.03
        seed: 13
        eps_risk: 2.0
        procedural: { event_probability: { hard_brake: 0.2, cut_in: 0.3, stalled: 0.2, blocked_lane: 0.3 } }
        lattice: { min_lane_change_distance: 8 }
  - name: cimrl-bc-heuristics-seed17
    kind: cimrl
    params:
      train:
        priors: bc_heuristic
        bc: *bc
        prior_weight: 0
        iterations: 30
        suppress_rho: 0.03
        seed: 17
        eps_risk: 2.0
        procedural: { event_probability: { hard_brake: 0.2, cut_in: 0.3, stalled: 0.2, blocked_lane: 0.3 } }
        lattice: { min_lane_change_distance: 8 }
tables:
  - name: Rates by training seed
    kind: summary
    metrics: [collision, at_fault_collision, offroad, progress_ratio, stuck]
