"""F_T's top-down path rewritten for inference on many rows at once (the MC samples of
eqs. 3-5 and the question-extended commands of a turn): the same function as
``Text2Pickup.decode(feats, h, masks=...)`` in eval mode, computed with fewer passes.

- batch norm in eval mode is a per-channel affine map: the one after each first
  convolution and the head's are folded into convolution weights, the one before it merged
  with the dropout mask and FiLM (per-row, per-channel scalings) into one multiply-add;
- the command's map h -> s x s is one input channel of each fuser (the concatenation of
  ``decode``); its share of the 3x3 and 1x1 convolutions is computed once for the rows
  that share a command (the MC samples of eq. 3) and broadcast;
- the stream between convolutions is kept as (n, s, s, c) float32, which the convolutions
  read as channels-last; in bfloat16 (``dtype``) the convolutions run in oneDNN's bfloat16
  kernels (AMX / AVX-512-BF16, several times faster where the CPU has them) with their
  addition and ReLU in the same call; the heatmap logits come back in float32.

In float32 it agrees with ``decode`` to rounding; in bfloat16 to about 1e-2 on logits of
order 1 (``tests/test_folded.py``); ``bench --agreement`` counts the robot's decisions that
change.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F

CL = torch.channels_last


def bfloat16_is_fast() -> bool:
    """Whether oneDNN has bfloat16 kernels on this CPU (else bfloat16 would be emulated, slowly)."""
    try:
        return bool(torch.ops.mkldnn._is_mkldnn_bf16_supported())
    except (AttributeError, RuntimeError):
        return False


PRECISIONS = ("float32", "bfloat16")  #: the names ``folded_decoder`` takes (``robot.FastRobot(decoder=...)``)


def folded_decoder(model, name: str) -> "FoldedDecoder":
    """``"float32"``: the folded path, the same maps to rounding. ``"bfloat16"``: the MC
    samples of a command (rows sharing it) in bfloat16, the rows of distinct commands (the
    question-extended and canonical maps) in float32; ``Robot`` then recomputes in float32
    every command an early-stop rule sends back for all T samples (its close calls)."""
    if name not in PRECISIONS:
        raise ValueError(f"the precision must be 'float32' or 'bfloat16', not {name!r}")
    if name == "float32":
        return FoldedDecoder(model)
    return FoldedDecoder(model, torch.bfloat16, single_dtype=torch.float32)


def _affine(bn) -> tuple[torch.Tensor, torch.Tensor]:
    """An eval-mode BatchNorm2d as y = a * x + c (per channel)."""
    a = bn.weight / torch.sqrt(bn.running_var + bn.eps)
    return a, bn.bias - bn.running_mean * a


def _runs(h: torch.Tensor) -> list[tuple[int, int]]:
    """[(start, stop)] of the runs of equal consecutive rows of h."""
    if len(h) == 1:
        return [(0, 1)]
    new = torch.ones(len(h), dtype=torch.bool)
    new[1:] = (h[1:] != h[:-1]).any(dim=1)
    starts = torch.nonzero(new).flatten().tolist()
    return list(zip(starts, starts[1:] + [len(h)]))


@torch.no_grad()
def _fold(model, dtype: torch.dtype):
    """(per-level parameters, head parameters) of ``model``'s top-down path, folded."""
    c = model.config.channels
    bn, conv1, conv2 = model.head[0], model.head[2], model.head[4]
    head_a, head_c = _affine(bn)  # the head's batch norm, folded into the last fuser
    levels = []
    for d in range(model.config.depth):
        r = model.fuse[d]
        a1, c1 = _affine(r.bn1)
        a2, c2 = _affine(r.bn2)
        w1 = r.conv1.weight * a2[:, None, None, None]  # bn2 folded into conv1
        # the output: conv2 + skip; at the finest level, times the head's scale plus its shift
        a_out, c_out = (head_a, head_c) if d == 0 else (torch.ones(c), torch.zeros(c))
        cl = lambda w: (w * a_out[:, None, None, None]).to(dtype).contiguous(memory_format=CL)
        levels.append(dict(
            a1=a1[:c].view(1, 1, 1, c), c1=c1[:c].view(1, 1, 1, c),
            a1t=float(a1[c]), c1t=float(c1[c]),
            w1=w1[:, :c].to(dtype).contiguous(memory_format=CL), w1t=w1[:, c:].contiguous(memory_format=CL),
            b1=c2.clone(), w2=cl(r.conv2.weight), ws=cl(r.skip.weight[:, :c]),
            wst=(r.skip.weight[:, c, 0, 0] * a_out).view(1, 1, 1, c), bs=c_out.view(1, 1, 1, c)))
    head = dict(w1=conv1.weight.to(dtype).contiguous(memory_format=CL),
                b1=conv1.bias.to(dtype), w2=conv2.weight.to(dtype).contiguous(memory_format=CL),
                b2=conv2.bias.to(dtype))
    return levels, head


