#!/usr/bin/env python3
"""PyTorch twin of EgoNav's trajectory diffusion network, side by side with ours (issue 19).

A re-implementation, in plain PyTorch, of `egonav_model::TrajectoryModel` (crates/egonav-model):
the condition adapter and the two axial attention adapters (`adapter.rs`), the conditional 1D
UNet with FiLM and the middle self-attention (`unet1d.rs`, layers in `nn/`), the linear-beta
schedule (`schedule.rs`) and the hybrid DDIM -> DDPM sampler with batched classifier-free
guidance (`sampler.rs`, `model.rs::GuidedDenoiser`).

Two commands (not part of CI; see bench/README.md):

  check FIXTURE...   Loads the network the fixture was made from (our checkpoint folder, read
                     directly, or the seeded weights stored in the fixture), runs the same inputs
                     and prints the max abs difference to our outputs per tensor (tolerance 1e-4).
                     Fixtures come from `cargo run -p egonav-model --example twin_fixture`.
  bench              Times the full sampler (64 futures, 5 DDIM + 5 DDPM steps, CFG 2.0) in
                     PyTorch on CPU, then runs our `egonav bench sampler --json` on the same
                     configurations, and prints both side by side with the CPU and thread count.

Layout note: our tensors are channels last (`[batch, steps, channels]`); the twin uses PyTorch's
own channels-first layers (nn.Conv1d, nn.GroupNorm) inside the UNet, as a PyTorch user would
write it, and transposes at its edges. Parameter names are ours, 1:1 (`unet.down.0.res1.conv1.weight`
...): the module tree below mirrors the `vb.pp(...)` paths of the Rust code. The only layout
change is the conv weight: ours is the im2col GEMM matrix `[K*Cin, Cout]` (row k*Cin + ci),
PyTorch's is `[Cout, Cin, K]` (see `_convert`).

This script writes nothing except where --json-out points (never under models/).
"""

from __future__ import annotations

import argparse
import copy
import json
import math
import os
import platform
import statistics
import struct
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Optional

import numpy as np
import safetensors.numpy
import torch
import torch.nn as nn
import torch.nn.functional as F

REPO = Path(__file__).resolve().parent.parent
TOLERANCE = 1e-4
# Tensor prefixes of a training checkpoint that are not inference weights (`train.rs`): the
# optimiser moments, and the raw weights when an EMA copy exists (egonav then loads `ema.*`).
TRAINING_STATE_PREFIXES = ("adam.m.", "adam.v.")


class TwinError(Exception):
    """A refusal: the message names the file and the field or tensor."""


# ------------------------------------------------------------------------------------------------
# Configuration (the JSON of `ModelConfig`, as the trainer writes it into `config.model`)


def _field(d: Any, key: str, where: str, path: str, kind: type | tuple = int) -> Any:
    """`d[key]`, checked: refuses naming the file (`where`) and the dotted field (`path.key`)."""
    if not isinstance(d, dict):
        raise TwinError(f"{where}: field {path or '(root)'} is not an object")
    if key not in d:
        raise TwinError(f"{where}: field {path}.{key} is missing")
    v = d[key]
    ok = isinstance(v, kind) and not (kind is int and isinstance(v, bool))
    if not ok:
        raise TwinError(f"{where}: field {path}.{key} = {v!r} is not a {getattr(kind, '__name__', kind)}")
    return v


@dataclass
class UnetCfg:
    horizon: int
    traj_dim: int
    down_dims: list[int]
    kernel: int
    groups: int
    time_dim: int
    cond_dim: int
    attn_heads: int

    @property
    def global_dim(self) -> int:
        return self.time_dim + self.cond_dim


@dataclass
class CondCfg:
    past_steps: int
    traj_dim: int
    past_hidden: int
    past_dim: int
    vm_dim: int
    video_dim: int
    out_dim: int


@dataclass
class AdapterCfg:
    rows: int
    cols: int
    in_dim: int
    dim: int
    heads: int
    out_dim: int


@dataclass
class ModelCfg:
    name: str
    unet: UnetCfg
    condition: CondCfg
    vm_adapter: Optional[AdapterCfg]
    video_adapter: Optional[AdapterCfg]
    train_steps: int
    beta_start: float
    beta_end: float
    position_scale: float
    prediction: str

    @staticmethod
    def from_json(m: Any, where: str, path: str) -> "ModelCfg":
        def ints(obj: Any, p: str, names: list[str]) -> dict[str, int]:
            return {k: _field(obj, k, where, p) for k in names}

        u = _field(m, "unet", where, path, dict)
        up = f"{path}.unet"
        dd = _field(u, "down_dims", where, up, list)
        if not dd or not all(isinstance(x, int) and x > 0 for x in dd):
            raise TwinError(f"{where}: field {up}.down_dims = {dd!r} is not a list of positive integers")
        unet = UnetCfg(
            down_dims=dd,
            **ints(u, up, ["horizon", "traj_dim", "kernel", "groups", "time_dim", "cond_dim", "attn_heads"]),
        )
        if unet.kernel % 2 == 0:
            raise TwinError(f"{where}: field {up}.kernel = {unet.kernel} is not odd")
        if unet.horizon % (1 << (len(dd) - 1)) != 0:
            raise TwinError(f"{where}: field {up}.horizon = {unet.horizon} is not divisible by 2^{len(dd) - 1}")
        cp = f"{path}.condition"
        c = _field(m, "condition", where, path, dict)
        cond = CondCfg(
            **ints(c, cp, ["past_steps", "traj_dim", "past_hidden", "past_dim", "vm_dim", "video_dim", "out_dim"])
        )

        def adapter(key: str) -> Optional[AdapterCfg]:
            if key not in m:
                raise TwinError(f"{where}: field {path}.{key} is missing (null for no such branch)")
            if m[key] is None:
                return None
            return AdapterCfg(**ints(m[key], f"{path}.{key}", ["rows", "cols", "in_dim", "dim", "heads", "out_dim"]))

        s = _field(m, "schedule", where, path, dict)
        sp = f"{path}.schedule"
        # Files written before `prediction` existed were trained with v (`model.rs`).
        prediction = m.get("prediction", "v")
        if prediction not in ("epsilon", "sample", "v"):
            raise TwinError(f"{where}: field {path}.prediction = {prediction!r} is not epsilon, sample or v")
        return ModelCfg(
            name=str(m.get("name", "?")),
            unet=unet,
            condition=cond,
            vm_adapter=adapter("vm_adapter"),
            video_adapter=adapter("video_adapter"),
            train_steps=_field(s, "train_steps", where, sp),
            beta_start=float(_field(s, "beta_start", where, sp, (int, float))),
            beta_end=float(_field(s, "beta_end", where, sp, (int, float))),
            position_scale=float(_field(m, "position_scale", where, path, (int, float))),
            prediction=prediction,
        )


