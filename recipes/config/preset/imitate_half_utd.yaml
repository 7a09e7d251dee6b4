# @package _global_
# Levers 6b + 5 combined (a departure from the paper, whose SHERPA has no behaviour cloning):
# +preset=imitate's unfiltered imitation of every D_H row (weight 1, RLingua's weight) with
# +preset=half_utd's one gradient step per two env steps, so that it pairs with the long-horizon
# runs (docs/results/long_horizon/). On PandaStack-v3 RLingua (step-wise injection + this
# imitation term + HER) reached 57.2% at 200k where SHERPA stalled before the first grasp
# (12.0%): this asks whether the imitation term alone carries SHERPA's relay through the grasp.
preset: imitate_half_utd
bc:
  weight: 1.0
  q_filter: false
optim:
  utd_ratio: 0.5
