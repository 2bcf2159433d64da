"""Pure-numpy integer kernels, bit-exact with TFLite's BUILTIN_REF (see ../../shared/specs/tflite-int8-kernels.md).

One function per op; the model-dependent constants are computed by `payload.model.ops.prepare`.
"""
