"""Writes the example ONNX policies of harness-onnx with onnx's helper API
(no torch): deterministic weights from a fixed numpy seed, so running it
again reproduces the committed files byte for byte (python/tests checks).

    python onnx/make_models.py            # writes onnx/models/*.onnx

- ``mlp.onnx``: the documented layout in with a dynamic batch dimension,
  (batch, 2) [accel, curvature] out.
  An ego MLP (ego, cv) beside a masked max-pool over the agents (the
  PointNet/VectorNet pattern exported PyTorch policies use), tanh-scaled to
  +-2 m/s^2 and +-0.02 1/m. Ops: MatMul, Add, Relu, Mul, Unsqueeze,
  ReduceMax, Concat, Tanh (opset 13).
- ``waypoints.onnx``: batch 1, (1, 20, 3) ego-frame waypoints: 2 s at the current
  speed plus a small learned lateral offset (Reshape, Slice, Mul).
- ``bad_input.onnx``: an input named ``speed`` (not an observation key).
- ``bad_output.onnx``: a (1, 3) output (neither layout).
"""

import os
import sys

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

EGO, K, AGENT, HORIZON = 129, 16, 83, 20
HERE = os.path.dirname(os.path.abspath(__file__))


def init(name, array):
    return numpy_helper.from_array(np.asarray(array, dtype=np.float32), name)


def f32(name, shape):
    return helper.make_tensor_value_info(name, TensorProto.FLOAT, shape)


def model(graph):
    m = helper.make_model(graph, producer_name="harness make_models.py", opset_imports=[helper.make_opsetid("", 13)])
    m.ir_version = 8
    onnx.checker.check_model(m)
    return m


def mlp(rng):
    w_ego = rng.normal(0, 0.5 / np.sqrt(EGO + 2), (EGO + 2, 32))
    w_ag = rng.normal(0, 0.5 / np.sqrt(AGENT), (AGENT, 32))
    w_out = rng.normal(0, 0.5 / np.sqrt(64), (64, 2))
    nodes = [
        helper.make_node("Concat", ["ego", "cv"], ["ego_cv"], axis=1),
        helper.make_node("MatMul", ["ego_cv", "w_ego"], ["h0"]),
        helper.make_node("Relu", ["h0"], ["h_ego"]),
        helper.make_node("MatMul", ["agents", "w_ag"], ["a0"]),
        helper.make_node("Relu", ["a0"], ["a1"]),
        helper.make_node("Unsqueeze", ["agent_mask", "axis2"], ["mask3"]),
        helper.make_node("Mul", ["a1", "mask3"], ["a2"]),
        helper.make_node("ReduceMax", ["a2"], ["h_ag"], axes=[1], keepdims=0),
        helper.make_node("Concat", ["h_ego", "h_ag"], ["h"], axis=1),
        helper.make_node("MatMul", ["h", "w_out"], ["o0"]),
        helper.make_node("Add", ["o0", "b_out"], ["o1"]),
        helper.make_node("Tanh", ["o1"], ["o2"]),
        helper.make_node("Mul", ["o2", "scale"], ["action"]),
    ]
    g = helper.make_graph(
        nodes,
        "harness-example-mlp",
        # A dynamic batch dimension, as torch.onnx.export(dynamic_axes=...)
        # writes it: the ONNX agent runs 8 decisions per inference.
        [f32("ego", ["batch", EGO]), f32("agents", ["batch", K, AGENT]), f32("agent_mask", ["batch", K]), f32("cv", ["batch", 2])],
        [f32("action", ["batch", 2])],
        [
            init("w_ego", w_ego),
            init("w_ag", w_ag),
            init("w_out", w_out),
            init("b_out", [0.1, 0.0]),
            init("scale", [2.0, 0.02]),
            numpy_helper.from_array(np.array([2], dtype=np.int64), "axis2"),
        ],
    )
    return model(g)


def waypoints(rng):
    t = 0.1 * np.arange(1, HORIZON + 1, dtype=np.float32)
    # x = vx * t, y = lateral * t^2 (a gentle curve), yaw = 0.
    w_lat = rng.normal(0, 0.01, (EGO, 1))
    nodes = [
        helper.make_node("Slice", ["cv", "s0", "s1", "s_axis"], ["vx"]),  # (1, 1)
        helper.make_node("Mul", ["vx", "t"], ["x"]),  # (1, H)
        helper.make_node("MatMul", ["ego", "w_lat"], ["lat"]),  # (1, 1)
        helper.make_node("Mul", ["lat", "t2"], ["y"]),  # (1, H)
        helper.make_node("Mul", ["x", "zero"], ["yaw"]),
        helper.make_node("Concat", ["x", "y", "yaw"], ["xyz"], axis=0),  # (3, H)
        helper.make_node("Transpose", ["xyz"], ["hxyz"], perm=[1, 0]),  # (H, 3)
        helper.make_node("Reshape", ["hxyz", "shape"], ["trajectory"]),
    ]
    i64 = lambda name, v: numpy_helper.from_array(np.array(v, dtype=np.int64), name)  # noqa: E731
    g = helper.make_graph(
        nodes,
        "harness-example-waypoints",
        [f32("ego", [1, EGO]), f32("cv", [1, 2])],
        [f32("trajectory", [1, HORIZON, 3])],
        [
            i64("s0", [0]),
            i64("s1", [1]),
            i64("s_axis", [1]),
            init("t", t[None, :]),
            init("t2", (t * t)[None, :]),
            init("w_lat", w_lat),
            init("zero", [0.0]),
            i64("shape", [1, HORIZON, 3]),
        ],
    )
    return model(g)


def bad_input():
    g = helper.make_graph(
        [helper.make_node("Mul", ["speed", "k"], ["action"])],
        "bad-input",
        [f32("speed", [1, 2])],
        [f32("action", [1, 2])],
        [init("k", [1.0, 1.0])],
    )
    return model(g)


def bad_output():
    g = helper.make_graph(
        [helper.make_node("Slice", ["ego", "s0", "s1", "ax"], ["action"])],
        "bad-output",
        [f32("ego", [1, EGO])],
        [f32("action", [1, 3])],
        [numpy_helper.from_array(np.array(v, dtype=np.int64), n) for n, v in [("s0", [0]), ("s1", [3]), ("ax", [1])]],
    )
    return model(g)


def build():
    rng = np.random.default_rng(16)
    return {
        "mlp.onnx": mlp(rng),
        "waypoints.onnx": waypoints(rng),
        "bad_input.onnx": bad_input(),
        "bad_output.onnx": bad_output(),
    }


def main(out_dir):
    os.makedirs(out_dir, exist_ok=True)
    for name, m in build().items():
        with open(os.path.join(out_dir, name), "wb") as f:
            f.write(m.SerializeToString())
        print("wrote", os.path.join(out_dir, name))


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else os.path.join(HERE, "models"))
