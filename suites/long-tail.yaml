# Long-tail mining: expert-free agents on the 5% hardest scenes of a
# 2000-scene procedural corpus (kind: long_tail, scored by time-to-collision,
# required deceleration, closest approach, nearby lane changes, density and
# manoeuvre rarity on the log) against a random 5% of the same corpus
# (selection: random). Both sources tag their scenes with the mined scores
# (mined:score=..., mined:ttc=..., ...), so the per-source and per-tag
# breakdowns show where the mined set is harder.
name: long-tail
description: >
  Constant velocity and IDM on the mined top 5% versus a random 5% of the
  default procedural corpus (2000 scenes each, 100 selected).
seed: 42
scenarios:
  - name: mined-top-5pct
    kind: long_tail
    params:
      base: { kind: procedural, count: 2000 }
      top_percent: 5
  - name: random-5pct
    kind: long_tail
    params:
      base: { kind: procedural, count: 2000 }
      top_percent: 5
      selection: random
agents:
  - kind: constant_velocity
  - kind: idm
tables:
  - name: Long tail (both sources)
    kind: summary
    metrics: [collision, at_fault_collision, offroad, progress_ratio, stuck]
  - name: Relative to IDM
    kind: relative
    baseline: idm
    metrics: [collision, offroad, stuck]
