# suites/waymax.yaml's comparison over five training runs of every learned
# row: the same 400 scenes (its source, included), the same configs, each
# learned row trained five times (`replicates: 5`). Replicate 0 is the row
# of suites/waymax.yaml (its checkpoint is shared); replicate k trains with
# seeds derived from (configured seed, k), and CIMRL replicate k chooses
# among the candidates of BC replicate k, so the spread includes the
# prior's. Learned rows read "mean [lo, hi] over 5 runs" (the bootstrap
# interval resamples the runs and the scenes), with a per-run strip; the
# claims table decides each of the paper's claims on the paired interval of
# the difference and says at how many of the five runs it held on its own.
name: waymax-seeds
description: >
  suites/waymax.yaml's scenes and rows, every learned row trained five
  times; the paper's Waymax claims decided over training runs.
seed: 2024
scenarios:
  - include: waymax.yaml
agents:
  - kind: expert
  - kind: constant_velocity
  - kind: idm
  - name: heuristic-best
    kind: heuristic_best
  - name: bc-highest
    kind: bc_highest
    replicates: 5
    params: &bc
      train: { scenes: 200, seed: 7, steps: 1500, batch: 64, lr: 0.001 }
  - name: bc-sample
    kind: bc_sample
    replicates: 5
    params: *bc
  - name: sac
    kind: sac
    replicates: 5
  - name: cimrl
    kind: cimrl
    replicates: 5
    params:
      train: { priors: bc_heuristic, iterations: 30, eps_risk: 0.05, imitation_weight: 1.0, task_logit_scale: 10, bc: *bc }
tables:
  - name: Waymax comparison
    kind: summary
    metrics: [log_ade, collision, offroad]
    paper: waymax
    paper_rows:
      bc-highest: MTR (highest prob)
      bc-sample: MTR (sample)
      sac: SAC
      cimrl: CIMRL
  - name: Claims over training runs
    kind: compare
    claims:
      - { x: cimrl, y: bc-highest, metric: collision }
      - { x: cimrl, y: bc-highest, metric: log_ade }
      - { name: "cimrl collision below sac (paper 16.76 vs 18.03%)", x: cimrl, y: sac, metric: collision }
      - { name: "cimrl offroad no higher than sac (paper 21.65 vs 24.73%)", x: cimrl, y: sac, metric: offroad, relation: no_worse }
      - { name: "cimrl collision below heuristic-best (the rule over its candidates)", x: cimrl, y: heuristic-best, metric: collision }
      - { x: sac, y: bc-highest, metric: collision }
      - { x: sac, y: bc-highest, metric: log_ade }
  - name: All metrics
    kind: summary
    metrics: [log_ade, log_fde, collision, at_fault_collision, offroad, kinematic_infeasible, progress_ratio, stuck, sdc_wrongway, sdc_off_route, sdc_progression, flagged]
gates:
  - { name: expert-tracks-log, agent: expert, metric: log_ade, max: 0.05 }
