"""The paper's Edge-TPU U-Net as a Keras model, with named presets and variants.

Architecture facts come from the author's `train_unet_coral.py` (shared/specs/peers-and-limits.md
§1.2): fixed 512x512x1 input with batch 1; encoder stages of two 3x3 convs + PReLU and a 2x2
max-pool; a bridge (16 filters in the author's code, a slip for 128 that the `paper` preset keeps);
decoder stages of a 3x3 stride-2 transpose conv (no activation), concatenation with the skip and
two 3x3 convs + PReLU; no batch norm; Dropout(0.2) and a 1x1 conv head.

PReLU is the Edge TPU's stand-in for leaky ReLU: alpha is fixed (non-trainable) and shared over
H and W (`shared_axes=[1, 2]`) so the converter emits a `[1, 1, C]` alpha the Edge TPU accepts.
The author left alpha at its zero initializer, i.e. plain ReLU; `alpha` is a spec field here.

TensorFlow is imported inside the functions that need it: this module is importable (for the
spec dataclasses and the MAC arithmetic) without it.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import keras

HEADS = ("softmax", "logistic")


@dataclass(frozen=True)
class UNetSpec:
    """Everything that decides the network's graph. `filters`: one width per encoder stage."""

    name: str = "paper"
    height: int = 512
    width: int = 512
    channels: int = 1
    filters: tuple[int, ...] = (8, 16, 32, 64)
    bridge: int = 16
    head: str = "softmax"
    alpha: float = 0.0
    dropout: float = 0.2
    batch_size: int | None = 1

    def __post_init__(self) -> None:
        if self.head not in HEADS:
            raise ValueError(f"head must be one of {HEADS}, not {self.head!r}")
        if not self.filters or min(self.filters) < 1 or self.bridge < 1:
            raise ValueError("filters and bridge must be positive")
        step = 2 ** len(self.filters)
        if self.height % step or self.width % step:
            raise ValueError(
                f"input {self.height}x{self.width} must be divisible by 2^{len(self.filters)}={step} "
                f"for {len(self.filters)} pooling stages"
            )

    @property
    def classes(self) -> int:
        """Output channels: 2 (danger, safe) for softmax, 1 (P(safe)) for logistic."""
        return 2 if self.head == "softmax" else 1

    def widened(self, multiplier: float) -> UNetSpec:
        """Every stage and the bridge scaled by `multiplier` (rounded, at least 1)."""
        return replace(
            self,
            filters=tuple(max(1, round(f * multiplier)) for f in self.filters),
            bridge=max(1, round(self.bridge * multiplier)),
        )

    def at_size(self, height: int, width: int | None = None) -> UNetSpec:
        """Same weights layout at another input size (the network is fully convolutional)."""
        return replace(self, height=height, width=width if width is not None else height)


PRESETS: dict[str, UNetSpec] = {
    "paper": UNetSpec(name="paper"),
    "3stage": UNetSpec(name="3stage", filters=(8, 16, 32), bridge=16),
    "wide": UNetSpec(name="wide").widened(1.5),
    "bridge128": UNetSpec(name="bridge128", bridge=128),
    "logistic": UNetSpec(name="logistic", head="logistic"),
}


def preset(name: str, *, multiplier: float = 1.0, **overrides: Any) -> UNetSpec:
    """A named preset, optionally widened and with fields overridden (e.g. bridge=128, head=...)."""
    if name not in PRESETS:
        raise KeyError(f"unknown preset {name!r}; choose from {', '.join(PRESETS)}")
    spec = PRESETS[name]
    if multiplier != 1.0:
        spec = spec.widened(multiplier)
    return replace(spec, **overrides) if overrides else spec


def build_unet(spec: UNetSpec, seed: int | None = None) -> keras.Model:
    """The Keras model for `spec`; `seed` makes the initial weights reproducible."""
    import keras
    from keras import layers

    if seed is not None:
        keras.utils.set_random_seed(seed)

    def prelu(name: str) -> layers.Layer:
        return layers.PReLU(
            alpha_initializer=keras.initializers.Constant(spec.alpha),
            shared_axes=[1, 2],
            trainable=False,
            name=name,
        )

    def double_conv(x: Any, filters: int, tag: str) -> Any:
        for i in (1, 2):
            x = layers.Conv2D(filters, 3, padding="same", name=f"{tag}_conv{i}")(x)
            x = prelu(f"{tag}_prelu{i}")(x)
        return x

    inputs = keras.Input(
        shape=(spec.height, spec.width, spec.channels), batch_size=spec.batch_size, name="image"
    )
    x = inputs
    skips = []
    for i, f in enumerate(spec.filters):
        x = double_conv(x, f, f"down{i}")
        skips.append(x)
        x = layers.MaxPooling2D(2, name=f"down{i}_pool")(x)
    x = double_conv(x, spec.bridge, "bridge")
    for i, f in reversed(list(enumerate(spec.filters))):
        # No fused activation: a fused one makes TRANSPOSE_CONV v4 (see the kernels spec §4).
        x = layers.Conv2DTranspose(f, 3, strides=2, padding="same", name=f"up{i}_tconv")(x)
        x = layers.Concatenate(name=f"up{i}_concat")([x, skips[i]])
        x = double_conv(x, f, f"up{i}")
    if spec.dropout > 0:
        x = layers.Dropout(spec.dropout, name="dropout")(x)
    activation = "softmax" if spec.head == "softmax" else "sigmoid"
    outputs = layers.Conv2D(spec.classes, 1, activation=activation, name="head")(x)
    return keras.Model(inputs, outputs, name=f"unet_{spec.name}")


def conv_macs(h_out: int, w_out: int, k: int, c_in: int, c_out: int) -> int:
    """Multiply-accumulates of a k x k convolution producing h_out x w_out x c_out."""
    return h_out * w_out * k * k * c_in * c_out


def count_macs(spec: UNetSpec) -> int:
    """MACs of one forward pass, from the spec alone (convs and transpose convs; the rest is O(HWC)).

    A transpose conv scatters each input pixel through the whole k x k kernel, so its MACs are
    counted over the input grid: h_in * w_in * k * k * c_in * c_out.
    """
    h, w, c = spec.height, spec.width, spec.channels
    total = 0
    skips = []
    for f in spec.filters:
        total += conv_macs(h, w, 3, c, f) + conv_macs(h, w, 3, f, f)
        skips.append(f)
        c = f
        h, w = h // 2, w // 2
    total += conv_macs(h, w, 3, c, spec.bridge) + conv_macs(h, w, 3, spec.bridge, spec.bridge)
    c = spec.bridge
    for f in reversed(spec.filters):
        total += conv_macs(h, w, 3, c, f)  # tconv over the input grid
        h, w = h * 2, w * 2
        total += conv_macs(h, w, 3, f + f, f) + conv_macs(h, w, 3, f, f)
        c = f
    total += conv_macs(h, w, 1, c, spec.classes)
    return total


def count_params(spec: UNetSpec) -> int:
    """Trainable + frozen parameters (weights, biases, PReLU alphas), from the spec alone."""

    def conv(k: int, c_in: int, c_out: int) -> int:
        return k * k * c_in * c_out + c_out

    c = spec.channels
    total = 0
    for f in spec.filters:
        total += conv(3, c, f) + f + conv(3, f, f) + f
        c = f
    b = spec.bridge
    total += conv(3, c, b) + b + conv(3, b, b) + b
    c = b
    for f in reversed(spec.filters):
        total += conv(3, c, f) + conv(3, 2 * f, f) + f + conv(3, f, f) + f
        c = f
    return total + conv(1, c, spec.classes)
