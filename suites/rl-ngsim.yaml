# The paper's shape on real traffic (issue 14): BC, CIMRL (BC + lattice
# priors) and SAC, all three trained inside harness on NGSIM recordings
# (US101 1, 3-9, Lankershim 1, Peachtree 1-3: every recorded vehicle with
# a 5 s future is an ego; CIMRL's 320 training scenes are spread over
# them), evaluated on held-out NGSIM files (US101 2 and
# 20-29, Lankershim 2, Peachtree 4: other recordings, no file in common),
# log-playback traffic. The BC prior inside CIMRL is the bc-highest row's
# checkpoint (same config, same cache key).
#
# Paths: every `data_root` is relative to this file; `--data-root` /
# HARNESS_DATA_ROOT replace them all. Without the data: exit code 2.
# Caveat (as suites/ngsim.yaml): offroad measures the OSM lanelet coverage
# more than driving; read log ADE, collision and progress.
name: rl-ngsim
description: >
  BC, CIMRL and SAC trained on NGSIM recordings, evaluated beside the
  expert and IDM on held-out NGSIM files.
seed: 11
scenarios:
  - name: ngsim-held-out
    kind: log_replay
    params:
      format: commonroad
      data_root: ../../shared/data/commonroad
      files: [ngsim/USA_US101-2*, ngsim/USA_Lanker-2_*, ngsim/USA_Peach-4_*]
      ego: every_vehicle
      min_length: 50
      limit: 400
agents:
  - kind: expert
  - kind: constant_velocity
  - kind: idm
  - name: bc-highest
    kind: bc_highest
    params: &bc
      train:
        seed: 7
        steps: 2000
        batch: 64
        lr: 0.001
        step_stride: 5
        data:
          kind: log_replay
          params:
            format: commonroad
            data_root: ../../shared/data/commonroad
            files:
              - ngsim/USA_US101-1*
              - ngsim/USA_US101-3_*
              - ngsim/USA_US101-4_*
              - ngsim/USA_US101-5_*
              - ngsim/USA_US101-6_*
              - ngsim/USA_US101-8_*
              - ngsim/USA_US101-9_*
              - ngsim/USA_Lanker-1_*
              - ngsim/USA_Peach-1_*
              - ngsim/USA_Peach-2_*
              - ngsim/USA_Peach-3_*
  - name: cimrl
    kind: cimrl
    params:
      train:
        priors: bc_heuristic
        iterations: 30
        bc: *bc
        data:
          kind: log_replay
          params:
            format: commonroad
            data_root: ../../shared/data/commonroad
            files: [ngsim/USA_US101-1*, ngsim/USA_US101-3_*, ngsim/USA_US101-4_*, ngsim/USA_US101-5_*,
                    ngsim/USA_US101-6_*, ngsim/USA_US101-8_*, ngsim/USA_US101-9_*, ngsim/USA_Lanker-1_*,
                    ngsim/USA_Peach-1_*, ngsim/USA_Peach-2_*, ngsim/USA_Peach-3_*]
            min_length: 50
  - name: sac
    kind: sac
    params:
      train:
        data:
          kind: log_replay
          params:
            format: commonroad
            data_root: ../../shared/data/commonroad
            files: [ngsim/USA_US101-1*, ngsim/USA_US101-3_*, ngsim/USA_US101-4_*, ngsim/USA_US101-5_*,
                    ngsim/USA_US101-6_*, ngsim/USA_US101-8_*, ngsim/USA_US101-9_*, ngsim/USA_Lanker-1_*,
                    ngsim/USA_Peach-1_*, ngsim/USA_Peach-2_*, ngsim/USA_Peach-3_*]
            min_length: 50
tables:
  - name: Learned planners on held-out NGSIM
    kind: summary
    metrics: [log_ade, log_fde, collision, at_fault_collision, offroad, progress_ratio, stuck]
gates:
  - { name: cimrl-collides-less-than-bc, agent: cimrl, metric: collision, below_agent: bc-highest }
  - { name: sac-collides-less-than-bc, agent: sac, metric: collision, below_agent: bc-highest }
