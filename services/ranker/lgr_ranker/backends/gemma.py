"""Gemma 3 (the text model) in plain torch, read from a GGUF file: what the `llm` backend runs,
with no C++ to build. The file is read here (`read_gguf`), its quantised tensors are dequantised
once to float32 by the `gguf` package (pure Python), and the forward pass and the tokenizer
follow llama.cpp's own (`src/models/gemma3.cpp`, `src/llama-vocab.cpp`): the same token ids as
llama.cpp, and the forward pass of transformers' Gemma 3 to 1e-4 (tests/ranker/test_ranker_gemma.py).
llama.cpp itself rounds the activations to 8 bits inside its quantised products, so its
log-probabilities differ from these by up to a few tenths; `benchmarks/bench_ranker.py llm`
measures how often the answers still agree on the held-in cases (ranker README).

    read_gguf(path)             the metadata, the tensor table and the bytes of a GGUF file
    GemmaModel.load(path)       the weights and hyper-parameters of one Gemma 3 file
    GemmaModel.run(tokens)      one forward pass -> the logits at the last position, and a Prefix
    SpmTokenizer                llama.cpp's SentencePiece (SPM) tokenizer from the file's vocabulary

Only what the ranker needs is here: one sequence at a time, the whole prompt in one pass, the
last position's logits (never 262k-wide rows for every token), a cached prefix for the
continuations of the same prompt (`Prefix`).
"""

from __future__ import annotations

import heapq
import math
import mmap
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

ARCHITECTURE = "gemma3"
# llama.cpp's Gemma 3 constants that the GGUF file does not carry (llama-model.cpp, LLM_ARCH_GEMMA3):
# every sixth layer attends globally, the others within the sliding window; those local layers
# rotate with base 10 000, the global ones with the file's `rope.freq_base`.
SWA_PATTERN = 6
ROPE_BASE_LOCAL = 10_000.0


class GgufError(Exception):
    """The file is not a Gemma 3 GGUF model this module can run."""


@dataclass(frozen=True)
class GemmaConfig:
    layers: int
    hidden: int
    heads: int
    kv_heads: int
    head_dim: int
    eps: float
    rope_base: float
    sliding_window: int
    vocab: int


# GGUF value types (gguf's GGUFValueType): scalars by struct code, 8 = string, 9 = array.
_SCALARS = {0: "B", 1: "b", 2: "H", 3: "h", 4: "I", 5: "i", 6: "f", 7: "?", 10: "Q", 11: "q", 12: "d"}
_NUMPY = {0: np.uint8, 1: np.int8, 2: np.uint16, 3: np.int16, 4: np.uint32, 5: np.int32, 6: np.float32,
          7: np.bool_, 10: np.uint64, 11: np.int64, 12: np.float64}


