# The paper's Waymax comparison (closed loop, log-playback traffic):
# log ADE (m), collision (%), offroad (%) with 95% intervals, the paper's
# values beside ours. Runs on the embedded procedural corpus, so it needs no
# download. heuristic-best picks among the heuristic lane-lattice priors
# (a sanity row for the motion priors). Learned agents (BC "highest prob" / "sample", SAC, CIMRL) join
# this table as they land; until then it holds the agents that exist.
name: waymax
description: >
  Waymax-style closed-loop evaluation on 400 procedural WOMD-shaped scenes
  (91 steps at 10 Hz, closed loop from step 10 for 80 steps, decisions at
  2 Hz, non-reactive log playback of the other objects).
seed: 2024
scenarios:
  - name: procedural
    kind: procedural
    count: 400
agents:
  - kind: expert
  - kind: constant_velocity
  - kind: idm
  - name: heuristic-best
    kind: heuristic_best
tables:
  - name: Waymax comparison
    kind: summary
    metrics: [log_ade, collision, offroad]
    paper: waymax
  - name: All metrics
    kind: summary
    metrics: [log_ade, log_fde, collision, at_fault_collision, offroad, kinematic_infeasible, progress_ratio, stuck, flagged]
gates:
  - { name: expert-tracks-log, agent: expert, metric: log_ade, max: 0.05 }
