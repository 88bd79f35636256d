#!/usr/bin/env python3
"""Convert a MotionBERT checkpoint to a self-describing safetensors file for sta-tfm.

    python3 tools/convert_motionbert.py CHECKPOINT.bin OUT.safetensors [--heads 8] [--temporal slice|interpolate]

The released MotionBERT / MotionBERT-Lite checkpoints (github Walter0807/MotionBERT) store
the DSTformer's state_dict under checkpoint['model_pos'], with a `module.` prefix from
DataParallel. This script strips the prefix, infers the sizes from the tensor shapes
(dim_feat, dim_rep, depth, mlp_ratio, maxlen), and writes the metadata sta-tfm reads
(`arch`: dstformer plus the config). The number of heads cannot be read from the shapes;
both released models use 8 (the default here).

Needs: torch and safetensors (pip install torch safetensors).
"""
import argparse
import re
import sys


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("checkpoint")
    ap.add_argument("out")
    ap.add_argument("--heads", type=int, default=8, help="attention heads (not recoverable from shapes); 8 for the released models")
    ap.add_argument("--temporal", choices=["slice", "interpolate"], default="slice",
                    help="how temp_embed is fitted to T < maxlen frames (MotionBERT slices)")
    args = ap.parse_args()

    import torch
    from safetensors.torch import save_file

    ckpt = torch.load(args.checkpoint, map_location="cpu")
    state = ckpt.get("model_pos", ckpt) if isinstance(ckpt, dict) else ckpt
    if not isinstance(state, dict):
        sys.exit(f"{args.checkpoint}: expected a state_dict (or a dict with 'model_pos'), got {type(state).__name__}")
    tensors = {}
    for name, t in state.items():
        if not hasattr(t, "dtype"):
            continue
        key = name[len("module."):] if name.startswith("module.") else name
        tensors[key] = t.detach().to(torch.float32).contiguous()

    def need(key):
        if key not in tensors:
            sys.exit(f"{args.checkpoint}: no tensor {key!r}; is this a DSTformer checkpoint?")
        return tensors[key]

    dim_feat, dim_in = need("joints_embed.weight").shape
    dim_rep = need("pre_logits.fc.weight").shape[0]
    dim_out = need("head.weight").shape[0]
    maxlen = need("temp_embed").shape[1]
    num_joints = need("pos_embed").shape[1]
    depth = 1 + max(int(m.group(1)) for k in tensors if (m := re.match(r"blocks_st\.(\d+)\.", k)))
    hidden = need("blocks_st.0.mlp_s.fc1.weight").shape[0]
    if dim_feat % args.heads:
        sys.exit(f"dim_feat {dim_feat} is not divisible by --heads {args.heads}")
    need("ts_attn.0.weight")
    mlp_ratio = hidden / dim_feat
    meta = {
        "arch": "dstformer",
        "dim_in": str(dim_in),
        "dim_out": str(dim_out),
        "dim_feat": str(dim_feat),
        "dim_rep": str(dim_rep),
        "depth": str(depth),
        "num_heads": str(args.heads),
        "mlp_ratio": f"{mlp_ratio:g}",
        "num_joints": str(num_joints),
        "maxlen": str(maxlen),
        "qkv_bias": "true" if "blocks_st.0.attn_s.qkv.bias" in tensors else "false",
        # MotionBERT's load_backbone builds LayerNorm with eps 1e-6.
        "ln_eps": "0.000001",
        "temporal_embedding": args.temporal,
        "source": args.checkpoint,
    }
    save_file(tensors, args.out, metadata=meta)
    n = sum(t.numel() for t in tensors.values())
    print(f"wrote {args.out}: {len(tensors)} tensors, {n} parameters, dim_feat {dim_feat}, depth {depth}, "
          f"mlp_ratio {mlp_ratio:g}, dim_rep {dim_rep}, maxlen {maxlen}")
    print(f"check it with: sta-tfm inspect --weights {args.out}")


if __name__ == "__main__":
    main()
