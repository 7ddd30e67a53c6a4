"""Benchmark the encoders at paper scale side by side: N = 20000 -> N' = 2000, C = 240, with attention.

    python benchmarks/encoders.py                # batch 1 and 8, CPU (and CUDA if present)
    python benchmarks/encoders.py --quick        # batch 1 only, one timed repeat
    python benchmarks/encoders.py --batches 1 8 --device cpu --threads 2

Each (encoder, batch, device) runs in a fresh subprocess built from ``conf/encoder/<name>.yaml`` alone:
parameters, forward time (eval, no grad), forward+backward time (train mode), and peak memory of the
forward+backward (CPU: rise of the process's peak RSS over the RSS before; CUDA: max allocated).
Forward+backward at a batch whose estimated memory (8 x batch-1 peak) exceeds 70% of the available RAM
is skipped and marked so. Times are the best of ``--repeats`` after one warm-up call.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys

import torch

ENCODERS = {
    "pointnet2": ("pointnet2", {}),
    "pointnext-b": ("pointnext", {"variant": "b"}),
    "pointnext-s": ("pointnext", {"variant": "s"}),
    "spotr": ("spotr", {}),
}

_CHILD = r"""
import json, os, resource, sys, time
import torch
from hydra.utils import instantiate
from omegaconf import OmegaConf
from vmfcontact import CONF_DIR
a = sys.argv
cfg_name, overrides, b, n, device = a[1], json.loads(a[2]), int(a[3]), int(a[4]), a[5]
threads, repeats, do_train = int(a[6]), int(a[7]), a[8] == "1"
torch.set_num_threads(threads)
cfg = OmegaConf.merge(OmegaConf.load(os.path.join(CONF_DIR, "encoder", f"{cfg_name}.yaml")), overrides)
torch.manual_seed(0)
enc = instantiate(cfg).to(device)
g = torch.Generator().manual_seed(0)
xyz = (torch.rand(b, n, 3, generator=g) * torch.tensor([0.8, 0.8, 0.3])).to(device)
sync = (lambda: torch.cuda.synchronize()) if device == "cuda" else (lambda: None)
def best(fn):
    fn(); sync()
    t = float("inf")
    for _ in range(repeats):
        s = time.perf_counter(); fn(); sync(); t = min(t, time.perf_counter() - s)
    return t
out = {"params": sum(p.numel() for p in enc.parameters())}
enc.eval()
with torch.no_grad():
    out["fwd"] = best(lambda: enc(xyz))
if do_train:
    enc.train()
    def step():
        enc.zero_grad(set_to_none=True)
        enc(xyz).features.square().mean().backward()
    page = os.sysconf("SC_PAGE_SIZE")
    if device == "cuda":
        torch.cuda.reset_peak_memory_stats(); base = torch.cuda.memory_allocated()
    else:
        base = int(open("/proc/self/statm").read().split()[1]) * page
    out["fwd_bwd"] = best(step)
    if device == "cuda":
        out["peak"] = torch.cuda.max_memory_allocated() - base
    else:
        out["peak"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024 - base
print(json.dumps(out))
"""


def mem_available() -> int:
    with open("/proc/meminfo") as f:
        for line in f:
            if line.startswith("MemAvailable"):
                return int(line.split()[1]) * 1024
    return 0


def run(
    cfg: str, overrides: dict, b: int, n: int, device: str, threads: int, repeats: int, train: bool
) -> dict:
    cmd = [
        sys.executable,
        "-c",
        _CHILD,
        cfg,
        json.dumps(overrides),
        str(b),
        str(n),
        device,
        str(threads),
        str(repeats),
        "1" if train else "0",
    ]
    res = subprocess.run(cmd, capture_output=True, text=True)
    if res.returncode != 0:
        tail = (res.stderr.strip().splitlines() or ["killed"])[-1]
        return {"error": f"rc {res.returncode}: {tail[:60]}"}
    return json.loads(res.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, default=20000)
    ap.add_argument("--batches", type=int, nargs="+", default=[1, 8])
    ap.add_argument("--quick", action="store_true", help="batch 1 only, one timed repeat")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--device", choices=["cpu", "cuda", "all"], default="all")
    ap.add_argument("--encoders", nargs="+", default=list(ENCODERS), choices=list(ENCODERS))
    args = ap.parse_args()
    sys.stdout.reconfigure(line_buffering=True)
    batches = [1] if args.quick else args.batches
    repeats = 1 if args.quick else args.repeats
    devices = ["cpu", "cuda"] if args.device == "all" else [args.device]
    devices = [d for d in devices if d == "cpu" or torch.cuda.is_available()]
    print(
        f"torch {torch.__version__}, threads {args.threads}, N={args.n} -> N'=2000, C=240, attention on; "
        f"devices {devices}, batches {batches}, best of {repeats}"
    )
    rows = []
    for device in devices:
        for name in args.encoders:
            cfg, ov = ENCODERS[name]
            peak1 = None
            for b in sorted(batches):
                train = True
                if device == "cpu" and peak1 is not None and peak1 * b > 0.7 * mem_available():
                    train = False
                r = run(cfg, ov, b, args.n, device, args.threads, repeats, train)
                if b == 1 and "peak" in r:
                    peak1 = r["peak"]
                if "error" in r:
                    rows.append([name, device, str(b), "-", r["error"], "", "", ""])
                    continue
                fb = f"{r['fwd_bwd']:.2f}" if "fwd_bwd" in r else "skipped (memory)"
                pk = f"{r['peak'] / 2**30:.2f}" if "peak" in r else "-"
                rows.append([name, device, str(b), f"{r['params'] / 1e6:.2f}", f"{r['fwd']:.2f}", fb, pk, ""])
    # ratios against PointNet++ at the same device and batch
    ref = {(r[1], r[2]): r for r in rows if r[0] == "pointnet2"}
    for r in rows:
        base = ref.get((r[1], r[2]))
        try:
            r[7] = f"{float(r[4]) / float(base[4]):.2f}x / " + (
                f"{float(r[5]) / float(base[5]):.2f}x" if r[5][0].isdigit() and base[5][0].isdigit() else "-"
            )
        except (TypeError, ValueError, IndexError):
            r[7] = "-"
    header = [
        "encoder",
        "device",
        "batch",
        "params M",
        "fwd s",
        "fwd+bwd s",
        "peak GB (f+b)",
        "vs PointNet++ (f / f+b)",
    ]
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(header)]
    print("  ".join(h.ljust(w) for h, w in zip(header, widths)))
    print("  ".join("-" * w for w in widths))
    for r in rows:
        print("  ".join(c.ljust(w) for c, w in zip(r, widths)))


if __name__ == "__main__":
    main()
