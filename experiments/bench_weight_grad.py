"""Micro-benchmark (GPU): the paired layout's weight-gradient matmul, X^T dY over a minibatch's rows, per layer,
as one batched matmul of 2 (actor, critic) x B blocks, split over the rows s ways then summed, or as plain mm.
Usage: python experiments/bench_weight_grad.py [--rows 24576] [--obs 348]"""
import argparse
import torch

p = argparse.ArgumentParser()
p.add_argument("--rows", type=int, default=24576)
p.add_argument("--obs", type=int, default=348)
p.add_argument("--blocks", type=int, nargs="+", default=[1, 8])
a = p.parse_args()
torch.backends.cuda.matmul.allow_tf32 = True
dims = [(a.obs, 256), (256, 128), (128, 128), (128, 24)]


def t(f, n=50):
    f(); torch.cuda.synchronize()
    s, e = torch.cuda.Event(enable_timing=True), torch.cuda.Event(enable_timing=True)
    s.record()
    for _ in range(n):
        f()
    e.record(); torch.cuda.synchronize()
    return s.elapsed_time(e) / n * 1e3


print(torch.cuda.get_device_name(), torch.__version__)
for dt in (torch.float32, torch.bfloat16):
    for B in a.blocks:
        m = a.rows // B
        for i, o in dims:
            x = torch.randn(B * 2, m, i, device="cuda", dtype=dt)
            g = torch.randn(B * 2, m, o, device="cuda", dtype=dt)
            row = [f"{dt} B={B} rows={m} {i}x{o}:"]
            for s in (1, 2, 4, 8, 16, 32):
                if m % s:
                    continue
                xs, gs = x.view(B * 2 * s, m // s, i), g.view(B * 2 * s, m // s, o)
                f = (lambda: torch.bmm(x.transpose(1, 2), g)) if s == 1 else \
                    (lambda xs=xs, gs=gs, s=s: torch.bmm(xs.transpose(1, 2), gs).view(B * 2, s, i, o).sum(1))
                row.append(f"s{s} {t(f):.0f}us")
            if B == 1:
                row.append(f"2mm {t(lambda: (x[0].T @ g[0], x[1].T @ g[1])):.0f}us")
            fw = torch.randn(B * 2, i, o, device="cuda", dtype=dt)
            row.append(f"fwd {t(lambda: torch.bmm(x, fw)):.0f}us dX {t(lambda: torch.bmm(g, fw.transpose(1, 2))):.0f}us")
            print(" ".join(row), flush=True)
