"""NanoDet-g in torch, the graph of `weights/nanodet.onnx` module by module, for fine-tuning.

    model = NanoDetG()
    load_onnx_weights(model, shipped_weights())            # the converted weights, by name
    heads = model(batch)                                   # [(cls (B, N, 80), reg (B, N, 44))] per stride
    write_onnx(model, shipped_weights(), out_path)         # the same graph with the tuned weights

The structure is NanoDet's (RangiLyu/nanodet v0.x: `CustomCspNet`, `PAN`, `NanoDetHead` with
`share_cls_reg`, one stacked conv), with BatchNorm folded into the convolutions as in the converted
graph, LeakyReLU 0.1 everywhere but the laterals and the last 1x1s:

- stem: 3x3 conv 3 -> 32, stride 2; 3x3 max-pool, stride 2;
- four CSP stages of 32 / 64 / 128 / 256 channels (1 / 2 / 2 / 3 tiny residual blocks; the last
  three start with a stride-2 conv), each ending in a concatenation that doubles the channels: the
  outputs of the last three (128, 256, 512 channels at strides 8, 16, 32) feed the neck;
- PAN: 1x1 laterals to 128 channels, top-down (bilinear x2, add), then bottom-up (bilinear x0.5, add);
- per stride a head: 3x3 conv 128 -> 128, then a 1x1 to 80 class logits (through a sigmoid) and
  44 side logits.

`ONNX_CONVS` names, for each convolution of the module, the ONNX initializers it takes
(`Conv_<k>.weight` and `.bias`, names the conversion gives by the graph's structure); a test checks
that the module and onnxruntime agree on rendered views.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from lgr_perception.nanodet.decode import BINS, NUM_CLASSES, STRIDES

SLOPE = 0.1


class Conv(nn.Module):
    """A convolution with its (folded) bias, then LeakyReLU unless `act` is False."""

    def __init__(self, cin: int, cout: int, kernel: int = 3, stride: int = 1, act: bool = True) -> None:
        super().__init__()
        self.conv = nn.Conv2d(cin, cout, kernel, stride, padding=kernel // 2, bias=True)
        self.act = act

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.conv(x)
        return F.leaky_relu(x, SLOPE) if self.act else x


class TinyResBlock(nn.Module):
    def __init__(self, channels: int) -> None:
        super().__init__()
        self.in_conv = Conv(channels, channels // 2)
        self.mid_conv = Conv(channels // 2, channels // 2)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.in_conv(x)
        return torch.cat([self.mid_conv(x), x], dim=1)


class CspBlock(nn.Module):
    def __init__(self, channels: int, blocks: int, stride: int) -> None:
        super().__init__()
        self.in_conv = Conv(channels, channels, stride=stride)
        self.res_blocks = nn.Sequential(*(TinyResBlock(channels) for _ in range(blocks)))
        self.res_out_conv = Conv(channels, channels)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.in_conv(x)
        return torch.cat([self.res_out_conv(self.res_blocks(x)), x], dim=1)


class NanoDetG(nn.Module):
    def __init__(self) -> None:
        super().__init__()
        self.stem = Conv(3, 32, stride=2)
        self.stages = nn.ModuleList([CspBlock(32, 1, 1), CspBlock(64, 2, 2), CspBlock(128, 2, 2), CspBlock(256, 3, 2)])
        self.laterals = nn.ModuleList([Conv(c, 128, kernel=1, act=False) for c in (128, 256, 512)])
        self.head_convs = nn.ModuleList([Conv(128, 128) for _ in STRIDES])
        self.head_outs = nn.ModuleList([Conv(128, NUM_CLASSES + 4 * BINS, kernel=1, act=False) for _ in STRIDES])

    def features(self, image: torch.Tensor) -> list[torch.Tensor]:
        x = F.max_pool2d(self.stem(image), 3, 2, padding=1)
        outs = []
        for k, stage in enumerate(self.stages):
            x = stage(x)
            if k >= 1:
                outs.append(x)
        p3, p4, p5 = (lateral(f) for lateral, f in zip(self.laterals, outs))
        p4 = p4 + F.interpolate(p5, scale_factor=2.0, mode="bilinear", align_corners=False)
        p3 = p3 + F.interpolate(p4, scale_factor=2.0, mode="bilinear", align_corners=False)
        p4 = p4 + F.interpolate(p3, scale_factor=0.5, mode="bilinear", align_corners=False)
        p5 = p5 + F.interpolate(p4, scale_factor=0.5, mode="bilinear", align_corners=False)
        return [p3, p4, p5]

    def forward(self, image: torch.Tensor, logits: bool = False) -> list[tuple[torch.Tensor, torch.Tensor]]:
        """Per stride (class scores or, with `logits`, class logits (B, N, 80); side logits (B, N, 44)),
        cells row by row: the ONNX graph's outputs."""
        heads = []
        for feature, conv, out in zip(self.features(image), self.head_convs, self.head_outs):
            y = out(conv(feature)).flatten(2).transpose(1, 2)
            cls, reg = y[..., :NUM_CLASSES], y[..., NUM_CLASSES:]
            heads.append((cls if logits else torch.sigmoid(cls), reg))
        return heads