class FoldedDecoder:
    """``decoder(feats, h, masks)`` == ``model.decode(feats, h, masks=masks)`` (eval mode)
    for the features of one image (``model.encode_image``, batch 1). The folded weights are
    taken from ``model`` when built: build it again after the weights change."""

    def __init__(self, model, dtype: torch.dtype = torch.float32, single_dtype: torch.dtype | None = None):
        for dt in (dtype, single_dtype):
            if dt not in (torch.float32, torch.bfloat16, None):
                raise ValueError(f"FoldedDecoder: dtype must be float32 or bfloat16, not {dt}")
        self.model, self.dtype = model, dtype
        self.single_dtype = dtype if single_dtype is None else single_dtype
        self._folded = {dt: _fold(model, dt) for dt in {self.dtype, self.single_dtype}}
        self._image = {"feats": None, "skips": None}  # the image's skip features, converted once

    def float32(self) -> "FoldedDecoder":
        """This decoder with every row in float32: the float32 weights folded once and the
        image's converted features shared with it (itself when it is all float32)."""
        if self.dtype == self.single_dtype == torch.float32:
            return self
        twin = FoldedDecoder.__new__(FoldedDecoder)
        twin.model, twin.dtype, twin.single_dtype = self.model, torch.float32, torch.float32
        folded = self._folded.get(torch.float32)
        twin._folded = {torch.float32: folded if folded is not None else _fold(self.model, torch.float32)}
        twin._image = self._image
        return twin

    def _features(self, feats):
        """The image's skip features as (1, s, 2, s, 2, c) float32 (once per image)."""
        if self._image["feats"] is not feats:
            self._image["feats"] = feats
            self._image["skips"] = [_nhwc(f).view(1, f.shape[2] // 2, 2, f.shape[3] // 2, 2, -1)
                                    for f in feats[1:]]  # (1, s, 2, s, 2, c): added to the upsampled
        return self._image["skips"]

    @torch.no_grad()
    def __call__(self, feats, h: torch.Tensor, masks) -> torch.Tensor:
        groups = _groups(_runs(h))
        if len(groups) == 1:
            return self._decode(feats, h, masks, groups[0][2])
        return torch.cat([self._decode(feats, h[a:b], [m[a:b] for m in masks], shared)
                          for a, b, shared in groups])

    def _decode(self, feats, h: torch.Tensor, masks, shared: bool) -> torch.Tensor:
        """Rows that all share one command (``shared``: the MC samples of eq. 3; its
        channel's terms computed once, broadcast), or rows of as many commands."""
        model = self.model
        dt = self.dtype if shared else self.single_dtype
        levels, head = self._folded[dt]
        n, depth = h.shape[0], model.config.depth
        skips = self._features(feats)
        h_text = h[:1] if shared else h
        # the stream is kept as (n, s, s, c) float32 tensors: per-channel factors then run
        # along contiguous memory; convolutions see them as channels-last (n, c, s, s)
        x = _nhwc(feats[-1]).expand(n, -1, -1, -1)
        for j, d in enumerate(reversed(range(depth))):
            p, s = levels[d], model.map_sizes[d]
            scale, shift = _nhwc(masks[j]), None  # dropout mask, then FiLM: x * A + B per row
            if model.films is not None:
                g, b = model.films[d](h).chunk(2, dim=-1)
                scale, shift = scale * (1 + g[:, None, None, :]), b[:, None, None, :]
            # the fuser's input without its command channel (x after mask and FiLM), for the
            # skip; and after bn1 and ReLU, for conv1: both straight from x
            xf = x * scale if shift is None else torch.addcmul(shift, x, scale)
            u = torch.addcmul(p["c1"] if shift is None else shift * p["a1"] + p["c1"], x,
                              scale * p["a1"]).clamp_min_(0)
            # the command channel's share of conv1 (+ bn2's shift) and of the skip
            t = model.text_maps[d](h_text).view(-1, 1, s, s)
            t_conv = F.conv2d((t * p["a1t"] + p["c1t"]).clamp_min(0).contiguous(memory_format=CL),
                              p["w1t"], p["b1"], padding=1).permute(0, 2, 3, 1)  # (., s, s, c)
            t_skip = t.view(-1, s, s, 1) * p["wst"] + p["bs"]
            v = _conv_add(_nchw(u, dt), _nchw(t_conv, dt).expand(n, -1, -1, -1), p["w1"], 1, relu=True)
            y = _conv_add(_nchw(xf, dt), _nchw(t_skip, dt).expand(n, -1, -1, -1), p["ws"], 0)
            y = _conv_add(v, y, p["w2"], 1, relu=d == 0)  # conv2 + skip (the finest: head's bn, ReLU)
            if d > 0:  # upsample2x + feats[d], in one pass
                x = (_nhwc(y.float())[:, :, None, :, None, :] + skips[d - 1]).reshape(n, 2 * s, 2 * s, -1)
        q = head
        z = F.conv2d(F.conv2d(y, q["w1"], q["b1"]).clamp_min_(0), q["w2"], q["b2"])
        s = z.shape[-1]
        out = z.float().reshape(n, s, 1, s, 1) + feats[0].view(1, s, 2, s, 2)  # + the fine map
        return out.reshape(n, 2 * s, 2 * s)


def _groups(runs: list[tuple[int, int]]) -> list[tuple[int, int, bool]]:
    """Runs of equal rows -> [(start, stop, shared)]: each run of 2 or more rows alone
    (shared), consecutive single rows together."""
    out = []
    for a, b in runs:
        if b - a == 1 and out and not out[-1][2]:
            out[-1] = (out[-1][0], b, False)
        else:
            out.append((a, b, b - a > 1))
    return out


def _nhwc(x: torch.Tensor) -> torch.Tensor:
    """(n, c, s, s) -> (n, s, s, c), contiguous."""
    return x.permute(0, 2, 3, 1).contiguous()


def _nchw(x: torch.Tensor, dtype: torch.dtype) -> torch.Tensor:
    """(n, s, s, c) contiguous -> (n, c, s, s) channels-last, in ``dtype``."""
    return x.to(dtype).contiguous().permute(0, 3, 1, 2)


def _conv_add(x: torch.Tensor, other: torch.Tensor, w: torch.Tensor, padding: int,
              relu: bool = False) -> torch.Tensor:
    """conv2d(x, w) + other (then ReLU): one oneDNN kernel for bfloat16 where torch has it."""
    if x.dtype == torch.bfloat16 and _FUSED_CONV is not None:
        return _FUSED_CONV(x, other, w, None, [padding] * 2, [1, 1], [1, 1], 1, "add", None,
                           "relu" if relu else None, [], "")
    y = F.conv2d(x, w, padding=padding).add_(other)
    return y.clamp_min_(0) if relu else y


def _pointwise_conv():
    """oneDNN's convolution with a fused addition (the op torch.compile's CPU backend calls),
    where this torch has it and the CPU has bfloat16 kernels; else None (then ``_conv_add``
    runs ``F.conv2d`` and adds: the same result, slower)."""
    if not bfloat16_is_fast():
        return None
    try:
        return torch.ops.mkldnn._convolution_pointwise.binary
    except (AttributeError, RuntimeError):
        return None


_FUSED_CONV = _pointwise_conv()
