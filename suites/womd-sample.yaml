# Real WOMD scenes (the six GPUDrive/Nocturne JSON samples of
# shared/data/womd-json, SOURCES.md): expert, constant velocity and IDM in
# closed loop from step 10 for 80 steps, log-playback traffic. Every moving
# vehicle with a full 8 s logged future is an ego in turn (the two Nocturne
# files name no SDC), so the suite is more than six episodes. Needs the real
# data: resolves to exit code 2 with "data folder is missing" without it.
name: womd-sample
description: >
  Non-learned agents on the real WOMD JSON samples (GPUDrive and Nocturne
  conversions), every moving vehicle with a full logged future as the ego.
seed: 7
scenarios:
  - name: womd-json
    kind: log_replay
    params:
      format: womd_json
      data_root: ../../shared/data/womd-json
      ego: every_vehicle
      min_length: 81
      object_types: [vehicle]
agents:
  - kind: expert
  - kind: constant_velocity
  - kind: idm
tables:
  - name: Real WOMD samples
    kind: summary
    metrics: [log_ade, collision, offroad, progress_ratio, stuck]
