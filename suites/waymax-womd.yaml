# The paper's Waymax comparison on your own copy of the Waymo Open Motion
# Dataset, read from WOMD's tf.Example files (the format Waymax's own data
# loader reads; no TensorFlow needed). Point --data-root at WOMD's
# `uncompressed/` folder, the one holding tf_example/{training,validation}:
#
#   harness run suites/waymax-womd.yaml --data-root /data/womd/uncompressed
#
# (the source then reads <data-root>/tf_example). Evaluation: the
# validation shards (tf_example/validation/*.tfrecord-*, about 44k scenes
# in 150 files; split a run with --shard K/N and `harness merge`), the
# SDC as the ego, closed loop from step 10 for 80 steps, log-playback
# traffic, as in the paper. bc-highest / bc-sample (the paper's MTR rows)
# train on training shards (tf_example/training) through `train.data`:
# every vehicle of the files holding the first 2000 SDC scenes; the
# checkpoint is cached under a key that hashes those files' content.
# sac and cimrl train on procedural scenes as in suites/waymax.yaml (the
# RL trainers take no recorded data yet). Without --data-root the suite
# stops with "needs `data_root` (or the --data-root flag)" (exit code 2);
# suites/waymax.yaml is the same comparison on procedural scenes, with no
# download.
name: waymax-womd
description: >
  Waymax-style closed-loop evaluation on the WOMD validation shards
  (tf.Example), SDC as the ego, non-reactive log playback of the other
  objects; BC trained on the training shards.
seed: 2024
scenarios:
  - name: womd-validation
    kind: log_replay
    params:
      format: womd_tf_example
      files: [validation]
      ego: sdc
      min_length: 81
agents:
  - kind: expert
  - kind: constant_velocity
  - kind: idm
  - name: heuristic-best
    kind: heuristic_best
  - name: bc-highest
    kind: bc_highest
    params: &bc
      train:
        seed: 7
        steps: 1500
        batch: 64
        lr: 0.001
        data:
          kind: log_replay
          params:
            format: womd_tf_example
            files: [training]
            ego: sdc
            min_length: 81
            limit: 2000
          examples: every_vehicle
  - name: bc-sample
    kind: bc_sample
    params: *bc
  - name: sac
    kind: sac
  - name: cimrl
    kind: cimrl
    params:
      train: { priors: bc_heuristic, iterations: 30, rule_prior_weight: 100, eps_risk: 0.05 }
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
  - { name: expert-tracks-log, agent: expert, metric: log_ade, max: 0.1 }
