"""Model runtime: .tflite reader, numpy Edge TPU op emulator, executor and inference backends."""
