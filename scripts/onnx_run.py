#!/usr/bin/env python3
"""Runs an ONNX model with ONNX Runtime (CPU) on raw float32 inputs.

Usage: onnx_run.py MODEL OUT_DIR NAME=FILE:D0xD1x... [NAME=FILE:SHAPE ...]

Each input is a little-endian float32 file of the given shape; each output is written to
OUT_DIR/<output name>.f32 (float32, row-major) and its shape to OUT_DIR/<output name>.shape.
monoba's ONNX export test runs its exported models through this against its own forward pass.
"""
import os
import sys

import numpy as np
import onnxruntime as ort


def main(argv):
    if len(argv) < 4:
        sys.exit(__doc__)
    model, out_dir, specs = argv[1], argv[2], argv[3:]
    feeds = {}
    for spec in specs:
        name, rest = spec.split("=", 1)
        path, shape = rest.rsplit(":", 1)
        dims = [int(d) for d in shape.split("x")]
        feeds[name] = np.fromfile(path, dtype="<f4").reshape(dims)
    options = ort.SessionOptions()
    # The reference must be the graph as written: no fused or reordered arithmetic.
    options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_DISABLE_ALL
    session = ort.InferenceSession(model, options, providers=["CPUExecutionProvider"])
    names = [o.name for o in session.get_outputs()]
    for name, value in zip(names, session.run(names, feeds)):
        value = np.ascontiguousarray(value, dtype="<f4")
        value.tofile(os.path.join(out_dir, name + ".f32"))
        with open(os.path.join(out_dir, name + ".shape"), "w") as f:
            f.write("x".join(str(d) for d in value.shape))


if __name__ == "__main__":
    main(sys.argv)
