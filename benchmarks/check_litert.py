"""Can ai-edge-litert run mediapipe 0.10.21's bundled face models? (ADR 012)

Loads each .tflite file from the installed mediapipe package with ``ai_edge_litert`` and runs it once on
random input, printing its input/output shapes and time, or the error. Needs ``pip install ai-edge-litert``
(not a dependency of anatoface).

Usage::

    python benchmarks/check_litert.py
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

MODELS = ("modules/face_detection/face_detection_short_range.tflite",
          "modules/face_landmark/face_landmark.tflite",
          "modules/face_landmark/face_landmark_with_attention.tflite")


def main() -> None:
    import mediapipe
    from ai_edge_litert.interpreter import Interpreter

    root = Path(mediapipe.__file__).parent
    for rel in MODELS:
        try:
            it = Interpreter(model_path=str(root / rel))
            it.allocate_tensors()
            inp = it.get_input_details()[0]
            it.set_tensor(inp["index"], np.random.default_rng(0).random(inp["shape"]).astype(np.float32))
            t = time.perf_counter()
            it.invoke()
            ms = 1e3 * (time.perf_counter() - t)
            outs = [o["shape"].tolist() for o in it.get_output_details()]
            print(f"{rel}: runs; input {inp['shape'].tolist()}, outputs {outs}, {ms:.1f} ms")
        except Exception as exc:  # report whatever the runtime says
            print(f"{rel}: fails: {type(exc).__name__}: {str(exc).splitlines()[0][:200]}")


if __name__ == "__main__":
    main()
