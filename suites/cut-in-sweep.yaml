# Cut-in sweep: constant velocity and IDM against synthetic cut-ins at three
# initial gaps (3, 8 and 15 m from the ego's front to the cutter's rear when
# the manoeuvre starts). One source per gap, so the per-source breakdown of
# the report is the sweep; each scene also carries cut_in:unavoidable or
# cut_in:avoidable and bucketed parameter tags for the per-tag breakdown.
# The base corpus is freeway traffic (straight, curved and merge roads)
# without the generator's own events, so the injected cut-in is the event.
name: cut-in-sweep
description: >
  IDM and constant velocity on synthetic cut-ins (kind: cut_in) over 100
  freeway scenes per gap value: gaps 3, 8 and 15 m, cutter 0-3 m/s slower
  than the ego, 1.5-3 s lateral move, braking 0-2 m/s^2 after the cut.
seed: 7
scenarios:
  - name: cut-in-gap-3m
    kind: cut_in
    count: 100
    params:
      base:
        kind: procedural
        params:
          families: { straight: 1, curved: 1, merge: 1, intersection: 0 }
          event_probability: { hard_brake: 0, cut_in: 0, stalled: 0 }
      side: either
      initial_gap: 3
      relative_speed: { min: -3, max: 0 }
      lateral_duration: { min: 1.5, max: 3 }
      brake_after: { min: 0, max: 2 }
      start_time: { min: 0.5, max: 3 }
  - name: cut-in-gap-8m
    kind: cut_in
    count: 100
    params:
      base:
        kind: procedural
        params:
          families: { straight: 1, curved: 1, merge: 1, intersection: 0 }
          event_probability: { hard_brake: 0, cut_in: 0, stalled: 0 }
      side: either
      initial_gap: 8
      relative_speed: { min: -3, max: 0 }
      lateral_duration: { min: 1.5, max: 3 }
      brake_after: { min: 0, max: 2 }
      start_time: { min: 0.5, max: 3 }
  - name: cut-in-gap-15m
    kind: cut_in
    count: 100
    params:
      base:
        kind: procedural
        params:
          families: { straight: 1, curved: 1, merge: 1, intersection: 0 }
          event_probability: { hard_brake: 0, cut_in: 0, stalled: 0 }
      side: either
      initial_gap: 15
      relative_speed: { min: -3, max: 0 }
      lateral_duration: { min: 1.5, max: 3 }
      brake_after: { min: 0, max: 2 }
      start_time: { min: 0.5, max: 3 }
agents:
  - kind: constant_velocity
  - kind: idm
tables:
  - name: Cut-in sweep (all gaps)
    kind: summary
    metrics: [collision, at_fault_collision, offroad, progress_ratio, stuck]
