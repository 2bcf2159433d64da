"""Model tools: the U-Net builder, training, full-integer conversion, Edge TPU compile (TensorFlow)."""
