"""Model runtime: .tflite reader, numpy Edge TPU op emulator, executor and inference backends."""

# The inference backends `open_backend` knows, as config `model.backend` and the CLI's --backend accept them.
BACKEND_KINDS = ("auto", "edgetpu", "litert", "numpy")
