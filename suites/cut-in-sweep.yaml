# Cut-in sweep: constant velocity and IDM against synthetic cut-ins over a
# grid of initial gaps (3, 8 and 15 m from the ego's front to the cutter's
# rear when the manoeuvre starts) and cutter speeds relative to the ego.
# `sweep:` expands the source into one source per combination, named
# `cut-in[initial_gap=..,relative_speed=..]`, so the report's per-source
# table is the sweep; each scene also carries cut_in:unavoidable or
# cut_in:avoidable and bucketed parameter tags. The base corpus is freeway
# traffic (straight, curved and merge roads) without the generator's own
# events, so the injected cut-in is the event.
name: cut-in-sweep
description: >
  IDM and constant velocity on synthetic cut-ins (kind: cut_in), 100
  freeway scenes per grid point: gaps 3, 8 and 15 m x cutter 2 m/s slower
  or as fast as the ego; 1.5-3 s lateral move, braking 0-2 m/s^2 after.
seed: 7
scenarios:
  - name: cut-in
    kind: cut_in
    count: 100
    params:
      base:
        kind: procedural
        params:
          families: { straight: 1, curved: 1, merge: 1, intersection: 0 }
          event_probability: { hard_brake: 0, cut_in: 0, stalled: 0 }
      side: either
      lateral_duration: { min: 1.5, max: 3 }
      brake_after: { min: 0, max: 2 }
      start_time: { min: 0.5, max: 3 }
    sweep:
      initial_gap: [3, 8, 15]
      relative_speed: [-2, 0]
agents:
  - kind: constant_velocity
  - kind: idm
tables:
  - name: Cut-in sweep (all grid points)
    kind: summary
    metrics: [collision, at_fault_collision, offroad, progress_ratio, stuck]
