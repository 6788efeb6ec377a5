# The paper's Waymax comparison (closed loop, log-playback traffic):
# log ADE (m), collision (%), offroad (%) with 95% intervals, the paper's
# values beside ours. Runs on the embedded procedural corpus, so it needs no
# download. heuristic-best picks among the heuristic lane-lattice priors
# (a sanity row for the motion priors). bc-highest / bc-sample are the
# learned BC generator (the paper's MTR rows), trained when the suite is
# resolved on a disjoint procedural corpus (train.seed 7; about half a
# minute on 2 cores) or loaded from the checkpoint cache ($HARNESS_CACHE,
# default target/harness-cache). sac (continuous SAC over (a, kappa)) and
# cimrl (CIMRL over the BC + lane-lattice candidates) are trained inside
# harness the same way, on their own procedural training scenes (scene seed
# 9001, disjoint from this suite's seed): SAC about a minute, beside BC;
# CIMRL about 40 s, once BC is there.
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
  - name: bc-highest
    kind: bc_highest
    params:
      train: { scenes: 200, seed: 7, steps: 1500, batch: 64, lr: 0.001 }
  - name: bc-sample
    kind: bc_sample
    params:
      train: { scenes: 200, seed: 7, steps: 1500, batch: 64, lr: 0.001 }
  - name: sac
    kind: sac
  # CIMRL's candidate features carry every term heuristic-best scores
  # (cimrl-6: route progress and lateral offset at the end, lane change,
  # constant-velocity overlap and near miss over all 30 waypoints, offroad,
  # red light, the rule's cost). Chosen on validation scenes (this suite at
  # `--seed 2025`) over 5 training runs (suites/waymax-seeds.yaml):
  # collision 10.70% [7.4, 13.9] -> 6.30% [3.9, 8.9], log ADE 4.09 -> 3.55 m,
  # offroad 0.60 -> 0.50% (heuristic-best there: 3.00%).
  # cimrl-7 (exploration after the warm-up, the best held-out network kept,
  # the risk loss unweighted so Q_risk reads a probability) and two settings
  # chosen on the same validation scenes over 5 runs each, one after the
  # other (collision / log ADE / offroad, mean of 5 runs):
  # - cimrl-7 defaults: 6.50% / 3.46 m / 1.85% (explore_rate 0: 6.55% /
  #   3.47 m / 1.60%, no measurable effect; kept at 0.1 so every candidate
  #   family stays in the buffer);
  # - rule_prior_weight 100 (the task policy starts at the rule's choice
  #   over the whole BC + lattice set): 3.60% / 3.36 m / 0.30% (300: 3.70% /
  #   3.43 m / 0.15%; 0: 6.50%);
  # - eps_risk 0.05 (default 0.1): 3.15% / 3.37 m / 0.35%.
  # (60 iterations at rule 100 / eps 0.1: 3.60% / 3.35 m, the same networks
  # kept in 4 of 5 runs.) Heuristic-best on these scenes: 3.00% / 7.29 m.
  # The imitation term (label access equal to SAC's: the candidate nearest
  # the logged ego at every visited state, docs/cimrl.md) chosen on the
  # same validation scenes over 3 training runs each (collision / log ADE /
  # offroad; SAC there: 1.00% / 1.74 m / 0.00%):
  # - the settings above (rule 100, eps 0.05, no imitation): 3.08% /
  #   3.39 m / 0.33%;
  # - imitation_weight 1, task_logit_scale 10, no rule prior: 0.58% /
  #   3.02 m / 0.08% (shipped);
  # - imitation_weight 3, task_logit_scale 10, no rule or BC prior: 0.83% /
  #   3.47 m / 0.08%;
  # - imitation 1 with rule_prior_weight 100 (1 run): 5.25% / 3.62 m, the
  #   rule's logits outweigh what the head learns; at task_logit_scale 1
  #   (1 run, rule 100): 1.75% / 3.12 m, the head barely moves.
  - name: cimrl
    kind: cimrl
    params:
      train: { priors: bc_heuristic, iterations: 30, eps_risk: 0.05, imitation_weight: 1.0, task_logit_scale: 10 }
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
  - name: All metrics
    kind: summary
    metrics: [log_ade, log_fde, collision, at_fault_collision, offroad, kinematic_infeasible, progress_ratio, stuck, sdc_wrongway, sdc_off_route, sdc_progression, flagged]
gates:
  - { name: expert-tracks-log, agent: expert, metric: log_ade, max: 0.05 }
