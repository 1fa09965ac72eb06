#!/usr/bin/env python3
"""Makes the DINOv3 reference fixture for `tests/dinov3_reference.rs` (run by hand, not by CI).

Builds a tiny random-weight DINOv3 ViT with the `transformers` implementation (same code path as
ViT-S/16: patch 16, register tokens, RoPE on patch tokens, LayerScale; only narrower and
shallower), runs it on a fixed random input, and writes into tests/fixtures/:
  dinov3_tiny.safetensors      weights under the Hugging Face names
  dinov3_tiny_io.safetensors   pixel_values [2, 3, 32, 48] and last_hidden_state
  dinov3_tiny_config.json      the transformers config

    python3 -m venv /tmp/venv && /tmp/venv/bin/pip install torch transformers safetensors
    /tmp/venv/bin/python crates/egonav-model/scripts/make_dinov3_fixture.py
"""

import json
import pathlib

import torch
from safetensors.torch import save_file
from transformers import DINOv3ViTConfig, DINOv3ViTModel

OUT = pathlib.Path(__file__).resolve().parent.parent / "tests" / "fixtures"


def main() -> None:
    torch.manual_seed(0)
    cfg = DINOv3ViTConfig(
        patch_size=16,
        hidden_size=32,
        intermediate_size=64,
        num_hidden_layers=2,
        num_attention_heads=2,
        num_register_tokens=4,
        image_size=48,
        layerscale_value=0.5,
        query_bias=True,
        key_bias=False,
        value_bias=True,
        proj_bias=True,
        mlp_bias=True,
    )
    model = DINOv3ViTModel(cfg).eval()
    with torch.no_grad():
        # Random values everywhere (norm scales near 1) so every parameter matters.
        for name, p in model.named_parameters():
            base = 1.0 if ("norm" in name and name.endswith("weight")) else 0.0
            p.copy_(base + 0.2 * torch.randn_like(p))
        pixels = torch.randn(2, 3, 32, 48)
        out = model(pixel_values=pixels).last_hidden_state
    OUT.mkdir(parents=True, exist_ok=True)
    save_file({k: v.contiguous() for k, v in model.state_dict().items()}, OUT / "dinov3_tiny.safetensors")
    save_file({"pixel_values": pixels.contiguous(), "last_hidden_state": out.contiguous()}, OUT / "dinov3_tiny_io.safetensors")
    (OUT / "dinov3_tiny_config.json").write_text(json.dumps(cfg.to_dict(), indent=2, default=str))
    print("wrote", OUT, "output", tuple(out.shape))


if __name__ == "__main__":
    main()
