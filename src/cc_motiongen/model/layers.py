"""Batch-invariant temporal layers: the oneDNN convolution and linear map the U-Net is built of.

Layout: inside the network activations are ``(B, C, 1, T)`` in channels-last memory (time-major
per sample), converted once at the input and the output (:func:`to_internal`,
:func:`to_external`); oneDNN's convolutions run faster on it than on ``(B, C, T)`` (docs/model.md).

Kernels: every convolution and linear map calls the oneDNN kernel directly
(:func:`temporal_conv`). ``F.conv1d`` and ``nn.Linear`` switch CPU kernels with the batch size and
thread count, which round differently, so a candidate's output would depend on how many
candidates share its batch. Off CPU (or in float64) the same layout runs ``F.conv2d``.

Also here: :class:`CastParameters`, which keeps a layer's kernel converted to that layout and
compute dtype across inference calls, and the FLOP formulas that teach
``torch.utils.flop_counter`` the two kernels it does not know. This file imports only torch.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn
from torch.utils.flop_counter import (
    conv_flop_count,
    flop_registry,
    register_flop_formula,
    sdpa_flop_count,
)

_ONEDNN_DTYPES = (torch.float32, torch.bfloat16, torch.float16)


def onednn_dtype(x: Tensor) -> torch.dtype | None:
    """The dtype the direct oneDNN path computes ``x`` in, or None where it does not apply."""
    if x.device.type != "cpu" or not torch.backends.mkldnn.is_available():
        return None
    dtype = torch.get_autocast_dtype("cpu") if torch.is_autocast_enabled("cpu") else x.dtype
    return dtype if dtype in _ONEDNN_DTYPES else None


def to_internal(x: Tensor) -> Tensor:
    """``(B, C, T)`` -> ``(B, C, 1, T)`` in channels-last memory, the layout inside the U-Net."""
    return x.unsqueeze(2).contiguous(memory_format=torch.channels_last)


def to_external(h: Tensor) -> Tensor:
    """``(B, C, 1, T)`` -> contiguous ``(B, C, T)``."""
    return h.squeeze(2).contiguous()


def temporal_conv(
    x: Tensor, weight: Tensor, bias: Tensor | None, stride: int, padding: int
) -> Tensor:
    """Convolution along time of ``(B, Cin, 1, T)`` with a ``(Cout, Cin, 1, k)`` kernel.

    On CPU the oneDNN kernel is called directly, the same kernel for every batch size, in the
    dtype of :func:`onednn_dtype` (under autocast the autocast dtype, as autocast does for
    convolutions; ``weight`` and ``bias`` must already be in it). Elsewhere ``F.conv2d``.
    """
    dtype = onednn_dtype(x)
    if dtype is None:
        return F.conv2d(x, weight, bias, (1, stride), (0, padding))
    return torch.ops.aten.mkldnn_convolution(
        x.to(dtype), weight, bias, [0, padding], [1, stride], [1, 1], 1
    )


def _version(tensor: Tensor) -> int:
    """In-place modification counter; inference tensors (made under inference_mode) have none."""
    try:
        return tensor._version
    except RuntimeError:
        return -1


def conv_weight(weight: Tensor, dtype: torch.dtype | None) -> Tensor:
    """A ``(Cout, Cin, k)`` weight as a ``(Cout, Cin, 1, k)`` channels-last kernel in ``dtype``."""
    weight = weight.unsqueeze(2).contiguous(memory_format=torch.channels_last)
    return weight if dtype is None else weight.to(dtype)


class CastParameters:
    """A layer's kernel and bias as :func:`temporal_conv` takes them (4-D channels-last, compute
    dtype). For inference (no grad) they are kept while the parameters are unchanged, instead of
    being converted at every call; in training autograd must see the conversion."""

    def __init__(self) -> None:
        self._key: tuple | None = None
        self._cast: tuple[Tensor, Tensor | None] = ()  # type: ignore[assignment]

    def get(
        self, weight: Tensor, bias: Tensor | None, dtype: torch.dtype | None
    ) -> tuple[Tensor, Tensor | None]:
        if torch.is_grad_enabled():
            return conv_weight(weight, dtype), _cast(bias, dtype)
        key = (dtype, weight.data_ptr(), _version(weight), None if bias is None else _version(bias))
        if key != self._key:
            self._cast = (conv_weight(weight.detach(), dtype), _cast(_detach(bias), dtype))
            self._key = key
        return self._cast


def _cast(x: Tensor | None, dtype: torch.dtype | None) -> Tensor | None:
    return x if x is None or dtype is None else x.to(dtype)


def _detach(x: Tensor | None) -> Tensor | None:
    return None if x is None else x.detach()


def _onednn_conv_flops(
    x_shape: list[int], w_shape: list[int], *args: object, out_shape: list[int], **kwargs: object
) -> int:
    """FLOPs of the direct oneDNN call, counted like any convolution (2 per MAC)."""
    return conv_flop_count(x_shape, w_shape, out_shape)


def _cpu_flash_attention_flops(
    q_shape: list[int], k_shape: list[int], v_shape: list[int], *args: object, **kwargs: object
) -> int:
    """FLOPs of PyTorch's fused CPU attention kernel (QK^T and AV, 2 per MAC)."""
    return sdpa_flop_count(q_shape, k_shape, v_shape)


# torch.utils.flop_counter knows neither kernel; without these our FLOPs would be under-counted.
for _op, _formula in (
    (torch.ops.aten.mkldnn_convolution, _onednn_conv_flops),
    (torch.ops.aten._scaled_dot_product_flash_attention_for_cpu, _cpu_flash_attention_flops),
):
    if _op not in flop_registry:
        register_flop_formula(_op)(_formula)


class Conv(nn.Conv1d):
    """A 'same'-padded temporal convolution ``(B, Cin, 1, T) -> (B, Cout, 1, T / stride)``;
    ``(B, Cin, T)`` inputs are converted in and out. Its weights are ``nn.Conv1d``'s."""

    def __init__(
        self,
        in_channels: int,
        out_channels: int,
        kernel: int = 1,
        stride: int = 1,
        bias: bool = True,
    ):
        super().__init__(
            in_channels, out_channels, kernel, stride=stride, padding=kernel // 2, bias=bias
        )
        self._cast = CastParameters()

    def forward(self, x: Tensor) -> Tensor:
        if x.ndim == 3:
            return to_external(self(to_internal(x)))
        weight, bias = self._cast.get(self.weight, self.bias, onednn_dtype(x))
        return temporal_conv(x, weight, bias, self.stride[0], self.kernel_size[0] // 2)


class Linear(nn.Linear):
    """``(B, Cin) -> (B, Cout)`` through the same batch-invariant kernel (a length-1 conv)."""

    def __init__(self, in_features: int, out_features: int) -> None:
        super().__init__(in_features, out_features)
        self._cast = CastParameters()

    def forward(self, x: Tensor) -> Tensor:
        weight, bias = self._cast.get(self.weight.unsqueeze(-1), self.bias, onednn_dtype(x))
        out = temporal_conv(x[:, :, None, None], weight, bias, 1, 0)
        return out.reshape(x.shape[0], -1)
