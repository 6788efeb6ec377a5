# NGSIM recordings in CommonRoad XML (shared/data/commonroad: US101,
# Lankershim, Peachtree; SOURCES.md): every recorded vehicle valid at the
# current index (step 10, one second of history) with at least 5 s of
# unbroken log becomes the ego of one scene; the scene runs to the ego's last
# logged step (episodes end where the ego leaves the recording). Set-based
# `_S-` files are skipped (reported on stderr). Needs the real data: exit
# code 2 with "data folder is missing" without it.
# Offroad: the road edges are the outline of the OSM-derived lanelets
# (CommonRoad reader); the expert is offroad on ~15% of egos, every logged
# excursion under 1.3 m (box corners over the outermost lane bound, NGSIM
# positions vs OSM geometry), so read small offroad rates here with that
# floor in mind.
name: ngsim
description: >
  Non-learned agents on NGSIM (CommonRoad 2020a) scenes, each recorded
  vehicle with a 5 s future as the ego, log-playback traffic.
seed: 11
scenarios:
  - name: ngsim
    kind: log_replay
    params:
      format: commonroad
      data_root: ../../shared/data/commonroad
      ego: every_vehicle
      min_length: 50
agents:
  - kind: expert
  - kind: constant_velocity
  - kind: idm
tables:
  - name: NGSIM (CommonRoad)
    kind: summary
    metrics: [log_ade, collision, offroad, progress_ratio, stuck]
