# An ONNX policy in a suite (issue 16): the example MLP of harness-onnx
# (onnx/make_models.py; learn's observation encoding in, [accel, curvature]
# out) beside the expert and constant velocity on the quick suite's
# procedural corpus. Swap `model:` for a policy exported from PyTorch or
# JAX with the same input names (docs: onnx/src/lib.rs, README "From Python").
name: onnx
description: >
  A `kind: onnx` agent (tract, in-process) on 48 procedural scenes beside
  the expert and constant velocity. The example model has random weights:
  the suite shows the plumbing, not a good policy.
seed: 42
scenarios:
  - name: procedural
    kind: procedural
    count: 48
agents:
  - kind: expert
  - kind: constant_velocity
  - name: onnx_mlp
    kind: onnx
    params:
      model: ../onnx/models/mlp.onnx
  - name: onnx_waypoints
    kind: onnx
    params:
      model: ../onnx/models/waypoints.onnx
tables:
  - name: Closed-loop summary
    kind: summary
    metrics: [log_ade, collision, offroad, progress_ratio, stuck, flagged]
gates:
  - { name: expert-tracks-log, agent: expert, metric: log_ade, max: 0.05 }
  - { name: onnx-actions-finite, agent: onnx_mlp, metric: flagged, max: 0.0 }
