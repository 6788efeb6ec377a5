# The quick suite: seconds end to end. Expert, constant velocity and IDM on
# a mixed procedural corpus (straight, curved, merge, intersection scenes,
# with occasional hard-braking leaders, cut-ins and stalled vehicles).
name: quick
description: >
  Non-learned agents on 48 procedural scenes (the embedded default data).
  A smoke test of the whole pipeline: scenes, sim, metrics, reports, gates.
seed: 42
scenarios:
  - name: procedural
    kind: procedural
    count: 48
agents:
  - kind: expert
  - kind: constant_velocity
  - kind: idm
tables:
  - name: Closed-loop summary
    kind: summary
    metrics: [log_ade, log_fde, collision, at_fault_collision, offroad, kinematic_infeasible, progress_ratio, stuck]
  - name: Relative to IDM (rate / IDM rate x 100)
    kind: relative
    baseline: idm
    metrics: [collision, offroad, stuck]
gates:
  - { name: expert-tracks-log, agent: expert, metric: log_ade, max: 0.05 }
  - { name: expert-no-collision, agent: expert, metric: collision, max: 0.05 }
  - { name: idm-beats-cv, agent: idm, metric: collision, below_agent: constant_velocity }
