"""Does ``optim.autocast=bf16`` make an update cheaper on this host? float32 vs bfloat16 autocast.

Times the arithmetic of a SAC update with the run's network shapes (MLP 256x3; FetchPush-v4's
28-dim policy input, 4-dim action): the twin critics' forward and backward on a batch and the
actor's forward and backward through one critic, in float32 and under
``torch.autocast("cpu"|"cuda", dtype=torch.bfloat16)`` (what ``optim.autocast=bf16`` wraps the
loss forward in), interleaved in one process, median of ``--rounds`` blocks. On CPUs without
bf16 matrix units (AVX2 only, no AVX512-BF16 or AMX) PyTorch converts on every op and bfloat16
is several times slower than float32; where it wins, ``+preset=cheap`` is worth screening, and
``+preset=half_batch`` (batch 256, float32) otherwise.

    python benchmarks/autocast.py            # batches 256 and 512, on CPU
    python benchmarks/autocast.py --device cuda
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch
from torch import nn


def _mlp(n_in: int, n_out: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(n_in, 256), nn.ReLU(), nn.Linear(256, 256), nn.ReLU(),
                         nn.Linear(256, 256), nn.ReLU(), nn.Linear(256, n_out))


def update_ms(batch: int, bf16: bool, device: torch.device, updates: int, rounds: int) -> float:
    """The median over ``rounds`` of the mean milliseconds of one update's arithmetic."""
    torch.manual_seed(0)
    obs_dim, act_dim = 28, 4
    critics = [_mlp(obs_dim + act_dim, 1).to(device) for _ in range(2)]
    actor = _mlp(obs_dim, 2 * act_dim).to(device)
    obs, act = torch.randn(batch, obs_dim, device=device), torch.randn(batch, act_dim, device=device)

    def one() -> None:
        with torch.autocast(device.type, dtype=torch.bfloat16, enabled=bf16):
            q = sum(c(torch.cat([obs, act], -1)).float().mean() for c in critics)
        q.backward()
        with torch.autocast(device.type, dtype=torch.bfloat16, enabled=bf16):
            mu = actor(obs)[:, :act_dim].tanh()
            pi = critics[0](torch.cat([obs, mu], -1)).float().mean()
        pi.backward()

    def sync() -> None:
        if device.type == "cuda":
            torch.cuda.synchronize(device)

    for _ in range(3):
        one()
    blocks = []
    for _ in range(rounds):
        sync()
        t = time.perf_counter()
        for _ in range(updates):
            one()
        sync()
        blocks.append(1e3 * (time.perf_counter() - t) / updates)
    return statistics.median(blocks)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--device", default="cpu")
    p.add_argument("--batches", type=int, nargs="+", default=[256, 512])
    p.add_argument("--updates", type=int, default=10, help="updates per timed block")
    p.add_argument("--rounds", type=int, default=5, help="blocks per setting (median reported)")
    args = p.parse_args()
    device = torch.device(args.device)
    cap = torch.backends.cpu.get_cpu_capability()
    print(f"torch {torch.__version__}, {torch.get_num_threads()} thread(s), device {device}, CPU capability {cap}")
    print("| batch | float32 ms | bf16 autocast ms | bf16 / float32 |")
    print("|---|---|---|---|")
    for batch in args.batches:
        fp32, bf16 = (update_ms(batch, b, device, args.updates, args.rounds) for b in (False, True))
        print(f"| {batch} | {fp32:.1f} | {bf16:.1f} | {bf16 / fp32:.2f}x |")


if __name__ == "__main__":
    main()
