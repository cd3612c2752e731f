"""Micro-benchmark (GPU) behind ``stacked_models.SPLIT_MATRICES``: the weight gradient X^T dY of each layer of
the paired actor-critic over a minibatch's rows, as one batched matmul of 2 (actor, critic) x B blocks, with each
matrix's rows cut into s chunks (then summed over the chunks), against two plain matmuls; beside it the layer's
forward and input-gradient matmuls. Microseconds per call, CUDA events over 50 calls.

    python experiments/bench_weight_grad.py                   # humanoid-sized layers, 24576-row minibatches
    python experiments/bench_weight_grad.py --obs 45 --blocks 1 8
"""

from __future__ import annotations

import argparse
from collections.abc import Callable

import torch


def time_us(fn: Callable[[], object], calls: int = 50) -> float:
    fn()
    torch.cuda.synchronize()
    start, end = torch.cuda.Event(enable_timing=True), torch.cuda.Event(enable_timing=True)
    start.record()
    for _ in range(calls):
        fn()
    end.record()
    torch.cuda.synchronize()
    return start.elapsed_time(end) / calls * 1e3


def chunked_weight_grad(x: torch.Tensor, g: torch.Tensor, chunks: int) -> torch.Tensor:
    """(n, rows, i), (n, rows, o) -> (n, i, o): each matrix's rows in ``chunks`` pieces, one bmm, summed."""
    n, rows, i = x.shape
    xs, gs = x.view(n * chunks, rows // chunks, i), g.view(n * chunks, rows // chunks, g.shape[-1])
    out = torch.bmm(xs.transpose(1, 2), gs)
    return out if chunks == 1 else out.view(n, chunks, i, -1).sum(1)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--rows", type=int, default=24576, help="a minibatch's rows (4096 worlds x 24 steps / 4)")
    p.add_argument("--obs", type=int, default=348, help="the first layer's input width")
    p.add_argument("--blocks", type=int, nargs="+", default=[1, 8], help="blocks sharing the rows (1: one learner)")
    a = p.parse_args()
    torch.backends.cuda.matmul.allow_tf32 = True
    print(torch.cuda.get_device_name(), "torch", torch.__version__)
    layers = [(a.obs, 256), (256, 128), (128, 128), (128, 24)]
    for dtype in (torch.float32, torch.bfloat16):
        for blocks in a.blocks:
            rows = a.rows // blocks
            for i, o in layers:
                x = torch.randn(2 * blocks, rows, i, device="cuda", dtype=dtype)
                g = torch.randn(2 * blocks, rows, o, device="cuda", dtype=dtype)
                w = torch.randn(2 * blocks, i, o, device="cuda", dtype=dtype)
                row = [f"{dtype} B={blocks} rows={rows} {i}x{o}:"]
                for s in (c for c in (1, 2, 4, 8, 16, 32) if rows % c == 0):
                    row.append(f"s{s} {time_us(lambda s=s, x=x, g=g: chunked_weight_grad(x, g, s)):.0f}us")
                if blocks == 1:
                    row.append(f"2mm {time_us(lambda x=x, g=g: (x[0].T @ g[0], x[1].T @ g[1])):.0f}us")
                row.append(f"fwd {time_us(lambda x=x, w=w: torch.bmm(x, w)):.0f}us "
                           f"dX {time_us(lambda g=g, w=w: torch.bmm(g, w.transpose(1, 2))):.0f}us")
                print(" ".join(row), flush=True)


if __name__ == "__main__":
    main()
