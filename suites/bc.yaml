# The learned BC motion generator (issue 4) on the Waymax-style corpus:
# the same 400 procedural scenes as suites/waymax.yaml (seed 2024), the BC
# agents trained on a disjoint procedural corpus (train.seed 7) when the
# suite is resolved, or loaded from the checkpoint cache
# ($HARNESS_CACHE, default target/harness-cache) when already trained.
name: bc
description: >
  BC "highest prob" and "sample" beside the expert and heuristic-best on
  400 procedural WOMD-shaped scenes (closed loop from step 10, decisions at
  2 Hz, non-reactive log playback of the other objects).
seed: 2024
scenarios:
  - name: procedural
    kind: procedural
    count: 400
agents:
  - kind: expert
  - name: heuristic-best
    kind: heuristic_best
  - name: bc-highest
    kind: bc_highest
    params:
      train: { scenes: 200, seed: 7, steps: 1500, batch: 64, lr: 0.001 }
  - name: bc-sample
    kind: bc_sample
    params:
      train: { scenes: 200, seed: 7, steps: 1500, batch: 64, lr: 0.001 }
tables:
  - name: Waymax comparison
    kind: summary
    metrics: [log_ade, collision, offroad]
    paper: waymax
    paper_rows:
      bc-highest: MTR (highest prob)
      bc-sample: MTR (sample)
  - name: All metrics
    kind: summary
    metrics: [log_ade, log_fde, collision, at_fault_collision, offroad, kinematic_infeasible, progress_ratio, stuck, flagged]