# ------------------------------------------------------------------------------------------------
# The network. Module attribute names = our parameter paths (see the module docstring).


class Mlp(nn.Module):
    """`fc1 -> Mish -> fc2`: our `time_mlp.*`, `cond.past.*` and `cond.fuse.*`."""

    def __init__(self, din: int, hidden: int, dout: int):
        super().__init__()
        self.fc1 = nn.Linear(din, hidden)
        self.fc2 = nn.Linear(hidden, dout)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.fc2(F.mish(self.fc1(x)))


class AttentionPool(nn.Module):
    """`adapter.rs::AttentionPool`: `heads` learned queries pool `[N, T, d]` tokens to `[N, d]`."""

    def __init__(self, dim: int, heads: int):
        super().__init__()
        if heads == 0 or dim % heads:
            raise TwinError(f"adapter: width {dim} does not split into {heads} heads")
        self.heads, self.dim = heads, dim
        self.query = nn.Parameter(torch.randn(heads, dim // heads) * 0.02)
        self.key = nn.Linear(dim, dim)
        self.value = nn.Linear(dim, dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        n, t, d = x.shape
        h, dh = self.heads, self.dim // self.heads
        k = self.key(x).view(n, t, h, dh).transpose(1, 2)  # [n, h, t, dh]
        v = self.value(x).view(n, t, h, dh).transpose(1, 2)
        q = self.query[None, :, None, :].expand(n, h, 1, dh)
        return F.scaled_dot_product_attention(q, k, v).reshape(n, d)  # heads concatenated


class AxialAdapter(nn.Module):
    """`adapter.rs::AxialAdapter`: grid `[B, H, W, C]` -> embedding `[B, out_dim]`."""

    def __init__(self, c: AdapterCfg):
        super().__init__()
        self.cfg = c
        self.proj = nn.Linear(c.in_dim, c.dim)
        self.pos_rows = nn.Parameter(torch.randn(c.rows, 1, c.dim) * 0.02)
        self.pos_cols = nn.Parameter(torch.randn(1, c.cols, c.dim) * 0.02)
        self.horizontal = AttentionPool(c.dim, c.heads)
        # Ours: a channels-last `conv1d_same(d, d, 3)` along the rows; here channels first.
        self.conv = nn.Conv1d(c.dim, c.dim, 3, padding=1)
        self.vertical = AttentionPool(c.dim, c.heads)
        self.out = nn.Linear(c.dim, c.out_dim)

    def forward(self, grid: torch.Tensor) -> torch.Tensor:
        b, h, w, c = grid.shape
        if (h, w, c) != (self.cfg.rows, self.cfg.cols, self.cfg.in_dim):
            raise TwinError(f"adapter: grid {list(grid.shape)} does not match {self.cfg.rows}x{self.cfg.cols}x{self.cfg.in_dim}")
        d = self.cfg.dim
        x = self.proj(grid) + self.pos_rows + self.pos_cols
        rows = self.horizontal(x.reshape(b * h, w, d)).view(b, h, d)
        rows = F.mish(self.conv(rows.transpose(1, 2))).transpose(1, 2)  # conv along H
        return self.out(self.vertical(rows))


class ConditionAdapter(nn.Module):
    """`adapter.rs::ConditionAdapter` (`cond.*`): past MLP, null embeddings, fusion MLP."""

    def __init__(self, c: CondCfg):
        super().__init__()
        self.cfg = c
        self.past = Mlp(c.past_steps * c.traj_dim, c.past_hidden, c.past_dim)
        self.null_past = nn.Parameter(torch.randn(1, c.past_dim) * 0.02)
        self.null_vm = nn.Parameter(torch.randn(1, c.vm_dim) * 0.02)
        self.null_video = nn.Parameter(torch.randn(1, c.video_dim) * 0.02)
        self.fuse = Mlp(c.past_dim + c.vm_dim + c.video_dim, c.out_dim, c.out_dim)

    def forward(self, past: torch.Tensor, vm: Optional[torch.Tensor], video: Optional[torch.Tensor]) -> torch.Tensor:
        b = past.shape[0]
        p = self.past(past.reshape(b, -1))
        v = vm if vm is not None else self.null_vm.expand(b, -1)
        d = video if video is not None else self.null_video.expand(b, -1)
        return self.fuse(torch.cat([p, v, d], dim=-1))

    def unconditional(self) -> torch.Tensor:
        return self.fuse(torch.cat([self.null_past, self.null_vm, self.null_video], dim=-1))


def _film_rows(g: int, b: int) -> int:
    if g == 0 or b % g:
        raise TwinError(f"unet: {b} rows do not split over {g} conditions")
    return b // g


class ResBlock(nn.Module):
    """`unet1d.rs::ResBlock`: conv -> GN -> Mish -> FiLM -> conv -> GN -> Mish, + (1x1) residual.

    x `[G*n, C, L]` (channels first here); row i belongs to condition i // n.
    """

    def __init__(self, cin: int, cout: int, c: UnetCfg):
        super().__init__()
        self.cout = cout
        self.conv1 = nn.Conv1d(cin, cout, c.kernel, padding=c.kernel // 2)
        self.norm1 = nn.GroupNorm(c.groups, cout, eps=1e-5)
        self.conv2 = nn.Conv1d(cout, cout, c.kernel, padding=c.kernel // 2)
        self.norm2 = nn.GroupNorm(c.groups, cout, eps=1e-5)
        self.film = nn.Linear(c.global_dim, 2 * cout)  # (scale, shift), scale applied as 1 + scale
        self.residual = nn.Conv1d(cin, cout, 1) if cin != cout else None

    def forward(self, x: torch.Tensor, glob: torch.Tensor) -> torch.Tensor:
        b, _, length = x.shape
        g = glob.shape[0]
        n = _film_rows(g, b)
        h = F.mish(self.norm1(self.conv1(x)))
        film = self.film(glob).view(g, 2, self.cout)
        scale = (1.0 + film[:, 0])[:, None, :, None]  # [G, 1, C, 1]
        shift = film[:, 1][:, None, :, None]
        h = (h.view(g, n, self.cout, length) * scale + shift).view(b, self.cout, length)
        h = F.mish(self.norm2(self.conv2(h)))
        return h + (self.residual(x) if self.residual is not None else x)


class SelfAttention(nn.Module):
    """`nn/attention.rs::SelfAttention`: fused qkv projection, SDPA, output projection."""

    def __init__(self, dim: int, heads: int):
        super().__init__()
        if heads == 0 or dim % heads:
            raise TwinError(f"attention: width {dim} does not split into {heads} heads")
        self.heads, self.dim = heads, dim
        self.qkv = nn.Linear(dim, 3 * dim)
        self.proj = nn.Linear(dim, dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b, n, c = x.shape
        qkv = self.qkv(x).view(b, n, 3, self.heads, c // self.heads).permute(2, 0, 3, 1, 4)
        o = F.scaled_dot_product_attention(qkv[0], qkv[1], qkv[2])  # [b, h, n, dh]
        return self.proj(o.transpose(1, 2).reshape(b, n, c))


class MidAttention(nn.Module):
    """`unet1d.rs::MidAttention`: pre-norm self-attention over (condition token + trajectory)."""

    def __init__(self, dim: int, c: UnetCfg):
        super().__init__()
        self.norm = nn.GroupNorm(c.groups, dim, eps=1e-5)
        self.cond_token = nn.Linear(c.global_dim, dim)
        self.attn = SelfAttention(dim, c.attn_heads)

    def forward(self, x: torch.Tensor, glob: torch.Tensor) -> torch.Tensor:
        b, _, length = x.shape
        n = _film_rows(glob.shape[0], b)
        token = self.cond_token(glob).repeat_interleave(n, dim=0)[:, None, :]  # [B, 1, C]
        tokens = torch.cat([token, self.norm(x).transpose(1, 2)], dim=1)  # [B, 1 + L, C]
        out = self.attn(tokens)[:, 1:]
        return x + out.transpose(1, 2)


class DownLevel(nn.Module):
    def __init__(self, din: int, dout: int, last: bool, c: UnetCfg):
        super().__init__()
        self.res1 = ResBlock(din, dout, c)
        self.res2 = ResBlock(dout, dout, c)
        # Ours: `conv1d(dout, dout, 3, stride 2, padding 1)`; absent on the coarsest level.
        self.down = None if last else nn.Conv1d(dout, dout, 3, stride=2, padding=1)


class UpLevel(nn.Module):
    def __init__(self, din: int, dout: int, c: UnetCfg):
        super().__init__()
        self.res1 = ResBlock(2 * dout, din, c)
        self.res2 = ResBlock(din, din, c)
        # Ours: `up_conv.forward_upsampled(h, 2)` = nearest x2, then this conv (weights `up.*`).
        self.up = nn.Conv1d(din, din, 3, padding=1)


def sinusoidal_embedding(t: torch.Tensor, dim: int) -> torch.Tensor:
    """`nn/misc.rs::sinusoidal_embedding`: frequencies computed in f64, then f32 (sin half, cos half)."""
    half = dim // 2
    scale = math.log(10000.0) / max(half - 1, 1)
    freqs = torch.tensor([math.exp(-i * scale) for i in range(half)], dtype=torch.float32)
    args = t.to(torch.float32)[:, None] * freqs[None, :]
    return torch.cat([args.sin(), args.cos()], dim=1)


class ConditionalUnet1d(nn.Module):
    """`unet1d.rs::ConditionalUnet1d` (`unet.*`)."""

    def __init__(self, c: UnetCfg):
        super().__init__()
        self.cfg = c
        self.time_mlp = Mlp(c.time_dim, 4 * c.time_dim, c.time_dim)
        dims = [c.traj_dim, *c.down_dims]
        levels = len(c.down_dims)
        self.down = nn.ModuleList(DownLevel(dims[i], dims[i + 1], i + 1 == levels, c) for i in range(levels))
        mid = c.down_dims[-1]
        self.mid = nn.ModuleDict(
            {"res1": ResBlock(mid, mid, c), "attn": MidAttention(mid, c), "res2": ResBlock(mid, mid, c)}
        )
        # up.j for level i = levels-1 ... 1: (level i's output ++ its skip) -> dims[i].
        self.up = nn.ModuleList(UpLevel(dims[i], dims[i + 1], c) for i in range(levels - 1, 0, -1))
        d0 = c.down_dims[0]
        self.final = nn.ModuleDict(
            {
                "conv": nn.Conv1d(d0, d0, c.kernel, padding=c.kernel // 2),
                "norm": nn.GroupNorm(c.groups, d0, eps=1e-5),
                "out": nn.Conv1d(d0, c.traj_dim, 1),
            }
        )

    def global_features(self, t: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        temb = self.time_mlp(sinusoidal_embedding(t, self.cfg.time_dim).to(cond.dtype))
        return F.mish(torch.cat([temb, cond], dim=1))

    def forward(self, x: torch.Tensor, t: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        """x `[G*n, horizon, traj_dim]` (channels last, like ours), t `[G]`, cond `[G, cond_dim]`."""
        b, length, ch = x.shape
        if length != self.cfg.horizon or ch != self.cfg.traj_dim:
            raise TwinError(f"unet: x {list(x.shape)} does not fit horizon {self.cfg.horizon} x {self.cfg.traj_dim}")
        glob = self.global_features(t, cond)
        h = x.transpose(1, 2)  # -> [B, C, L]
        skips = []
        for level in self.down:
            h = level.res2(level.res1(h, glob), glob)
            skips.append(h)
            if level.down is not None:
                h = level.down(h)
        h = self.mid["res1"](h, glob)
        h = self.mid["attn"](h, glob)
        h = self.mid["res2"](h, glob)
        for level in self.up:
            h = torch.cat([h, skips.pop()], dim=1)
            h = level.res2(level.res1(h, glob), glob)
            h = level.up(F.interpolate(h, scale_factor=2, mode="nearest"))
        f = self.final
        h = f["out"](F.mish(f["norm"](f["conv"](h))))
        return h.transpose(1, 2)


class TrajectoryModel(nn.Module):
    """`model.rs::TrajectoryModel`: `unet.*`, `cond.*`, `vm_adapter.*`, `video_adapter.*`."""

    def __init__(self, c: ModelCfg):
        super().__init__()
        self.cfg = c
        self.unet = ConditionalUnet1d(c.unet)
        self.cond = ConditionAdapter(c.condition)
        self.vm_adapter = AxialAdapter(c.vm_adapter) if c.vm_adapter else None
        self.video_adapter = AxialAdapter(c.video_adapter) if c.video_adapter else None
        scale = torch.ones(1, 1, c.unet.traj_dim)
        scale[..., :3] = c.position_scale  # positions in metres -> normalised; ortho6d as is
        self.register_buffer("scale", scale, persistent=False)

    def encode_conditions(self, past: torch.Tensor, vm_latent: Optional[torch.Tensor], video_tokens: Optional[torch.Tensor]) -> torch.Tensor:
        vm = self.vm_adapter(vm_latent) if self.vm_adapter is not None and vm_latent is not None else None
        video = self.video_adapter(video_tokens) if self.video_adapter is not None and video_tokens is not None else None
        return self.cond(past / self.scale, vm, video)


# ------------------------------------------------------------------------------------------------
# Weights: our names, 1:1


def _convert(name: str, ours: np.ndarray, target: torch.Tensor, is_conv_weight: bool, where: str) -> torch.Tensor:
    """Our tensor `name` in the layout of the PyTorch parameter `target`."""
    t = torch.from_numpy(np.ascontiguousarray(ours, dtype=np.float32))
    if is_conv_weight:
        cout, cin, k = target.shape
        if tuple(t.shape) != (k * cin, cout):
            raise TwinError(f"{where}: tensor {name} has shape {list(t.shape)}, expected {[k * cin, cout]} (conv [K*Cin, Cout])")
        # Ours: im2col GEMM matrix, row k*Cin + ci, column co.  PyTorch: [co, ci, k].
        return t.reshape(k, cin, cout).permute(2, 1, 0).contiguous()
    if tuple(t.shape) != tuple(target.shape):
        raise TwinError(f"{where}: tensor {name} has shape {list(t.shape)}, expected {list(target.shape)}")
    return t


def load_weights(model: nn.Module, tensors: dict[str, np.ndarray], where: str) -> None:
    """Copies our tensors into `model`; refuses any missing or unused tensor, naming them."""
    params = dict(model.named_parameters())
    modules = dict(model.named_modules())
    missing = sorted(set(params) - set(tensors))
    unused = sorted(set(tensors) - set(params))
    if missing or unused:
        def show(xs: list[str]) -> str:
            return ", ".join(xs[:8]) + (f" ... ({len(xs)} in all)" if len(xs) > 8 else "")
        parts = []
        if missing:
            parts.append(f"missing tensors: {show(missing)}")
        if unused:
            parts.append(f"unused tensors (the twin has no such parameter): {show(unused)}")
        raise TwinError(f"{where}: weights do not match the configured network: " + "; ".join(parts))
    with torch.no_grad():
        for name, p in params.items():
            owner = modules[name.rsplit(".", 1)[0]]
            is_conv = isinstance(owner, nn.Conv1d) and name.endswith(".weight")
            p.copy_(_convert(name, tensors[name], p, is_conv, where))


def _fnv1a64(data: bytes) -> str:
    h = 0xCBF29CE484222325
    for byte in data:
        h = ((h ^ byte) * 0x100000001B3) & 0xFFFFFFFFFFFFFFFF
    return f"{h:016x}"


def _read_safetensors(path: Path, data: bytes | None = None) -> tuple[dict[str, np.ndarray], dict[str, str]]:
    """All tensors (as f32) and the metadata of a safetensors file; refuses naming the file."""
    try:
        if data is None:
            data = path.read_bytes()
    except OSError as e:
        raise TwinError(f"{path}: cannot be read: {e}") from None
    try:
        raw = safetensors.numpy.load(data)
        (n,) = struct.unpack("<Q", data[:8])
        meta = json.loads(data[8 : 8 + n]).get("__metadata__") or {}
    except Exception as e:  # the library raises its own error types
        raise TwinError(f"{path}: not a readable safetensors file: {e}") from None
    out = {}
    for name, a in raw.items():
        if a.dtype not in (np.float32, np.float64, np.float16):
            raise TwinError(f"{path}: tensor {name} has dtype {a.dtype}, expected a float")
        out[name] = a.astype(np.float32, copy=False)
    return out, meta


@dataclass
class Checkpoint:
    cfg: ModelCfg
    weights: dict[str, np.ndarray]
    manifest_path: Path
    tensor_fnv1a: str
    note: str


def load_checkpoint(folder: Path) -> Checkpoint:
    """The latest `diffusion-*` checkpoint of `folder`, checked as `checkpoint::load` checks it."""
    if not folder.is_dir():
        raise TwinError(f"{folder}: not a checkpoint folder (no such directory)")
    found = []
    for p in folder.glob("diffusion-*.json"):
        num = p.stem[len("diffusion-") :]
        if num.isdigit():
            found.append((int(num), p.stem))
    if not found:
        raise TwinError(f"{folder / 'diffusion-*.json'}: no diffusion checkpoint manifest")
    _, stem = max(found)
    mpath, tpath = folder / f"{stem}.json", folder / f"{stem}.safetensors"
    try:
        manifest = json.loads(mpath.read_text())
    except OSError as e:
        raise TwinError(f"{mpath}: cannot be read: {e}") from None
    except ValueError as e:
        raise TwinError(f"{mpath}: bad manifest: {e}") from None
    kind = _field(manifest, "kind", str(mpath), "", str)
    if kind != "diffusion":
        raise TwinError(f"{mpath}: field kind = {kind!r}, expected 'diffusion'")
    size = _field(manifest, "tensor_bytes", str(mpath), "")
    fnv = _field(manifest, "tensor_fnv1a", str(mpath), "", str)
    config = _field(manifest, "config", str(mpath), "", dict)
    cfg = ModelCfg.from_json(_field(config, "model", str(mpath), "config", dict), str(mpath), "config.model")
    try:
        data = tpath.read_bytes()
    except OSError as e:
        raise TwinError(f"{tpath}: cannot be read: {e}") from None
    if len(data) != size:
        raise TwinError(f"{tpath}: corrupted: {len(data)} bytes, manifest field tensor_bytes says {size}")
    if len(data) <= 64 << 20:  # pure-Python FNV-1a: fine for our checkpoints, slow past this
        got = _fnv1a64(data)
        if got != fnv.lower():
            raise TwinError(f"{tpath}: corrupted: FNV-1a {got}, manifest field tensor_fnv1a says {fnv}")
    tensors, _ = _read_safetensors(tpath, data)
    # As `bundle::load_diffusion`: the EMA weights when there are any, else the raw ones.
    prefix = "ema." if any(k.startswith("ema.") for k in tensors) else "model."
    ignorable = TRAINING_STATE_PREFIXES + (("model.",) if prefix == "ema." else ())
    weights, ignored = {}, 0
    for k, v in tensors.items():
        if k.startswith(prefix):
            weights[k[len(prefix) :]] = v
        elif k.startswith(ignorable):
            ignored += 1
        else:
            raise TwinError(f"{tpath}: tensor {k} is neither inference weights ({prefix}*) nor training state")
    note = f"{prefix}* weights" + (f", {ignored} training-state tensors ignored as egonav does" if ignored else "")
    return Checkpoint(cfg, weights, mpath, fnv.lower(), note)


# ------------------------------------------------------------------------------------------------
# Schedule and sampler (`schedule.rs`, `sampler.rs`); coefficients in f64 like ours


@dataclass
class Step:
    t: int
    to: int
    a: float
    b: float
    sigma: float
    alpha_bar: float


class Schedule:
    def __init__(self, train_steps: int, beta_start: float, beta_end: float):
        n = max(train_steps, 1)
        self.betas = [beta_start + (0.0 if n == 1 else i / (n - 1)) * (beta_end - beta_start) for i in range(n)]
        self.alpha_bars, acc = [], 1.0
        for b in self.betas:
            acc *= 1.0 - b
            self.alpha_bars.append(acc)

    def alpha_bar(self, t: int) -> float:
        return 1.0 if t < 0 else self.alpha_bars[t] if t < len(self.alpha_bars) else 0.0

    def ddpm_step(self, t: int) -> Step:
        ab, ab_prev, beta = self.alpha_bar(t), self.alpha_bar(t - 1), self.betas[t]
        c0 = math.sqrt(ab_prev) * beta / (1.0 - ab)
        ct = math.sqrt(1.0 - beta) * (1.0 - ab_prev) / (1.0 - ab)
        var = beta * (1.0 - ab_prev) / (1.0 - ab)
        return Step(t, t - 1, ct, c0, 0.0 if t == 0 else math.sqrt(var), ab)

    def ddim_step(self, t: int, s: int, eta: float) -> Step:
        ab, ab_s = self.alpha_bar(t), self.alpha_bar(s)
        sigma = eta * math.sqrt((1.0 - ab_s) / (1.0 - ab)) * math.sqrt(max(1.0 - ab / ab_s, 0.0))
        dir_ = math.sqrt(max(1.0 - ab_s - sigma * sigma, 0.0))
        a = dir_ / math.sqrt(1.0 - ab)
        b = math.sqrt(ab_s) - dir_ * math.sqrt(ab) / math.sqrt(1.0 - ab)
        return Step(t, s, a, b, sigma, ab)


def _rust_round(v: float) -> int:
    """f64::round: half away from zero (Python's round() is half to even)."""
    return int(math.copysign(math.floor(abs(v) + 0.5), v))


def plan(sched: Schedule, ddim_steps: int, ddpm_steps: int, eta: float) -> list[Step]:
    """`HybridSampler::plan`: k DDIM steps from T-1 down to m-1, then DDPM at m-1 ... 0."""
    k, m = ddim_steps, ddpm_steps
    top, bottom = len(sched.betas) - 1.0, m - 1.0
    steps = []
    for i in range(k):
        t = max(_rust_round(top - (top - bottom) * i / k), 0)
        to = _rust_round(top - (top - bottom) * (i + 1) / k)
        steps.append(sched.ddim_step(t, to, eta))
    steps += [sched.ddpm_step(t) for t in range(m - 1, -1, -1)]
    return steps


class GuidedDenoiser:
    """`model.rs::GuidedDenoiser`: CFG with conditioned and unconditioned rows in one batch."""

    def __init__(self, model: TrajectoryModel, cond: torch.Tensor, guidance: Optional[float]):
        self.model, self.guidance = model, guidance
        self.cond = torch.cat([cond, model.cond.unconditional()]) if guidance is not None else cond

    def __call__(self, x: torch.Tensor, t: int) -> torch.Tensor:
        n, g = x.shape[0], self.cond.shape[0]
        ts = torch.full((g,), float(t), dtype=torch.float32)
        if self.guidance is None:
            return self.model.unet(x, ts, self.cond)
        eps = self.model.unet(torch.cat([x, x]), ts, self.cond)
        eps_c, eps_u = eps[:n], eps[n:]
        return eps_u + (eps_c - eps_u) * self.guidance


def clean_estimate(prediction: str, x: torch.Tensor, out: torch.Tensor, ab: float) -> torch.Tensor:
    if prediction == "epsilon":
        return (x - out * math.sqrt(1.0 - ab)) / math.sqrt(ab)
    if prediction == "sample":
        return out
    return x * math.sqrt(ab) - out * math.sqrt(1.0 - ab)  # v


def run_sampler(
    den: GuidedDenoiser,
    x: torch.Tensor,
    steps: list[Step],
    prediction: str,
    clip: Optional[float],
    noise: Callable[[tuple], torch.Tensor],
) -> torch.Tensor:
    """`HybridSampler::run` + `apply_update`; `noise(shape)` gives the fresh noise of a σ > 0 step."""
    for s in steps:
        x0 = clean_estimate(prediction, x, den(x, s.t), s.alpha_bar)
        if clip is not None:
            x0 = x0.clamp(-clip, clip)
        out = x * s.a + x0 * s.b
        if s.sigma > 0.0:
            out = out + noise(tuple(x.shape)) * s.sigma
        x = out
    return x


# ------------------------------------------------------------------------------------------------
# check: agreement with a fixture written by `twin_fixture`


def _require(tensors: dict[str, np.ndarray], name: str, where: str, shape: Optional[list] = None) -> torch.Tensor:
    if name not in tensors:
        raise TwinError(f"{where}: tensor {name} is missing")
    a = tensors[name]
    if shape is not None and list(a.shape) != list(shape):
        raise TwinError(f"{where}: tensor {name} has shape {list(a.shape)}, expected {list(shape)}")
    return torch.from_numpy(a.copy())


def check(fixture: Path, checkpoint_override: Optional[Path], f64: bool = False) -> bool:
    where = str(fixture)
    tensors, meta_raw = _read_safetensors(fixture)
    if "meta" not in meta_raw:
        raise TwinError(f"{where}: metadata field meta is missing (not a twin_fixture file)")
    try:
        meta = json.loads(meta_raw["meta"])
    except ValueError as e:
        raise TwinError(f"{where}: metadata field meta is not JSON: {e}") from None
    version = _field(meta, "fixture_version", where, "meta")
    if version != 1:
        raise TwinError(f"{where}: field meta.fixture_version = {version}, this script reads 1")
    cfg = ModelCfg.from_json(_field(meta, "model", where, "meta", dict), where, "meta.model")
    source = _field(meta, "source", where, "meta", dict)
    kind = _field(source, "kind", where, "meta.source", str)
    if kind == "checkpoint":
        folder = checkpoint_override or Path(_field(source, "dir", where, "meta.source", str))
        if not folder.is_absolute() and not folder.exists():
            folder = REPO / folder
        ck = load_checkpoint(folder)
        want = _field(source, "tensor_fnv1a", where, "meta.source", str)
        if ck.tensor_fnv1a != want.lower():
            raise TwinError(f"{ck.manifest_path}: field tensor_fnv1a = {ck.tensor_fnv1a}, but {where} was made from {want}")
        if ck.cfg != cfg:
            raise TwinError(f"{ck.manifest_path}: field config.model differs from meta.model of {where}")
        weights, origin = ck.weights, f"checkpoint {ck.manifest_path} ({ck.note})"
        weights_where = str(ck.manifest_path.with_suffix(".safetensors"))
    elif kind == "preset":
        weights = {k[len("param.") :]: v for k, v in tensors.items() if k.startswith("param.")}
        if not weights:
            raise TwinError(f"{where}: no param.* tensors (a preset fixture stores its seeded weights)")
        origin = f"preset {source.get('name')!r}, seeded weights (seed {source.get('seed')}) from the fixture"
        weights_where = f"{where} (param.*)"
    else:
        raise TwinError(f"{where}: field meta.source.kind = {kind!r}, expected checkpoint or preset")

    model = TrajectoryModel(cfg).eval()
    load_weights(model, weights, weights_where)
    n_params = sum(p.numel() for p in model.parameters())
    unet_params = sum(p.numel() for p in model.unet.parameters())
    u = cfg.unet
    n = _field(meta, "samples_per_condition", where, "meta")
    guidance = float(_field(meta, "guidance", where, "meta", (int, float)))
    guided_t = _field(meta, "guided_t", where, "meta")

    past = _require(tensors, "input.past", where, [1, cfg.condition.past_steps, u.traj_dim])
    vm = video = None
    if cfg.vm_adapter:
        a = cfg.vm_adapter
        vm = _require(tensors, "input.vm_latent", where, [1, a.rows, a.cols, a.in_dim])
    if cfg.video_adapter:
        a = cfg.video_adapter
        video = _require(tensors, "input.video_tokens", where, [1, a.rows, a.cols, a.in_dim])
    x = _require(tensors, "input.x", where, [2 * n, u.horizon, u.traj_dim])
    t = _require(tensors, "input.t", where, [2])

    sched = Schedule(cfg.train_steps, cfg.beta_start, cfg.beta_end)
    runs = []
    for key in ("ddim", "hybrid"):
        hc = _field(meta, key, where, "meta", dict)
        steps = plan(sched, _field(hc, "ddim_steps", where, f"meta.{key}"), _field(hc, "ddpm_steps", where, f"meta.{key}"),
                     float(_field(hc, "eta", where, f"meta.{key}", (int, float))))
        start = _require(tensors, f"{key}.x_start", where)
        draws = sum(1 for s in steps if s.sigma > 0.0)
        noise_t = _require(tensors, f"{key}.noise", where, [draws, *start.shape]) if draws else None
        label = f"out.{key} ({hc['ddim_steps']} DDIM + {hc['ddpm_steps']} DDPM, eta {hc['eta']}, CFG {guidance:g}, {start.shape[0]} futures)"
        runs.append((key, label, steps, hc.get("clip_sample"), start, noise_t))

    def outputs(m: TrajectoryModel, dtype: torch.dtype) -> list[tuple[str, str, torch.Tensor]]:
        """(fixture tensor, label, the twin's value) for every output, computed in `dtype`."""
        cv = lambda a: None if a is None else a.to(dtype)  # noqa: E731
        res = []
        with torch.inference_mode():
            cond = m.encode_conditions(cv(past), cv(vm), cv(video))
            uncond = m.cond.unconditional()
            res.append(("out.cond", "out.cond", cond))
            res.append(("out.uncond", "out.uncond", uncond))
            res.append(("out.unet", "out.unet", m.unet(cv(x), t, torch.cat([cond, uncond]))))
            den = GuidedDenoiser(m, cond, guidance)
            res.append(("out.guided", f"out.guided (t={guided_t})", den(cv(x[:n]), guided_t)))
            for key, label, steps, clip, start, noise_t in runs:
                pool = [] if noise_t is None else [z.to(dtype) for z in noise_t.unbind(0)]

                def noise(shape: tuple, pool: list = pool, key: str = key) -> torch.Tensor:
                    if not pool:
                        raise TwinError(f"{where}: tensor {key}.noise has fewer draws than the plan needs")
                    return pool.pop(0)

                res.append((f"out.{key}", label, run_sampler(den, cv(start), steps, cfg.prediction, clip, noise)))
                if pool:
                    raise TwinError(f"{where}: tensor {key}.noise has {len(pool)} draws more than the plan uses")
        return res

    results = outputs(model, torch.float32)
    reference = outputs(copy.deepcopy(model).double(), torch.float64) if f64 else None

    print(f"fixture  {fixture}")
    print(f"weights  {origin}")
    print(f"model    {cfg.name!r}: down_dims {u.down_dims}, {unet_params:,} UNet / {n_params:,} total parameters, prediction {cfg.prediction}")
    extra = f" {'ours-f64':>10} {'twin-f64':>10}" if f64 else ""
    print(f"{'tensor':<66} {'shape':<13} {'max|ours|':>9} {'max abs diff':>12}{extra}  ok (<= {TOLERANCE:g})")
    ok_all = True
    for i, (key, label, twin) in enumerate(results):
        ours = _require(tensors, key, where)
        if tuple(twin.shape) != tuple(ours.shape):
            raise TwinError(f"{where}: tensor {key} has shape {list(ours.shape)}, the twin gives {list(twin.shape)}")
        diff = (twin - ours).abs().max().item()
        ok = diff <= TOLERANCE and math.isfinite(diff)
        ok_all &= ok
        col = ""
        if reference is not None:
            r = reference[i][2]
            col = f" {(ours.double() - r).abs().max().item():>10.2e} {(twin.double() - r).abs().max().item():>10.2e}"
        print(f"{label:<66} {str(list(ours.shape)):<13} {ours.abs().max().item():>9.4f} {diff:>12.3e}{col}  {'yes' if ok else 'NO'}")
    print(f"agreement: {'PASS' if ok_all else 'FAIL'}")
    return ok_all


# ------------------------------------------------------------------------------------------------
# bench: the full sampler, PyTorch vs ours


def cpu_info() -> dict[str, Any]:
    model, flags = "?", set()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            key, _, value = line.partition(":")
            key = key.strip()
            if key == "model name" and model == "?":
                model = value.strip()
            elif key == "flags" and not flags:
                flags = set(value.split())
    except OSError:
        pass
    return {
        "model": model,
        "cores": os.cpu_count(),
        "avx2": "avx2" in flags,
        "fma": "fma" in flags,
        "avx512": sorted(f for f in flags if f.startswith("avx512")),
    }


def default_egonav() -> Path:
    if os.environ.get("EGONAV_BIN"):
        return Path(os.environ["EGONAV_BIN"])
    target = Path(os.environ.get("CARGO_TARGET_DIR", REPO / "target"))
    return target / "release" / "egonav"


def _run_json(cmd: list[str], env: dict[str, str]) -> Any:
    try:
        p = subprocess.run(cmd, capture_output=True, text=True, env=env, check=False)
    except OSError as e:
        raise TwinError(f"{cmd[0]}: cannot be run: {e}") from None
    if p.returncode != 0:
        raise TwinError(f"{' '.join(cmd)} failed (exit {p.returncode}):\n{p.stderr.strip()}")
    try:
        return json.loads(p.stdout)
    except ValueError as e:
        raise TwinError(f"{' '.join(cmd)}: output is not JSON: {e}") from None


def time_torch(cfg: ModelCfg, samples: int, ddim: int, ddpm: int, guidance: Optional[float], repeats: int) -> dict[str, Any]:
    """As `measure::bench_sampler`: random weights and conditions, one warm-up, median of `repeats`."""
    torch.manual_seed(7)
    model = TrajectoryModel(cfg).eval()
    u = cfg.unet
    gen = torch.Generator().manual_seed(0)
    past = torch.randn(1, cfg.condition.past_steps, u.traj_dim, generator=gen)
    vm = torch.randn(1, cfg.vm_adapter.rows, cfg.vm_adapter.cols, cfg.vm_adapter.in_dim, generator=gen) if cfg.vm_adapter else None
    video = torch.randn(1, cfg.video_adapter.rows, cfg.video_adapter.cols, cfg.video_adapter.in_dim, generator=gen) if cfg.video_adapter else None
    steps = plan(Schedule(cfg.train_steps, cfg.beta_start, cfg.beta_end), ddim, ddpm, 0.0)

    def call(seed: int) -> torch.Tensor:
        g = torch.Generator().manual_seed(seed)
        # One sampler call = `TrajectoryModel::sample`: encode the conditions, draw, run, denormalise.
        den = GuidedDenoiser(model, model.encode_conditions(past, vm, video), guidance)
        x = torch.randn(samples, u.horizon, u.traj_dim, generator=g)
        x = run_sampler(den, x, steps, cfg.prediction, 4.0, lambda shape: torch.randn(shape, generator=g))
        return x * model.scale

    times = []
    with torch.inference_mode():
        call(0)
        for r in range(max(repeats, 1)):
            start = time.perf_counter()
            out = call(r + 1)
            times.append((time.perf_counter() - start) * 1e3)
    if not torch.isfinite(out).all():
        raise TwinError(f"config {cfg.name}: the PyTorch sampler produced non-finite values")
    times.sort()
    return {"ms_per_call": times[len(times) // 2], "ms_best": times[0], "repeats": len(times),
            "unet_params": sum(p.numel() for p in model.unet.parameters())}


def bench(args: argparse.Namespace) -> None:
    egonav = Path(args.egonav) if args.egonav else default_egonav()
    if not egonav.is_file():
        raise TwinError(f"{egonav}: no egonav binary (build it with `cargo build --release --locked`, or pass --egonav / EGONAV_BIN)")
    torch.set_num_threads(args.threads)
    env = dict(os.environ, RAYON_NUM_THREADS=str(args.threads))
    guidance = None if args.no_cfg else args.guidance
    names = [c for c in args.configs.split(",") if c]
    load_start = os.getloadavg()
    rows = []
    # Per configuration: PyTorch, then ours on the same configuration, so that both see the
    # machine in the same state (a shared machine's load drifts over minutes).
    for name in names:
        # The configuration exactly as egonav resolves it (a preset or a JSON file).
        info = _run_json([str(egonav), "model", "info", "--config", name, "--json"], env)
        cfg = ModelCfg.from_json(_field(info, "model", f"`egonav model info --config {name}`", "", dict),
                                 f"`egonav model info --config {name}`", "model")
        # Our bench gives configs of width >= 512 one timed call; so does the twin.
        repeats = min(args.repeats, 1) if max(cfg.unet.down_dims) >= 512 else args.repeats
        print(f"[torch] {name}: timing {args.samples} futures, {args.ddim}+{args.ddpm} steps, "
              f"guidance {guidance}, {repeats} call(s) after a warm-up ...", file=sys.stderr, flush=True)
        tr = time_torch(cfg, args.samples, args.ddim, args.ddpm, guidance, repeats)
        cmd = [str(egonav), "bench", "sampler", "--configs", name, "--samples", str(args.samples),
               "--ddim", str(args.ddim), "--ddpm", str(args.ddpm), "--repeats", str(args.repeats), "--json"]
        cmd += ["--no-cfg"] if args.no_cfg else ["--guidance", str(args.guidance)]
        print(f"[ours]  {' '.join(cmd[1:])} ...", file=sys.stderr, flush=True)
        ours = _run_json(cmd, env)
        results = ours.get("results") if isinstance(ours, dict) else None
        if not isinstance(results, list) or len(results) != 1 or not isinstance(results[0], dict):
            raise TwinError(f"{' '.join(cmd)}: field results is not one entry")
        rows.append((name, cfg, tr, results[0], ours.get("threads")))
    load = {"start": load_start, "end": os.getloadavg()}

    cpu = cpu_info()
    print(f"CPU      {cpu['model']} ({cpu['cores']} logical cores), AVX2 {'yes' if cpu['avx2'] else 'no'}, "
          f"AVX-512 {'yes (' + ' '.join(cpu['avx512']) + ')' if cpu['avx512'] else 'no'}")
    print(f"torch    {torch.__version__} (CPU capability {torch.backends.cpu.get_cpu_capability()}, "
          f"MKL {'yes' if torch.backends.mkl.is_available() else 'no'}, oneDNN {'yes' if torch.backends.mkldnn.is_available() else 'no'}), "
          f"{torch.get_num_threads()} intra-op threads; python {platform.python_version()}")
    print(f"ours     {egonav} ({rows[0][4]} rayon threads)")
    print(f"load     1-min load average {load['start'][0]:.2f} at the start, {load['end'][0]:.2f} at the end "
          f"(above {cpu['cores']}: other work shared the cores)")
    print(f"sampler  {args.samples} futures, {args.ddim} DDIM + {args.ddpm} DDPM steps, "
          f"{'no CFG' if guidance is None else f'CFG {guidance:g} batched'}; median (best) ms per call")
    print(f"{'config':<24} {'UNet params':>12} {'PyTorch ms':>20} {'ours ms':>20} {'ours/PyTorch':>13}")
    report = []
    for name, cfg, tr, orow, _ in rows:
        if orow.get("unet_params") != tr["unet_params"]:
            raise TwinError(f"config {name}: ours has {orow.get('unet_params')} UNet parameters, the twin {tr['unet_params']}")
        ratio = orow["ms_per_call"] / tr["ms_per_call"]
        print(f"{name:<24} {tr['unet_params'] / 1e6:>11.2f}M {tr['ms_per_call']:>11.1f} ({tr['ms_best']:>6.1f}) "
              f"{orow['ms_per_call']:>11.1f} ({orow['ms_best']:>6.1f}) {ratio:>12.2f}x")
        report.append({"config": name, "unet_params": tr["unet_params"], "torch": tr, "ours": orow})
    if args.json_out:
        out = Path(args.json_out).resolve()
        if (REPO / "models") in out.parents:
            raise TwinError(f"{out}: refusing to write under models/")
        out.write_text(json.dumps({"cpu": cpu, "torch": torch.__version__, "threads": args.threads,
                                   "ours_threads": rows[0][4], "load": load, "results": report}, indent=2))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="command", required=True)
    c = sub.add_parser("check", help="agreement with twin_fixture outputs (max abs diff <= 1e-4)")
    c.add_argument("fixtures", nargs="+", type=Path)
    c.add_argument("--checkpoint", type=Path, help="checkpoint folder (default: the one the fixture names)")
    c.add_argument("--threads", type=int, default=2)
    c.add_argument("--f64", action="store_true",
                   help="also run the twin in float64 and show how far ours and the twin (f32) are from it")
    b = sub.add_parser("bench", help="full-sampler timing, PyTorch vs `egonav bench sampler`")
    b.add_argument("--configs", default="bench", help="comma-separated presets or model JSON files (default bench)")
    b.add_argument("--egonav", help="our release binary (default $EGONAV_BIN, $CARGO_TARGET_DIR/release/egonav, target/release/egonav)")
    b.add_argument("--threads", type=int, default=2, help="PyTorch intra-op threads and RAYON_NUM_THREADS for ours (default 2)")
    b.add_argument("--samples", type=int, default=64)
    b.add_argument("--ddim", type=int, default=5)
    b.add_argument("--ddpm", type=int, default=5)
    b.add_argument("--guidance", type=float, default=2.0)
    b.add_argument("--no-cfg", action="store_true")
    b.add_argument("--repeats", type=int, default=5, help="timed calls after one warm-up (width >= 512: 1, as ours)")
    b.add_argument("--json-out", help="also write the figures as JSON here")
    args = ap.parse_args()
    try:
        if args.command == "check":
            torch.set_num_threads(args.threads)
            ok = True
            for f in args.fixtures:
                ok &= check(f, args.checkpoint, args.f64)
                print()
            return 0 if ok else 1
        bench(args)
        return 0
    except TwinError as e:
        print(f"torch_twin: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
