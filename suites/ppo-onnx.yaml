# The PPO policy of examples/python/ppo.py, trained in Python (PyTorch) on
# harness.VecEnv and exported to ONNX, as a `kind: onnx` row beside the
# rows of suites/waymax.yaml it should be read against (expert, constant
# velocity, IDM, BC highest prob, CIMRL; BC and CIMRL with waymax.yaml's
# params, so they load the same cached checkpoints) on the same 400
# procedural scenes (seed 2024; PPO trains on seed 7's). The three commands
# (README, "From Python"):
#   python examples/python/ppo.py          # train + export out/ppo/ppo.onnx
#   python examples/python/ppo.py --export-only   # export again from out/ppo/ppo.pt
#   harness run suites/ppo-onnx.yaml
# Without out/ppo/ppo.onnx the suite exits 2 naming the missing file.
name: ppo-onnx
description: >
  A PyTorch PPO policy exported to ONNX (examples/python/ppo.py) on the
  Waymax comparison's 400 procedural scenes, beside the expert, constant
  velocity, IDM, BC and CIMRL.
seed: 2024
scenarios:
  - name: procedural
    kind: procedural
    count: 400
agents:
  - kind: expert
  - kind: constant_velocity
  - kind: idm
  - name: bc-highest
    kind: bc_highest
    params:
      train: { scenes: 200, seed: 7, steps: 1500, batch: 64, lr: 0.001 }
  - name: cimrl
    kind: cimrl
    params:
      train: { priors: bc_heuristic, iterations: 30, eps_risk: 0.05, imitation_weight: 1.0, task_logit_scale: 10 }
  - name: ppo
    kind: onnx
    params:
      model: ../out/ppo/ppo.onnx
tables:
  - name: Waymax comparison
    kind: summary
    metrics: [log_ade, collision, offroad]
  - name: All metrics
    kind: summary
    metrics: [log_ade, log_fde, collision, at_fault_collision, offroad, kinematic_infeasible, progress_ratio, stuck, sdc_wrongway, sdc_off_route, sdc_progression, flagged]
gates:
  - { name: ppo-actions-finite, agent: ppo, metric: flagged, max: 0.0 }
