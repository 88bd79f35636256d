#!/usr/bin/env python3
"""sta-tfm's CPU backend against PyTorch on the same networks, side by side.

    python3 tools/bench_torch.py                 # validate, then every case, 3 rounds
    python3 tools/bench_torch.py --rounds 2 --reps 3 dst-mb-lite-4x36 small-train-b16
    python3 tools/bench_torch.py --validate-only

What it does:
1. Makes a throwaway virtual environment (default ~/.cache/sta-tfm-bench/venv,
   or --venv) with `pip install torch numpy safetensors` from PyPI, and runs
   itself again inside it.
2. Checks that its PyTorch DSTformer and STA-TFM (written below from
   MotionBERT's lib/model/DSTformer.py and this project's src/model) are the
   networks sta-tfm runs: the DSTformer against tests/fixtures (outputs of
   MotionBERT's own code), the STA-TFM against weights, inputs (missing views
   included) and outputs that `examples/bench_cpu.rs --export` writes.
3. Times each case alternately: sta-tfm (the bench_cpu example, best of --reps)
   then PyTorch (same), for --rounds rounds, both with --threads threads,
   and prints the best time of each side over all rounds, their ratio
   (sta-tfm / PyTorch, below 1 is faster), the least process CPU time (all
   threads) of a call on each side and their ratio (far less disturbed than
   wall time by other load on the machine), and the load average.

PyTorch runs in float32 on the CPU under torch.inference_mode for forward
cases; attention is MotionBERT's explicit softmax(q k^T * scale) v (or
F.scaled_dot_product_attention with --sdpa).
"""

import argparse
import json
import os
import subprocess
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CASES = [
    "dst-mb-lite-4x36",
    "dst-mb-lite-1x243",
    "dst-mb-4x36",
    "dst-mb-1x243",
    "paper-fwd-b1",
    "paper-fwd-b16",
    "small-train-b16",
    "dst-small-train-b16",
]


def ensure_venv(args):
    """Re-run inside a venv that has torch; create it on first use."""
    try:
        import torch  # noqa: F401
        import safetensors  # noqa: F401
        import numpy  # noqa: F401

        return
    except ImportError:
        pass
    if os.environ.get("STA_TFM_BENCH_IN_VENV"):
        sys.exit("bench_torch.py: torch is still missing inside the venv; see the pip output above")
    venv = os.path.expanduser(args.venv)
    py = os.path.join(venv, "bin", "python")
    if not os.path.exists(py):
        print(f"bench_torch.py: creating {venv} (pip install torch numpy safetensors)", flush=True)
        subprocess.check_call([sys.executable, "-m", "venv", venv])
    check = subprocess.run([py, "-c", "import torch, numpy, safetensors"], capture_output=True)
    if check.returncode != 0:
        subprocess.check_call([py, "-m", "pip", "install", "-q", "torch", "numpy", "safetensors"])
    env = dict(os.environ, STA_TFM_BENCH_IN_VENV="1")
    os.execve(py, [py, os.path.abspath(__file__)] + sys.argv[1:], env)


