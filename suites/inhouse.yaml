# Skeleton of the paper's in-house comparison: collision and stuck relative
# to BC = 100 on a long-tail flavoured scene set (the mined hardest 10% of
# a procedural corpus, synthetic cut-ins, stalled vehicles injected into
# the ego lane of a finished log, and blocked lanes: a nearly stopped ego
# 10-20 m behind a stalled car or a crawler, with the open neighbour lane
# the logged ego passes through and no logged follower, so stopping is the
# easy wrong answer — the stuck test), the paper's in-house table printed
# under ours. Rows: BC (highest prob; blocked lanes are among its training
# scenes), CIMRL over the BC candidates, CIMRL over BC + lane-lattice
# candidates (both trained inside harness on event-rich procedural scenes:
# hard braking, cut-ins, stalled vehicles and blocked lanes), and the
# heuristic-best prior and IDM as references.
# The lattice's lane changes blend over at least 8 m here (default 15 m),
# so a slow ego can pass a blocker 10-20 m ahead.
name: inhouse
description: >
  Long-tail flavoured closed-loop evaluation: 100 mined hard procedural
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
  # BC's training scenes have the default event mix plus blocked lanes (30%
  # of scenes), whose logged ego passes: the in-house BC has seen the
  # manoeuvre, so its modes can propose it (bc_sample is stuck in 11% of the
  # blocked lanes) while its most probable mode still mostly stops. Without
  # blocked lanes in training (the default mix) BC had never seen a pass
  # and CIMRL (BC), choosing among BC's modes, could not be stuck less.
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
  # Both CIMRL rows choose among the candidates of that BC (`bc: *bc`).
  # CIMRL (BC) starts from BC's choice at half weight (prior_weight 0.5:
  # its task logits begin at 0.5 ln p_BC; the default 2.0 keeps it on BC's
  # most probable mode, stuck as BC). Two settings were chosen on
  # validation scenes (this suite at `--seed 78`, BC stuck 14.50%) by the
  # mean stuck rate over three training seeds (11, 13, 17), collisions not
  # worse, one after the other:
  # - (cimrl-4, superseded below) eps_risk 2.0 for both rows (0.2-5.0 tried; default 0.1; the critic is
  #   trained with violation_weight 10, so it reads ~10x the true risk;
  #   3.0 and up admit every candidate): CIMRL (BC) 3.50 / 4.00 / 10.25%
  #   (8.75 / 7.00 / 13.50 at 0.3), CIMRL (BC+H) 8.00 / 8.75 / 0.25% (2.25 /
  #   16.50 / 17.75 at 0.2);
  # - suppress_rho 0.03 for CIMRL (BC+H) (0.02-0.5 tried; default 0.05):
  #   1.00 / 11.50 / 1.75%; CIMRL (BC) keeps 0.05 (0.03: 8.75 / 12.25 /
  #   12.50%).
  # (The figures above are of CIMRL code cimrl-4; with cimrl-5 CIMRL
  # (BC)'s seed-11 weights changed, validation 3.50% -> 4.75%.)
  # On these scenes (seed 77, BC 15.25%) at seeds 11 (default) / 13 / 17,
  # cimrl-5: CIMRL (BC) 5.25 / 4.75 / 11.25%, CIMRL (BC+H) 1.25 / 13.50 /
  # 2.00%; suites/inhouse-seeds.yaml runs the seeds side by side.
  # cimrl-6 (the candidate features carry every term heuristic-best scores)
  # was chosen on the validation scenes (`--seed 78`) over 5 training runs
  # each (suites/inhouse-seeds.yaml): CIMRL (BC+H) collision 45.10% ->
  # 36.20%, stuck 1.30 -> 0.60%; CIMRL (BC) collision 57.85 -> 55.75%, stuck
  # 3.95 -> 4.70% (within its spread: 0.00-12.00% over runs); BC 64.10% /
  # 4.30%, heuristic-best 37.00% / 2.00%. The settings above are unchanged
  # (not re-tuned for cimrl-6).
  # cimrl-7 (exploration after the warm-up, the best held-out network kept,
  # an unweighted risk loss: Q_risk reads a probability, so eps_risk 2.0,
  # which filtered nothing, is gone) was re-tuned on the validation scenes
  # (`--seed 78`: BC 62.00% / 14.50%, heuristic-best 37.00% / 2.00%), three
  # training runs per setting, collision / stuck means:
  # - CIMRL (BC+H), rule_prior_weight (the task policy starts at the rule's
  #   choice over the whole set) at eps 0.1: 0 -> 33.42% / 12.17% (two of
  #   three runs learn to stop: stuck 19.25, 16.75%), 3 -> 37.58 / 4.08,
  #   10 -> 35.75 / 9.08, 30 -> 38.33 / 0.92, 100 -> 38.08 / 0.92. Kept 100
  #   (stuck below heuristic-best in every run; collision 1.1 points above
  #   it: this target is missed at validation).
  # - CIMRL (BC+H) eps_risk at rule 100 (suites/inhouse-eps.yaml at
  #   `--seed 78`): 0.05 -> 36.58 / 7.75 (one run always in recovery: stuck
  #   21.25%), 0.1 -> 38.08 / 0.92, 0.2 -> 38.25 / 1.00, 0.3 -> 38.42 / 1.00,
  #   0.4 -> 38.42 / 1.00, 0.5 -> 38.25 / 1.00. Kept 0.1.
  # - CIMRL (BC) eps_risk: 0.1 -> 54.50 / 19.17, 0.3 -> 55.25 / 8.75, 0.5 ->
  #   55.83 / 8.67; rule 100 at 0.3 -> 54.92 / 10.92. Kept 0.3, no rule prior.
  # - iterations for CIMRL (BC+H) (suites/inhouse-budget.yaml at
  #   `--seed 78`, rule 100, eps 0.1): 30 -> 38.08 / 0.92, 60 -> 38.33 /
  #   0.42, 120 -> 33.50 / 0.50 (runs 29.00, 35.25, 36.25%). Kept 120 (the
  #   network kept is the best held-out one; 4x the training time). CIMRL
  #   (BC) keeps 30: its kept network is the same at 30 / 60 / 120 in every
  #   run (55.25 / 8.75 at each).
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
  # The imitation term of the Waymax row (imitation_weight 1,
  # task_logit_scale 10, eps 0.1, 30 iterations, 1 training run) on the
  # validation scenes (--seed 78): 35.50% collision / 0.50% stuck against
  # 33.50 / 0.50 for this row; per source it cuts collisions in cut-ins
  # (22% vs heuristic-best's 59%) and mined scenes (2% vs 11%) but drives
  # into the injected blocked lanes the log never saw (38% vs 0%). Not
  # shipped here.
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
        # No BC prior in the task logits; the rule's instead (see above).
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
