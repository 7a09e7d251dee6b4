"""Whether a run's critics have left the range every return lies in: Q of stored replay rows.

With rewards in ``[r_min, r_max]`` and discount ``γ < 1`` every discounted return lies in
``[r_min, r_max] / (1 - γ)`` (``[-20, 0]`` for the −1/0 goal rewards at γ 0.95; the ceiling +1
per step with phase rewards). A critic whose values leave that range has diverged: its targets
feed on themselves. This loads a checkpoint's critics and its D_H / D_RL buffers and prints, per
buffer, the mean, min and max of each critic's Q(s, a) over sampled rows and the share of rows
above and below the range. A few units below the floor is common in a healthy critic (function
approximation: SHERPA+PR's PandaStack seed 1 reaches −24 against −20); divergence shows above
the ceiling, with a critic loss that grows:

    python benchmarks/critic_range.py --run <run dir> [--checkpoint <run dir>/checkpoints/ckpt_...]

Used on FetchStack-v0's ``sherpa-seg5@half_utd`` seed 1 (session 45), whose in-run success fell
from 75% to 0%: at 200,000 env steps its critics valued D_H rows at +4.4 on average, up to 4,213,
23% of them above 0.
``value.target_clip`` (``+preset=target_clip_half_utd``) clamps the targets to the range.
"""

from __future__ import annotations

import argparse

import torch

from torchrl_sherpa.checkpoint import load_checkpoint
from torchrl_sherpa.critics import OUTSIDE_MARGIN, critic_values, range_stats
from torchrl_sherpa.envs import make_env
from torchrl_sherpa.training.levers import target_clip_range
from torchrl_sherpa.training.methods import make_actor_and_losses
from torchrl_sherpa.training.run_eval import _checkpoint, _learned_run, _loss_state


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--run", required=True, help="a run directory (config.yaml, checkpoints/)")
    parser.add_argument("--checkpoint", default=None, help="a ckpt_* directory (default: the run's latest)")
    parser.add_argument("--rows", type=int, default=4096, help="rows sampled per buffer")
    args = parser.parse_args()
    rundir, cfg = _learned_run(args.run)
    path = _checkpoint(rundir, args.checkpoint)
    env = make_env(cfg.env.task, num_envs=1, seed=0)
    _, base, _, _ = make_actor_and_losses(cfg, env)
    state = load_checkpoint(path)
    base.load_state_dict(_loss_state(state))
    low, high = target_clip_range(cfg)
    print(f"{rundir.path} at {int(state['frames'])} frames; every return lies in [{low:g}, {high:g}]")
    g = torch.Generator().manual_seed(0)
    for part in ("d_h", "d_rl"):
        file = path / part / "buffer.pt"
        if not file.is_file():
            continue
        data = torch.load(file, map_location="cpu", weights_only=False)["data"]
        if data is None:
            continue
        rows = data[torch.randint(0, data.shape[0], (args.rows,), generator=g)]
        q = critic_values(base, rows)
        per = [range_stats(qi, low, high) for qi in q]
        show = lambda k, nd: [round(p[k], nd) for p in per]  # noqa: E731
        print(f"  {part}: {data.shape[0]} rows; Q mean {show('q_mean', 2)}, min {show('q_min', 1)}, "
              f"max {show('q_max', 1)}; share above {high:g} {show('share_above', 3)}, below {low:g} "
              f"{show('share_below', 3)}, more than {OUTSIDE_MARGIN * (high - low):g} past an edge "
              f"{show('share_outside', 3)}")


if __name__ == "__main__":
    main()