# ---------------------------------------------------------------- the networks
def build_modules():
    import torch
    import torch.nn as nn
    import torch.nn.functional as F

    class Attention(nn.Module):
        """Multi-head attention over one axis of x: [N, L, C] (MotionBERT's Attention)."""

        def __init__(self, dim, heads, qkv_bias=True, sdpa=False):
            super().__init__()
            self.heads = heads
            self.scale = (dim // heads) ** -0.5
            self.qkv = nn.Linear(dim, 3 * dim, bias=qkv_bias)
            self.proj = nn.Linear(dim, dim)
            self.sdpa = sdpa

        def forward(self, x, key_mask=None):
            # x: [N, L, C]; key_mask: [N, L] bool (True = valid) or None.
            n, l, c = x.shape
            h = self.heads
            qkv = self.qkv(x).reshape(n, l, 3, h, c // h).permute(2, 0, 3, 1, 4)
            q, k, v = qkv[0], qkv[1], qkv[2]  # [N, H, L, hd]
            if self.sdpa and key_mask is None:
                o = F.scaled_dot_product_attention(q, k, v)
            else:
                s = (q @ k.transpose(-2, -1)) * self.scale
                if key_mask is not None:
                    s = s.masked_fill(~key_mask[:, None, None, :], float("-inf"))
                p = s.softmax(dim=-1)
                if key_mask is not None:
                    p = torch.nan_to_num(p, nan=0.0)  # a row with no valid key gives 0
                o = p @ v
            return self.proj(o.transpose(1, 2).reshape(n, l, c))

    class Mlp(nn.Module):
        def __init__(self, dim, hidden, out=None):
            super().__init__()
            self.fc1 = nn.Linear(dim, hidden)
            self.fc2 = nn.Linear(hidden, out or dim)

        def forward(self, x):
            return self.fc2(F.gelu(self.fc1(x)))

    class DstBlock(nn.Module):
        """MotionBERT's Block with st_mode stage_st or stage_ts; x: [B, T, J, C]."""

        def __init__(self, dim, heads, mlp_hidden, eps, spatial_first, sdpa):
            super().__init__()
            ln = lambda: nn.LayerNorm(dim, eps=eps)  # noqa: E731
            self.norm1_s, self.norm1_t, self.norm2_s, self.norm2_t = ln(), ln(), ln(), ln()
            self.attn_s = Attention(dim, heads, sdpa=sdpa)
            self.attn_t = Attention(dim, heads, sdpa=sdpa)
            self.mlp_s = Mlp(dim, mlp_hidden)
            self.mlp_t = Mlp(dim, mlp_hidden)
            self.spatial_first = spatial_first

        def spatial(self, x):
            b, t, j, c = x.shape
            h = self.attn_s(self.norm1_s(x).reshape(b * t, j, c)).reshape(b, t, j, c)
            x = x + h
            return x + self.mlp_s(self.norm2_s(x))

        def temporal(self, x):
            b, t, j, c = x.shape
            h = self.norm1_t(x).permute(0, 2, 1, 3).reshape(b * j, t, c)
            h = self.attn_t(h).reshape(b, j, t, c).permute(0, 2, 1, 3)
            x = x + h
            return x + self.mlp_t(self.norm2_t(x))

        def forward(self, x):
            if self.spatial_first:
                return self.temporal(self.spatial(x))
            return self.spatial(self.temporal(x))

    class Dstformer(nn.Module):
        def __init__(self, cfg, sdpa=False):
            super().__init__()
            c = cfg["dim_feat"]
            hidden = int(c * cfg["mlp_ratio"])
            eps = cfg.get("ln_eps", 1e-6)
            self.cfg = cfg
            self.joints_embed = nn.Linear(cfg["dim_in"], c)
            self.pos_embed = nn.Parameter(torch.zeros(1, cfg["num_joints"], c))
            self.temp_embed = nn.Parameter(torch.zeros(1, cfg["maxlen"], 1, c))
            args = (c, cfg["num_heads"], hidden, eps)
            self.blocks_st = nn.ModuleList(DstBlock(*args, True, sdpa) for _ in range(cfg["depth"]))
            self.blocks_ts = nn.ModuleList(DstBlock(*args, False, sdpa) for _ in range(cfg["depth"]))
            self.ts_attn = nn.ModuleList(nn.Linear(2 * c, 2) for _ in range(cfg["depth"]))
            self.norm = nn.LayerNorm(c, eps=eps)
            self.pre_logits = nn.Sequential()
            self.pre_logits.add_module("fc", nn.Linear(c, cfg["dim_rep"]))
            self.head = nn.Linear(cfg["dim_rep"], cfg["dim_out"])

        def representation(self, x):
            b, t, j, _ = x.shape
            h = self.joints_embed(x) + self.pos_embed
            if self.cfg.get("temporal_embedding", "slice") == "interpolate":
                te = self.temp_embed[0, :, 0, :].t()[None]  # [1, C, maxlen]
                te = F.interpolate(te, size=t, mode="linear", align_corners=False)
                h = h + te[0].t()[None, :, None, :]
            else:
                h = h + self.temp_embed[:, :t]
            for st, ts, att in zip(self.blocks_st, self.blocks_ts, self.ts_attn):
                x_st, x_ts = st(h), ts(h)
                alpha = att(torch.cat([x_st, x_ts], dim=-1)).softmax(dim=-1)
                h = x_st * alpha[..., 0:1] + x_ts * alpha[..., 1:2]
            return torch.tanh(self.pre_logits(self.norm(h)))

        def forward(self, x):
            rep = self.representation(x)
            return rep, self.head(rep)

    class FusionBlock(nn.Module):
        """Pre-norm block attending over views, invalid views masked as keys."""

        def __init__(self, dim, heads, hidden, eps):
            super().__init__()
            self.norm1 = nn.LayerNorm(dim, eps=eps)
            self.attn = Attention(dim, heads)
            self.norm2 = nn.LayerNorm(dim, eps=eps)
            self.mlp = Mlp(dim, hidden)

        def forward(self, x, key_mask):
            x = x + self.attn(self.norm1(x), key_mask)
            return x + self.mlp(self.norm2(x))

    class StaTfm(nn.Module):
        """src/model/sta_tfm.rs: backbone per view, bottleneck, view fusion, masked view mean, head."""

        def __init__(self, cfg):
            super().__init__()
            bb = cfg["backbone"]
            self.cfg = cfg
            self.backbone = Dstformer(bb)
            cb, j, v = cfg["bottleneck"], bb["num_joints"], cfg["views"]
            d = j * cb
            self.bottleneck = nn.Linear(bb["dim_rep"], cb)
            self.view_embed = nn.Parameter(torch.zeros(v, d))
            hidden = int(d * cfg["fusion_mlp_ratio"])
            eps = cfg.get("ln_eps", 1e-6)
            self.fusion = nn.ModuleList(
                FusionBlock(d, cfg["fusion_heads"], hidden, eps) for _ in range(cfg["fusion_depth"])
            )
            self.norm = nn.LayerNorm(d, eps=eps)
            self.weighted_mean = nn.Module()
            self.weighted_mean.weight = nn.Parameter(torch.zeros(v))
            self.weighted_mean.bias = nn.Parameter(torch.zeros(1))
            self.head = Mlp(cb, cb, 3)

        def forward(self, x, mask):
            # x: [B, V, T, J, 3], mask: [B, V, T] (1 valid).
            b, v, t, j, _ = x.shape
            cb = self.cfg["bottleneck"]
            rep = self.backbone.representation(x.reshape(b * v, t, j, 3))
            z = self.bottleneck(rep).reshape(b, v, t, j * cb).permute(0, 2, 1, 3)
            h = (z + self.view_embed).reshape(b * t, v, j * cb)
            m = mask.permute(0, 2, 1).reshape(b * t, v)
            for blk in self.fusion:
                h = blk(h, m != 0)
            h = self.norm(h)
            em = m * torch.exp(self.weighted_mean.weight)
            a = em / (em.sum(dim=-1, keepdim=True) + 1e-12)
            y = (a[:, None, :] @ h)[:, 0] + self.weighted_mean.bias
            return self.head(y.reshape(b, t, j, cb))

    def losses(pred, target):
        """MPJPE + MPJVE (unweighted), as src/ops/loss.rs."""
        pe = (pred - target).norm(dim=-1).mean()
        vel = (pred[:, 1:] - pred[:, :-1]) - (target[:, 1:] - target[:, :-1])
        return pe + vel.norm(dim=-1).mean()

    return Dstformer, StaTfm, losses


def dst_config(name):
    mb_lite = dict(dim_in=3, dim_out=3, dim_feat=256, dim_rep=512, depth=5, num_heads=8,
                   mlp_ratio=4.0, num_joints=17, maxlen=243, ln_eps=1e-6)
    if name == "mb-lite":
        return mb_lite
    if name == "mb":
        return dict(mb_lite, dim_feat=512, mlp_ratio=2.0)
    if name == "small":
        return dict(mb_lite, dim_feat=64, dim_rep=128, depth=2, num_heads=4, mlp_ratio=2.0)
    raise ValueError(name)


def sta_config(name):
    if name == "paper":
        return dict(backbone=dict(dst_config("mb-lite"), temporal_embedding="interpolate"), views=4,
                    bottleneck=64, fusion_depth=4, fusion_heads=8, fusion_mlp_ratio=1.75, ln_eps=1e-6)
    if name == "small":
        return dict(backbone=dict(dst_config("small"), temporal_embedding="interpolate"), views=4,
                    bottleneck=16, fusion_depth=2, fusion_heads=4, fusion_mlp_ratio=2.0, ln_eps=1e-6)
    raise ValueError(name)


def config_from_metadata(meta, prefix=""):
    num = lambda k, d: type(d)(meta.get(prefix + k, d))  # noqa: E731
    base = dst_config("mb-lite")
    cfg = {k: num(k, v) for k, v in base.items()}
    cfg["temporal_embedding"] = meta.get(prefix + "temporal_embedding", "slice")
    return cfg


def load_weights(model, path):
    import torch
    from safetensors import safe_open

    with safe_open(path, framework="pt") as f:
        state = {k: f.get_tensor(k) for k in f.keys()}
        meta = f.metadata() or {}
    own = model.state_dict()
    missing = sorted(set(own) - set(state))
    unexpected = sorted(set(state) - set(own))
    if missing or unexpected:
        sys.exit(f"{path}: keys differ from the PyTorch model: missing {missing[:5]}, unexpected {unexpected[:5]}")
    for k, v in state.items():
        if tuple(own[k].shape) != tuple(v.shape):
            sys.exit(f"{path}: {k} is {tuple(v.shape)}, the PyTorch model has {tuple(own[k].shape)}")
    with torch.no_grad():
        model.load_state_dict({k: v.float() for k, v in state.items()})
    return meta


def read_tensors(path):
    from safetensors import safe_open

    with safe_open(path, framework="pt") as f:
        return {k: f.get_tensor(k) for k in f.keys()}


def check(name, got, want, atol, rtol):
    err = (got - want).abs()
    bad = err > atol + rtol * want.abs()
    worst = err.max().item()
    status = "ok" if not bad.any() else "MISMATCH"
    print(f"  {name:<28} max |diff| {worst:.2e}  (|a-b| <= {atol:g} + {rtol:g}|b|)  {status}")
    return not bad.any()


def validate(modules, bench_bin):
    """The PyTorch networks reproduce MotionBERT's outputs and sta-tfm's."""
    import torch

    Dstformer, StaTfm, losses = modules
    fx = os.path.join(ROOT, "tests", "fixtures")
    print("validation (float32 on both sides; |a-b| <= 1e-5 + 1e-4|b|, tighter than the 1e-4 abs bound of tests/dstformer.rs):")
    ok = True
    from safetensors import safe_open

    with safe_open(os.path.join(fx, "dstformer_small_weights.safetensors"), framework="pt") as f:
        meta = f.metadata() or {}
    dst = Dstformer(config_from_metadata(meta)).eval()
    load_weights(dst, os.path.join(fx, "dstformer_small_weights.safetensors"))
    io = read_tensors(os.path.join(fx, "dstformer_small_io.safetensors"))
    with torch.no_grad():
        rep, out = dst(io["input"])
    ok &= check("DSTformer rep vs MotionBERT", rep, io["rep"], 1e-5, 1e-4)
    ok &= check("DSTformer out vs MotionBERT", out, io["out"], 1e-5, 1e-4)

    tmp = os.path.join(os.path.expanduser("~"), ".cache", "sta-tfm-bench", "export")
    subprocess.check_call([bench_bin, "--export", tmp])
    sta = StaTfm(sta_config("small")).eval()
    load_weights(sta, os.path.join(tmp, "sta_tfm_small.safetensors"))
    io = read_tensors(os.path.join(tmp, "sta_tfm_small_io.safetensors"))
    with torch.no_grad():
        pose = sta(io["input"], io["mask"])
        loss = losses(pose, io["target"])
    ok &= check("STA-TFM small pose3d vs ours", pose, io["pose3d"], 1e-5, 1e-4)
    ok &= check("STA-TFM small loss vs ours", loss.reshape(1), io["loss"], 1e-5, 1e-4)
    if not ok:
        sys.exit("bench_torch.py: the PyTorch networks do not reproduce the reference outputs; not timing")
    return ok


# ---------------------------------------------------------------- timing
def torch_case(modules, case, sdpa):
    """A zero-argument callable doing one unit of the case's work."""
    import torch

    Dstformer, StaTfm, losses = modules
    gen = torch.Generator().manual_seed(0)

    def inp(*shape):
        return torch.rand(*shape, generator=gen) * 2 - 1

    if case == "dst-small-train-b16":
        # Backbone pretraining: 16 windows x 4 views as 64 sequences of 36 frames, all parameters trained.
        m = Dstformer(dst_config("small")).train()
        opt = torch.optim.AdamW(m.parameters(), lr=1e-4, weight_decay=0.01, eps=1e-8)
        x, target = inp(64, 36, 17, 3), inp(64, 36, 17, 3)

        def run():
            opt.zero_grad(set_to_none=True)
            loss = losses(m(x)[1], target)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(m.parameters(), 1.0)
            opt.step()
            loss.item()

        return run
    if case.startswith("dst-"):
        preset = "mb-lite" if case.startswith("dst-mb-lite") else "mb"
        b, t = (4, 36) if case.endswith("4x36") else (1, 243)
        m = Dstformer(dst_config(preset), sdpa=sdpa).eval()
        x = inp(b, t, 17, 3)

        def run():
            with torch.inference_mode():
                m(x)

        return run
    if case.startswith("paper-fwd"):
        b = int(case.split("-b")[-1])
        m = StaTfm(sta_config("paper")).eval()
        x, mask = inp(b, 4, 36, 17, 3), torch.ones(b, 4, 36)

        def run():
            with torch.inference_mode():
                m(x, mask)

        return run
    if case == "small-train-b16":
        b = 16
        m = StaTfm(sta_config("small")).train()
        for p in m.backbone.parameters():
            p.requires_grad_(False)  # frozen, as the `small` preset trains
        opt = torch.optim.AdamW([p for p in m.parameters() if p.requires_grad], lr=1e-4,
                                weight_decay=0.01, eps=1e-8)
        x, mask, target = inp(b, 4, 36, 17, 3), torch.ones(b, 4, 36), inp(b, 36, 17, 3)

        def run():
            opt.zero_grad(set_to_none=True)
            loss = losses(m(x, mask), target)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(m.parameters(), 1.0)
            opt.step()
            loss.item()

        return run
    raise ValueError(f"unknown case {case}")


def time_torch(modules, case, reps, warmup, sdpa):
    """(best wall ms, least process CPU ms) of `reps` calls."""
    run = torch_case(modules, case, sdpa)
    for _ in range(warmup):
        run()
    ms, cpu = [], []
    for _ in range(reps):
        t0, c0 = time.perf_counter(), time.process_time()
        run()
        ms.append((time.perf_counter() - t0) * 1e3)
        cpu.append((time.process_time() - c0) * 1e3)
    return min(ms), min(cpu)


def time_ours(bench_bin, case, reps, warmup, threads):
    """(best wall ms, least process CPU ms) from the bench_cpu example."""
    out = subprocess.check_output(
        [bench_bin, "--reps", str(reps), "--warmup", str(warmup), "--threads", str(threads), case],
        text=True,
    )
    r = json.loads(out.strip().splitlines()[-1])
    return r["best_ms"], r.get("cpu_ms") or float("nan")


def load():
    return " ".join(f"{v:.2f}" for v in os.getloadavg())


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("cases", nargs="*", help=f"cases (default all): {', '.join(CASES)}")
    ap.add_argument("--rounds", type=int, default=3, help="alternations of (sta-tfm, PyTorch) per case")
    ap.add_argument("--reps", type=int, default=3, help="timed calls per side per round (best kept)")
    ap.add_argument("--warmup", type=int, default=1)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--sdpa", action="store_true", help="PyTorch DSTformer attention through F.scaled_dot_product_attention")
    ap.add_argument("--venv", default="~/.cache/sta-tfm-bench/venv")
    ap.add_argument("--bin", default=os.path.join(ROOT, "target", "release", "examples", "bench_cpu"),
                    help="the bench_cpu example (built by this script unless --no-build)")
    ap.add_argument("--no-build", action="store_true")
    ap.add_argument("--validate-only", action="store_true")
    ap.add_argument("--json", help="also write the results here")
    args = ap.parse_args()
    for c in args.cases:
        if c not in CASES:
            sys.exit(f"bench_torch.py: unknown case {c!r}; cases: {', '.join(CASES)}")
    ensure_venv(args)

    import torch

    torch.set_num_threads(args.threads)
    torch.set_num_interop_threads(1)
    if not args.no_build:
        subprocess.check_call(["cargo", "build", "--release", "--example", "bench_cpu"], cwd=ROOT)
    modules = build_modules()
    validate(modules, args.bin)
    if args.validate_only:
        return
    cases = args.cases or CASES
    print(f"\ntorch {torch.__version__}, {args.threads} threads each; load before: {load()}", flush=True)
    results = []
    for case in cases:
        ours, theirs, ours_cpu, theirs_cpu = [], [], [], []
        for _ in range(args.rounds):
            w, c = time_ours(args.bin, case, args.reps, args.warmup, args.threads)
            ours.append(w)
            ours_cpu.append(c)
            w, c = time_torch(modules, case, args.reps, args.warmup, args.sdpa)
            theirs.append(w)
            theirs_cpu.append(c)
        r = dict(case=case, sta_tfm_ms=min(ours), torch_ms=min(theirs), ratio=min(ours) / min(theirs),
                 sta_tfm_cpu_ms=min(ours_cpu), torch_cpu_ms=min(theirs_cpu),
                 cpu_ratio=min(ours_cpu) / min(theirs_cpu),
                 sta_tfm_rounds=ours, torch_rounds=theirs, load=load())
        results.append(r)
        print(f"  {case:<20} sta-tfm {r['sta_tfm_ms']:9.1f} ms   PyTorch {r['torch_ms']:9.1f} ms   "
              f"ratio {r['ratio']:.2f}   CPU time {r['sta_tfm_cpu_ms']:.0f} / {r['torch_cpu_ms']:.0f} ms "
              f"= {r['cpu_ratio']:.2f}   (load {r['load']})", flush=True)
    print(f"load after: {load()}")
    print("\n| case | sta-tfm | PyTorch | ratio | CPU time sta-tfm / PyTorch | CPU ratio |\n|---|---|---|---|---|---|")
    for r in results:
        print(f"| {r['case']} | {r['sta_tfm_ms']:.0f} ms | {r['torch_ms']:.0f} ms | {r['ratio']:.2f} | "
              f"{r['sta_tfm_cpu_ms']:.0f} / {r['torch_cpu_ms']:.0f} ms | {r['cpu_ratio']:.2f} |")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(dict(torch=torch.__version__, threads=args.threads, results=results), f, indent=1)


if __name__ == "__main__":
    main()
