"""The SAC update's batch-independent cost: TorchRL's ``SACLoss``, our ``FusedSACLoss`` and plain PyTorch.

Both do one SAC update (loss + backward + Adam) with the run's networks' shapes (input
normalisation, MLP 256x3, tanh-Gaussian actor, twin Q and target twin Q, learned alpha) on a
batch of 4 and of 512 from the same replay buffer, interleaved in one process. On a batch of 4
the arithmetic is negligible, so the time left is the per-update cost of Python, dispatch and
the loss's TensorDict plumbing. The plain version is a reference written for this measurement
only (the package uses ``torchrl.objectives.SACLoss``); it does the same forward passes and
the same gradients as ``SACLoss`` (critic weight gradients from the Q loss only); the script prints
both updates' matrix-multiply GFLOP to show it. ``FusedSACLoss`` (``compile.fused=true``) is the
package's own loss on plain tensors, with the run's parameters copied and the run's fused Adam.

    python benchmarks/update_overhead.py --task FetchPush-v4
"""

from __future__ import annotations

import argparse
import copy
import tempfile
from pathlib import Path

import torch
from hydra import compose, initialize_config_dir
from torch import nn

# benchmarks/ is on sys.path when this script runs
from throughput import median_ms, record_matmuls, sac_update, update_matmul_gflop

ROOT = Path(__file__).resolve().parents[1]


def _mlp(n_in: int, n_out: int, hidden=(256, 256, 256)) -> nn.Sequential:
    layers, d = [], n_in
    for h in hidden:
        layers += [nn.Linear(d, h), nn.ReLU()]
        d = h
    return nn.Sequential(*layers, nn.Linear(d, n_out))