def _convs(model: NanoDetG) -> list[tuple[str, nn.Conv2d]]:
    return [(name.removesuffix(".conv"), m) for name, m in model.named_modules() if isinstance(m, nn.Conv2d)]


ONNX_CONVS: dict[str, str] = {
    "stem": "Conv_1",
    "stages.0.in_conv": "Conv_6", "stages.0.res_blocks.0.in_conv": "Conv_9",
    "stages.0.res_blocks.0.mid_conv": "Conv_12", "stages.0.res_out_conv": "Conv_16",
    "stages.1.in_conv": "Conv_20", "stages.1.res_blocks.0.in_conv": "Conv_23",
    "stages.1.res_blocks.0.mid_conv": "Conv_26", "stages.1.res_blocks.1.in_conv": "Conv_30",
    "stages.1.res_blocks.1.mid_conv": "Conv_33", "stages.1.res_out_conv": "Conv_37",
    "stages.2.in_conv": "Conv_42", "stages.2.res_blocks.0.in_conv": "Conv_45",
    "stages.2.res_blocks.0.mid_conv": "Conv_48", "stages.2.res_blocks.1.in_conv": "Conv_52",
    "stages.2.res_blocks.1.mid_conv": "Conv_55", "stages.2.res_out_conv": "Conv_59",
    "stages.3.in_conv": "Conv_64", "stages.3.res_blocks.0.in_conv": "Conv_67",
    "stages.3.res_blocks.0.mid_conv": "Conv_70", "stages.3.res_blocks.1.in_conv": "Conv_74",
    "stages.3.res_blocks.1.mid_conv": "Conv_77", "stages.3.res_blocks.2.in_conv": "Conv_81",
    "stages.3.res_blocks.2.mid_conv": "Conv_84", "stages.3.res_out_conv": "Conv_88",
    "laterals.0": "Conv_40", "laterals.1": "Conv_62", "laterals.2": "Conv_91",
    "head_convs.0": "Conv_97", "head_outs.0": "Conv_99",
    "head_convs.1": "Conv_109", "head_outs.1": "Conv_111",
    "head_convs.2": "Conv_121", "head_outs.2": "Conv_123",
}
"""Module convolution -> the ONNX Conv node whose `.weight` and `.bias` it holds."""


def _onnx():
    try:
        import onnx
        from onnx import numpy_helper
    except ImportError as exc:  # the `train` extra
        raise ImportError("reading or writing NanoDet's ONNX weights needs `onnx` "
                          "(pip install -e 'services/perception[train]')") from exc
    return onnx, numpy_helper


def load_onnx_weights(model: NanoDetG, path: Path) -> NanoDetG:
    """Copy the ONNX file's convolution weights into `model` by name; raises ValueError when a
    name is missing or a shape differs."""
    onnx, numpy_helper = _onnx()
    graph = onnx.load(str(path)).graph
    initializers = {i.name: i for i in graph.initializer}
    convs = dict(_convs(model))
    if set(convs) != set(ONNX_CONVS):
        raise ValueError(f"module convolutions {sorted(set(convs) ^ set(ONNX_CONVS))} have no ONNX name")
    with torch.no_grad():
        for name, conv in convs.items():
            for part in ("weight", "bias"):
                key = f"{ONNX_CONVS[name]}.{part}"
                if key not in initializers:
                    raise ValueError(f"{path}: has no {key} (for {name})")
                value = torch.from_numpy(numpy_helper.to_array(initializers[key]).copy())
                target = getattr(conv, part)
                if tuple(value.shape) != tuple(target.shape):
                    raise ValueError(f"{path}: {key} is {tuple(value.shape)}, {name}.{part} {tuple(target.shape)}")
                target.copy_(value)
    return model


def write_onnx(model: NanoDetG, template: Path, out: Path, metadata: dict[str, str] | None = None) -> None:
    """The template's graph (the converted NanoDet) with `model`'s convolution weights, to `out`."""
    onnx, numpy_helper = _onnx()
    proto = onnx.load(str(template))
    index = {i.name: k for k, i in enumerate(proto.graph.initializer)}
    for name, conv in _convs(model):
        for part in ("weight", "bias"):
            key = f"{ONNX_CONVS[name]}.{part}"
            array = getattr(conv, part).detach().cpu().numpy().astype(np.float32)
            proto.graph.initializer[index[key]].CopyFrom(numpy_helper.from_array(array, key))
    for key, value in (metadata or {}).items():
        entry = next((p for p in proto.metadata_props if p.key == key), None) or proto.metadata_props.add()
        entry.key, entry.value = key, value
    onnx.checker.check_model(proto)
    out.write_bytes(proto.SerializeToString())
