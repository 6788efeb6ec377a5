# BC trained on NGSIM (issue 4): the BC agents train on the NGSIM
# recordings of US101 1, 3-18, Lankershim 1 and Peachtree 1-3 (every
# recorded vehicle of those files is a training example, split 90/10 by
# recording for the open-loop validation), and the suite evaluates them
# on the held-out files of US101 2 and 20-29, Lankershim 2 and
# Peachtree 4 (other recordings, no file in common), each recorded
# vehicle with a 5 s future as the ego, log-playback traffic. Training
# takes a few minutes on 2 cores, once: the checkpoint is cached under a
# key that hashes the selected files' content.
#
# Paths: every `data_root` here, the training data's included, is relative
# to this file; `--data-root` / HARNESS_DATA_ROOT replace them all. Without
# the data: exit code 2, "data folder is missing".
# Caveat (as suites/ngsim.yaml): offroad measures the OSM lanelet coverage
# more than driving; read log ADE, collision and progress.
name: bc-ngsim
description: >
  BC (highest prob and sample) trained on NGSIM recordings, beside the
  expert and IDM, on held-out NGSIM files.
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
  - name: bc-sample
    kind: bc_sample
    params: *bc
tables:
  - name: BC on held-out NGSIM
    kind: summary
    metrics: [log_ade, log_fde, collision, at_fault_collision, offroad, kinematic_infeasible, progress_ratio, stuck]