class PlainSAC:
    """One SAC update in plain PyTorch, shapes as the run's (see the module docstring)."""

    def __init__(self, obs_dim: int, act_dim: int, gamma: float = 0.95) -> None:
        self.mean, self.std = torch.zeros(obs_dim), torch.ones(obs_dim)
        self.actor = _mlp(obs_dim, 2 * act_dim)
        self.q = nn.ModuleList([_mlp(obs_dim + act_dim, 1) for _ in range(2)])
        self.q_target = copy.deepcopy(self.q).requires_grad_(False)
        self.log_alpha = nn.Parameter(torch.zeros(()))
        self.target_entropy = -float(act_dim)
        self.gamma = gamma
        params = [*self.actor.parameters(), *self.q.parameters(), self.log_alpha]
        self.opt = torch.optim.Adam(params, lr=1e-3, fused=True)

    def _norm(self, x):
        return ((x - self.mean) / self.std).clamp(-5, 5)

    def _act(self, obs):
        loc, log_std = self.actor(self._norm(obs)).chunk(2, -1)
        std = log_std.clamp(-10, 2).exp()
        u = loc + std * torch.randn_like(loc)
        a = torch.tanh(u)
        logp = torch.distributions.Normal(loc, std).log_prob(u).sum(-1) - torch.log1p(-a.pow(2) + 1e-6).sum(-1)
        return a, logp

    @staticmethod
    def _q(nets, obs, a, params=None):
        x = torch.cat([obs, a], -1)
        if params is None:
            return torch.stack([net(x).squeeze(-1) for net in nets])
        return torch.stack([torch.func.functional_call(net, p, (x,)).squeeze(-1) for net, p in zip(nets, params)])

    def update(self, obs, act, rew, nobs, term) -> None:
        alpha = self.log_alpha.exp().detach()
        with torch.no_grad():
            na, nlogp = self._act(nobs)
            q_next = self._q(self.q_target, self._norm(nobs), na).min(0).values - alpha * nlogp
            y = rew + self.gamma * (1 - term) * q_next
        loss_q = (self._q(self.q, self._norm(obs), act) - y).pow(2).mean(-1).sum()
        a, logp = self._act(obs)
        detached = [{k: v.detach() for k, v in net.named_parameters()} for net in self.q]
        loss_actor = (alpha * logp - self._q(self.q, self._norm(obs), a, detached).min(0).values).mean()
        loss_alpha = -(self.log_alpha * (logp.detach() + self.target_entropy)).mean()
        (loss_q + loss_actor + loss_alpha).backward()
        self.opt.step()
        self.opt.zero_grad(set_to_none=True)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--task", default="FetchPush-v4")
    p.add_argument("--updates", type=int, default=20, help="updates per timed block (5 blocks, median)")
    p.add_argument("--rounds", type=int, default=4, help="interleaved rounds of the two (median reported)")
    a = p.parse_args()
    from torchrl_sherpa.training import build_run

    with initialize_config_dir(str(ROOT / "recipes" / "config"), version_base="1.3"):
        cfg = compose("sherpa_sac", overrides=[
            f"env.task={a.task}", "collector.total_frames=2000", "collector.learning_starts=1000",
            "collector.frames_per_batch=1000", "eval.every_frames=100000000", "eval.episodes=1",
            "eval.num_envs=1", "checkpoint.every_frames=100000000", "logger.backend=none", "progress_bar=false",
            "compile.fused=false",  # the run's loss is TorchRL's SACLoss; the fused one is built beside it
        ])
    run = build_run(cfg, tempfile.mkdtemp())
    for data in run.trainer.collector:  # one batch of 1,000 frames into D_H / D_RL
        run.replay.extend(data.reshape(-1))
        break
    batch = run.replay.sample()
    obs_key = run.actor.in_keys[0]
    obs, act = batch[obs_key], batch["action"]
    plain = PlainSAC(obs.shape[-1], act.shape[-1], gamma=float(cfg.optim.gamma))
    from torchrl_sherpa.training import make_optimizer
    from torchrl_sherpa.training.factories import make_sac_loss

    fused = make_sac_loss(run.actor, run.loss.qvalue_network, gamma=float(cfg.optim.gamma), fused=True)
    fused.load_state_dict(run.loss.state_dict())
    fused_opt = make_optimizer(fused, lr=float(cfg.optim.lr))

    class _Fused:  # what sac_update reads of a run
        loss, optimizer = fused, fused_opt

    def torchrl_update(b):
        sac_update(run, b)

    def plain_update(n):
        nxt = batch["next"]
        plain.update(obs[:n], act[:n], nxt["reward"][:n, 0], nxt[obs_key][:n], nxt["terminated"][:n, 0].float())

    ours_gflop = update_matmul_gflop(record_matmuls(lambda: torchrl_update(batch)))
    plain_gflop = update_matmul_gflop(record_matmuls(lambda: plain_update(512)))
    print(f"matmul work of one update at batch 512: SACLoss {ours_gflop:.2f} GFLOP, plain {plain_gflop:.2f} GFLOP")
    print(f"{a.task}, {torch.get_num_threads()} torch threads, ms per update (median over {a.rounds} interleaved rounds "
          f"of the median of 5 blocks of {a.updates}):")
    print("| batch | TorchRL SACLoss | FusedSACLoss | plain PyTorch | SACLoss - plain | fused - plain |")
    print("|---|---|---|---|---|---|")
    for n in (4, 512):
        sub = batch[:n]
        for _ in range(3):  # warm-up
            torchrl_update(sub)
            sac_update(_Fused, sub)
            plain_update(n)
        ours, fus, ref = [], [], []
        for _ in range(a.rounds):  # interleaved
            ours.append(median_ms(lambda: torchrl_update(sub), a.updates))
            fus.append(median_ms(lambda: sac_update(_Fused, sub), a.updates))
            ref.append(median_ms(lambda: plain_update(n), a.updates))
        o, f, r = (sorted(x)[len(x) // 2] for x in (ours, fus, ref))
        print(f"| {n} | {o:.1f} | {f:.1f} | {r:.1f} | {o - r:+.1f} | {f - r:+.1f} |")


if __name__ == "__main__":
    main()