def read_gguf(path: Path) -> tuple[dict[str, Any], dict[str, tuple[tuple[int, ...], int, int, int]], mmap.mmap]:
    """The metadata, the tensor table (name -> numpy shape, GGML type, byte offset, byte size) and
    the memory-mapped bytes of a GGUF file (version 2 or 3). Written here rather than taken from
    `gguf.GGUFReader`, which takes 9 s to index the 262k-entry vocabulary of this model; numeric
    arrays are read with numpy, strings with one struct call each."""
    from gguf.constants import GGML_QUANT_SIZES, GGMLQuantizationType, Keys

    try:
        with open(path, "rb") as handle:
            data = mmap.mmap(handle.fileno(), 0, access=mmap.ACCESS_READ)
    except (OSError, ValueError) as exc:
        raise GgufError(f"{path}: cannot read: {exc}") from None
    position = 0

    def take(code: str) -> Any:
        nonlocal position
        (value,) = struct.unpack_from("<" + code, data, position)
        position += struct.calcsize(code)
        return value

    def string() -> str:
        nonlocal position
        size = take("Q")
        position += size
        return bytes(data[position - size:position]).decode("utf-8")

    def value(kind: int) -> Any:
        nonlocal position
        if kind in _SCALARS:
            return take(_SCALARS[kind])
        if kind == 8:
            return string()
        if kind == 9:
            inner, count = take("I"), take("Q")
            if inner in _NUMPY:
                array = np.frombuffer(data, _NUMPY[inner], count, position)
                position += array.nbytes
                return array.tolist()
            return [value(inner) for _ in range(count)]
        raise GgufError(f"{path}: unknown GGUF value type {kind} at byte {position}")

    try:
        if bytes(data[:4]) != b"GGUF":
            raise GgufError(f"{path}: not a GGUF file (magic {bytes(data[:4])!r})")
        position = 4
        version = take("I")
        if version not in (2, 3):
            raise GgufError(f"{path}: GGUF version {version}, expected 2 or 3")
        n_tensors, n_fields = take("Q"), take("Q")
        fields = {}
        for _ in range(n_fields):
            key = string()
            fields[key] = value(take("I"))
        table = []
        for _ in range(n_tensors):
            name = string()
            dims = [take("Q") for _ in range(take("I"))]
            table.append((name, tuple(reversed(dims)), take("I"), take("Q")))  # GGUF lists the inner dimension first
        alignment = int(fields.get(Keys.General.ALIGNMENT, 32))
        start = (position + alignment - 1) // alignment * alignment
        infos = {}
        for name, shape, kind, offset in table:
            block, size = GGML_QUANT_SIZES[GGMLQuantizationType(kind)]
            infos[name] = (shape, kind, start + offset, math.prod(shape) // block * size)
            if start + offset + infos[name][3] > len(data):
                raise GgufError(f"{path}: truncated: tensor {name} ends at byte {start + offset + infos[name][3]}, "
                                f"the file has {len(data)}")
    except (struct.error, UnicodeDecodeError, ValueError, KeyError) as exc:
        raise GgufError(f"{path}: corrupt GGUF file: {exc!r}") from None
    return fields, infos, data


class SpmTokenizer:
    """llama.cpp's SPM tokenizer (`llm_tokenizer_spm`): user-defined pieces split out first (as
    llama.cpp does even without special parsing), then per fragment spaces become U+2581 and
    adjacent symbols merge, highest vocabulary score first (leftmost on ties), while the merged
    text is a token; what stays unknown falls back to its UTF-8 bytes (`<0xXX>`)."""

    def __init__(self, pieces: list[str], scores: list[float], types: list[int], *, bos: int,
                 add_space_prefix: bool) -> None:
        self.ids = {piece: i for i, piece in enumerate(pieces)}
        self.scores = scores
        self.bos = bos
        self.add_space_prefix = add_space_prefix
        # llama.cpp's token types: 4 = user defined, pre-split by length, longest first.
        self.user_defined = sorted((p for p, t in zip(pieces, types) if t == 4 and p), key=len, reverse=True)
        self.byte_ids = [self.ids[f"<0x{b:02X}>"] for b in range(256)]

    @classmethod
    def from_fields(cls, fields: dict[str, Any]) -> SpmTokenizer:
        """The tokenizer of a GGUF file's metadata (`read_gguf`)."""
        from gguf.constants import Keys

        t = Keys.Tokenizer
        return cls(fields[t.LIST], fields[t.SCORES], fields[t.TOKEN_TYPE], bos=int(fields[t.BOS_ID]),
                   add_space_prefix=bool(fields.get(t.ADD_PREFIX, False)))

    def encode(self, text: str, bos: bool = True) -> list[int]:
        out = [self.bos] if bos else []
        fragments: list[str | int] = [text]
        for piece in self.user_defined:
            if piece not in text:
                continue
            split: list[str | int] = []
            for fragment in fragments:
                if isinstance(fragment, int) or piece not in fragment:
                    split.append(fragment)
                    continue
                parts = fragment.split(piece)
                for k, part in enumerate(parts):
                    if k:
                        split.append(self.ids[piece])
                    if part:
                        split.append(part)
            fragments = split
        previous_special = True
        for fragment in fragments:
            if isinstance(fragment, int):
                out.append(fragment)
                previous_special = True
                continue
            text_part = (" " if self.add_space_prefix and previous_special else "") + fragment
            out.extend(self._spm(text_part.replace(" ", "\u2581")))
            previous_special = False
        return out

    def _spm(self, text: str) -> list[int]:
        symbols = list(text)  # one symbol per character, merged in place
        alive = [True] * len(symbols)
        nxt = list(range(1, len(symbols) + 1))
        prv = list(range(-1, len(symbols) - 1))
        heap: list[tuple[float, int, int, str]] = []

        def push(left: int, right: int) -> None:
            if left < 0 or right >= len(symbols):
                return
            merged = symbols[left] + symbols[right]
            token = self.ids.get(merged)
            if token is not None:
                heapq.heappush(heap, (-self.scores[token], left, right, merged))

        for i in range(len(symbols) - 1):
            push(i, i + 1)
        while heap:
            _, left, right, merged = heapq.heappop(heap)
            if not (alive[left] and alive[right]) or nxt[left] != right or symbols[left] + symbols[right] != merged:
                continue  # one side was merged since: the pair no longer exists
            symbols[left] = merged
            alive[right] = False
            nxt[left] = nxt[right]
            if nxt[right] < len(symbols):
                prv[nxt[right]] = left
            push(prv[left], left)
            push(left, nxt[left])
        out: list[int] = []
        i = 0
        while i < len(symbols):
            token = self.ids.get(symbols[i])
            if token is not None:
                out.append(token)
            else:
                out.extend(self.byte_ids[b] for b in symbols[i].encode("utf-8"))
            i = nxt[i]
        return out


def _rms_norm(x: torch.Tensor, weight: torch.Tensor, eps: float) -> torch.Tensor:
    # llama.cpp's converter stores Gemma's norm weights as (1 + w): they multiply as they are.
    return x * torch.rsqrt(x.pow(2).mean(-1, keepdim=True) + eps) * weight


def _rope(x: torch.Tensor, positions: torch.Tensor, base: float) -> torch.Tensor:
    """NeoX-style rotary embedding (Gemma's): the two halves of each head rotate together.
    x: [heads, tokens, head_dim]."""
    half = x.shape[-1] // 2
    inv = base ** (-torch.arange(half, dtype=torch.float64) / half)
    angles = (positions.to(torch.float64)[:, None] * inv[None, :])
    cos, sin = angles.cos().to(x.dtype), angles.sin().to(x.dtype)
    a, b = x[..., :half], x[..., half:]
    return torch.cat([a * cos - b * sin, b * cos + a * sin], dim=-1)


@dataclass
class Prefix:
    """The keys and values of a prompt already run: its continuations start from them."""
    tokens: list[int]
    keys: list[torch.Tensor]
    values: list[torch.Tensor]


class GemmaModel:
    def __init__(self, config: GemmaConfig, tensors: dict[str, torch.Tensor], tokenizer: SpmTokenizer) -> None:
        self.config = config
        self.tokenizer = tokenizer
        self.embedding = tensors["token_embd.weight"]  # [vocab, hidden], tied with the output
        self.output_norm = tensors["output_norm.weight"]
        self.blocks = [{name: tensors[f"blk.{i}.{name}"] for name in (
            "attn_norm", "attn_q", "attn_k", "attn_v", "attn_q_norm", "attn_k_norm", "attn_output",
            "post_attention_norm", "ffn_norm", "ffn_gate", "ffn_up", "ffn_down", "post_ffw_norm")}
            for i in range(config.layers)]

    @classmethod
    def load(cls, path: Path) -> GemmaModel:
        try:
            from gguf.constants import GGMLQuantizationType, Keys
            from gguf.quants import dequantize
        except ImportError:
            raise GgufError('reading a GGUF file needs the `gguf` package: pip install -e "services/ranker[llm]"') \
                from None
        fields, infos, data = read_gguf(path)
        arch = fields.get(Keys.General.ARCHITECTURE)
        if arch != ARCHITECTURE:
            raise GgufError(f"{path}: architecture {arch!r}, expected {ARCHITECTURE!r}")
        if fields.get(Keys.Tokenizer.MODEL) != "llama":
            raise GgufError(f"{path}: tokenizer {fields.get(Keys.Tokenizer.MODEL)!r}, expected llama.cpp's SPM")
        try:
            pieces = fields[Keys.Tokenizer.LIST]

            def number(key: str) -> float:
                return fields[key.format(arch=ARCHITECTURE)]

            config = GemmaConfig(
                layers=int(number(Keys.LLM.BLOCK_COUNT)), hidden=int(number(Keys.LLM.EMBEDDING_LENGTH)),
                heads=int(number(Keys.Attention.HEAD_COUNT)), kv_heads=int(number(Keys.Attention.HEAD_COUNT_KV)),
                head_dim=int(number(Keys.Attention.KEY_LENGTH)), eps=float(number(Keys.Attention.LAYERNORM_RMS_EPS)),
                rope_base=float(number(Keys.Rope.FREQ_BASE)), sliding_window=int(number(Keys.Attention.SLIDING_WINDOW)),
                vocab=len(pieces))
            tokenizer = SpmTokenizer.from_fields(fields)
            tensors = {}
            for name, (shape, kind, offset, size) in infos.items():
                array = dequantize(np.frombuffer(data, np.uint8, size, offset), GGMLQuantizationType(kind))
                key = name.removesuffix(".weight") if name.startswith("blk.") else name
                tensors[key] = torch.from_numpy(np.array(array, dtype=np.float32).reshape(shape))
            return cls(config, tensors, tokenizer)
        except (KeyError, ValueError, NotImplementedError) as exc:
            raise GgufError(f"{path}: not a Gemma 3 model this backend can run: {exc!r}") from None

    def tokenize(self, text: str, bos: bool = True) -> list[int]:
        return self.tokenizer.encode(text, bos=bos)

    @torch.inference_mode()
    def run(self, tokens: list[int], prefix: Prefix | None = None) -> tuple[torch.Tensor, Prefix]:
        """One forward pass over `tokens` (after `prefix`'s, which must be their start):
        the logits at the last position, and the prefix of all of them."""
        c = self.config
        start = len(prefix.tokens) if prefix else 0
        if prefix and tokens[:start] != prefix.tokens:
            raise ValueError("prefix is not the start of tokens")
        new = tokens[start:]
        if not new:
            raise ValueError("nothing to run: the prefix is the whole sequence")
        x = self.embedding[torch.tensor(new)] * math.sqrt(c.hidden)
        positions = torch.arange(start, len(tokens))
        total = len(tokens)
        query_pos = positions[:, None]
        key_pos = torch.arange(total)[None, :]
        causal = key_pos <= query_pos
        local = causal & (query_pos - key_pos < c.sliding_window)
        keys, values = [], []
        group = c.heads // c.kv_heads
        for i, w in enumerate(self.blocks):
            is_global = (i + 1) % SWA_PATTERN == 0
            h = _rms_norm(x, w["attn_norm"], c.eps)
            q = (h @ w["attn_q"].T).view(-1, c.heads, c.head_dim).transpose(0, 1)
            k = (h @ w["attn_k"].T).view(-1, c.kv_heads, c.head_dim).transpose(0, 1)
            v = (h @ w["attn_v"].T).view(-1, c.kv_heads, c.head_dim).transpose(0, 1)
            q = _rms_norm(q, w["attn_q_norm"], c.eps)
            k = _rms_norm(k, w["attn_k_norm"], c.eps)
            base = c.rope_base if is_global else ROPE_BASE_LOCAL
            q, k = _rope(q, positions, base), _rope(k, positions, base)
            if prefix:
                k = torch.cat([prefix.keys[i], k], dim=1)
                v = torch.cat([prefix.values[i], v], dim=1)
            keys.append(k)
            values.append(v)
            mask = causal if is_global else local
            attention = F.scaled_dot_product_attention(
                q, k.repeat_interleave(group, dim=0), v.repeat_interleave(group, dim=0), attn_mask=mask,
                scale=1.0 / math.sqrt(c.head_dim))
            h = attention.transpose(0, 1).reshape(len(new), c.heads * c.head_dim) @ w["attn_output"].T
            x = x + _rms_norm(h, w["post_attention_norm"], c.eps)
            h = _rms_norm(x, w["ffn_norm"], c.eps)
            h = F.gelu(h @ w["ffn_gate"].T, approximate="tanh") * (h @ w["ffn_up"].T)
            x = x + _rms_norm(h @ w["ffn_down"].T, w["post_ffw_norm"], c.eps)
        last = _rms_norm(x[-1], self.output_norm, c.eps)
        return self.embedding @ last, Prefix(list(tokens), keys, values)
