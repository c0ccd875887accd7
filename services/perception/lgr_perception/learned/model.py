"""The network of the `learned` detector: a compact encoder-decoder giving per-pixel classes.

    stem   3x3 stride 2          5 -> w0     (80x60 from the 160x120 input)
    enc1   3x3                   w0 -> w0    80x60
    enc2   3x3 s2, 3x3           w0 -> w1    40x30
    enc3   3x3 s2, 3x3           w1 -> w2    20x15
    enc4   3x3 s2, 3x3 dilated 2 w2 -> w3    10x8   (the context of a whole room)
    context (optional, `Architecture.context`): the mean of enc4 over the whole image, 1x1 to `wd`
    channels, added to the coarsest level (ParseNet's global context: an object that fills the
    view is classified from the whole image, not from its texture alone)
    decoder: FPN-style, a 1x1 lateral of each level to `wd` channels added to the upsampled
    coarser level, then a 3x3; logits (1x1 to the classes) at 80x60 (`OUTPUT_STRIDE` 2 from the
    input, 4 from the camera's 320x240).

Logits stay at 80x60: upsampling 105 class channels to 160x120 (and the loss there) cost 40 % of
a training step and ~50 ms of the 8-view forward pass on the loaded 2-core machine.

Additive skips (FPN) instead of U-Net's concatenation keep the decoder's convolutions at `wd`
channels: most of the cost of a U-Net at this size is its full-width decoder. Conv + BatchNorm +
ReLU throughout; BatchNorm is folded into the convolutions for inference (`fold_batchnorm`).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
from torch import nn
from torch.nn import functional as F

OUTPUT_STRIDE = 2
"""Logits are 1/OUTPUT_STRIDE of the input's size."""


@dataclass(frozen=True)
class Architecture:
    in_channels: int = 5
    classes: int = 105
    widths: tuple[int, int, int, int] = (16, 32, 64, 128)
    decoder_width: int = 24
    context: bool = False

    def __post_init__(self) -> None:
        if len(self.widths) != 4 or any(int(w) < 1 for w in self.widths) or self.decoder_width < 1:
            raise ValueError(f"widths must be 4 channel counts >= 1 and decoder_width >= 1, not "
                             f"{self.widths} / {self.decoder_width}")
        if self.in_channels < 1 or self.classes < 2:
            raise ValueError(f"in_channels must be >= 1 and classes >= 2, not {self.in_channels} / {self.classes}")

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> Architecture:
        return cls(in_channels=int(d["in_channels"]), classes=int(d["classes"]),
                   widths=tuple(int(w) for w in d["widths"]), decoder_width=int(d["decoder_width"]),
                   context=bool(d.get("context", False)))


def _block(cin: int, cout: int, stride: int = 1, dilation: int = 1) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(cin, cout, 3, stride=stride, padding=dilation, dilation=dilation, bias=False),
                         nn.BatchNorm2d(cout), nn.ReLU(inplace=True))


class SegmentationNet(nn.Module):
    def __init__(self, arch: Architecture) -> None:
        super().__init__()
        self.arch = arch
        w0, w1, w2, w3 = arch.widths
        wd = arch.decoder_width
        self.stem = _block(arch.in_channels, w0, stride=2)
        self.enc1 = _block(w0, w0)
        self.enc2 = nn.Sequential(_block(w0, w1, stride=2), _block(w1, w1))
        self.enc3 = nn.Sequential(_block(w1, w2, stride=2), _block(w2, w2))
        self.enc4 = nn.Sequential(_block(w2, w3, stride=2), _block(w3, w3, dilation=2))
        self.lateral = nn.ModuleList([nn.Conv2d(c, wd, 1) for c in (w0, w1, w2, w3)])
        self.smooth = nn.ModuleList([_block(wd, wd) for _ in range(3)])
        self.head = nn.Conv2d(wd, arch.classes, 1)
        self.context = nn.Conv2d(w3, wd, 1) if arch.context else None
        if self.context is not None:  # starts as a no-op: a network without it can be extended
            nn.init.zeros_(self.context.weight)
            nn.init.zeros_(self.context.bias)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(N, in_channels, H, W) -> (N, classes, H/2, W/2) logits (H, W divisible by 2)."""
        f1 = self.enc1(self.stem(x))
        f2 = self.enc2(f1)
        f3 = self.enc3(f2)
        f4 = self.enc4(f3)
        y = self.lateral[3](f4)
        if self.context is not None:
            y = y + self.context(f4.mean(dim=(2, 3), keepdim=True))
        for level, feature in ((2, f3), (1, f2), (0, f1)):
            y = F.interpolate(y, size=feature.shape[-2:], mode="bilinear", align_corners=False)
            y = self.smooth[level](self.lateral[level](feature) + y)
        return self.head(y)


def parameter_count(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())


@torch.no_grad()
def fold_batchnorm(model: nn.Module) -> nn.Module:
    """The same function with each Conv2d + BatchNorm2d pair merged into one biased Conv2d (eval mode)."""
    for module in model.modules():
        if isinstance(module, nn.Sequential):
            layers = list(module)
            for i in range(len(layers) - 1):
                conv, bn = layers[i], layers[i + 1]
                if isinstance(conv, nn.Conv2d) and isinstance(bn, nn.BatchNorm2d):
                    scale = bn.weight / torch.sqrt(bn.running_var + bn.eps)
                    fused = nn.Conv2d(conv.in_channels, conv.out_channels, conv.kernel_size, conv.stride,
                                      conv.padding, conv.dilation, conv.groups, bias=True)
                    fused.weight.copy_(conv.weight * scale[:, None, None, None])
                    bias = conv.bias if conv.bias is not None else torch.zeros_like(bn.running_mean)
                    fused.bias.copy_((bias - bn.running_mean) * scale + bn.bias)
                    module[i] = fused
                    module[i + 1] = nn.Identity()
    return model
