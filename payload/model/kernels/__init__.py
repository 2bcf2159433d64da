"""Pure-numpy integer kernels, bit-exact with TFLite's BUILTIN_REF.

Specification: ../shared/specs/tflite-int8-kernels.md (beside the repository).

One function per op; the model-dependent constants are computed by `payload.model.ops.prepare`.
"""
