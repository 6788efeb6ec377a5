# Composition example (docs/scenarios.md, "Composing suites"): the quick
# suite's procedural corpus by include, a weighted mix of freeway traffic
# and synthetic cut-ins sharing one count, and a seeded random sweep of
# the cut-in gap (which also writes sweep-initial_gap.png).
name: composed
description: >
  Constant velocity and IDM on the quick corpus (included), a 3:1 mix of
  freeway scenes and cut-ins, and 6 random cut-in gaps.
seed: 17
scenarios:
  - include: quick.yaml
  - name: blend
    kind: mix
    count: 40
    mix:
      - name: freeway
        kind: procedural
        weight: 3
        params:
          families: { straight: 1, curved: 1, merge: 1, intersection: 0 }
      - name: cut-ins
        kind: cut_in
        weight: 1
        params:
          base:
            kind: procedural
            params:
              families: { straight: 1, curved: 1, merge: 1, intersection: 0 }
              event_probability: { hard_brake: 0, cut_in: 0, stalled: 0 }
  - name: gap
    kind: cut_in
    count: 30
    params:
      base:
        kind: procedural
        params:
          families: { straight: 1, curved: 1, merge: 1, intersection: 0 }
          event_probability: { hard_brake: 0, cut_in: 0, stalled: 0 }
      relative_speed: { min: -3, max: 0 }
    sweep:
      random: 6
      params:
        initial_gap: { min: 2, max: 20 }
agents:
  - kind: constant_velocity
  - kind: idm
tables:
  - name: Composed suite
    kind: summary
    metrics: [collision, at_fault_collision, offroad, progress_ratio, stuck]
